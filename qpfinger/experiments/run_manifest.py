"""The manifest of a run folder (``manifest.json``): what a run was started with, so that
``--resume DIR`` continues exactly that run.

A command that writes a run folder (``compare-controllers``, a sweep) writes the manifest at
the start, before the first episode: the command, its inputs as JSON values (for a comparison
the suite and recipe files, the seed offset, whether videos are rendered), the argv and the
command line, the qpfinger version, and the SHA-256 of every input file. A resume reads it
back and checks it against the current inputs with :func:`manifest_differences`: an input the
user gives again must equal the recorded one, and every recorded file must still have the
recorded hash. The command decides what a difference means (compare-controllers stops with
exit 2 and names each one).

Functions: :func:`write_manifest`, :func:`read_manifest`, :func:`manifest_differences`, and
:func:`file_sha256` for the hashes.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, DataFileError
from qpfinger.resources import package_version, write_atomic

MANIFEST_FILE = "manifest.json"
FORMAT = "qpfinger-run-manifest"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class RunManifest:
    """What a run was started with.

    Attributes:
        command: the command that wrote the folder (``"compare"``, ``"sweep"``).
        inputs: the inputs that decide the run's episodes, as JSON values (paths as resolved
            absolute strings).
        files: SHA-256 (hex) of every input file, by resolved absolute path.
        argv: the arguments of the command line, without the program.
        command_line: the command line as a shell would take it.
        qpfinger_version: the version that started the run.
        created: when the run started (ISO 8601, UTC).
    """

    command: str
    inputs: dict[str, Any]
    files: dict[str, str]
    argv: list[str] = field(default_factory=list)
    command_line: str = ""
    qpfinger_version: str = ""
    created: str = ""

    def to_json(self) -> dict[str, Any]:
        """The manifest file's content."""
        return {"format": FORMAT, "format_version": FORMAT_VERSION, **asdict(self)}

    @classmethod
    def from_json(cls, data: Any, source: str = "manifest") -> RunManifest:
        """Check and read a manifest file's content.

        Raises:
            DataFileError: not a manifest of this format or version, or a field of the wrong
                type.
        """
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise DataFileError(f"{source} is not a qpfinger run manifest")
        if data.get("format_version") != FORMAT_VERSION:
            raise DataFileError(
                f"{source} has manifest format version {data.get('format_version')!r}; this "
                f"qpfinger reads version {FORMAT_VERSION}"
            )
        types = {"command": str, "inputs": dict, "files": dict, "argv": list}
        for key, kind in types.items():
            if not isinstance(data.get(key), kind):
                raise DataFileError(f"{source}: {key!r} must be a {kind.__name__}")
        return cls(
            command=data["command"],
            inputs=dict(data["inputs"]),
            files={str(k): str(v) for k, v in data["files"].items()},
            argv=[str(a) for a in data["argv"]],
            command_line=str(data.get("command_line", "")),
            qpfinger_version=str(data.get("qpfinger_version", "")),
            created=str(data.get("created", "")),
        )


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, as hex.

    Raises:
        DataFileError: the file cannot be read.
    """
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 16), b""):
                h.update(block)
    except OSError as exc:
        raise DataFileError(f"{path} cannot be read: {exc.strerror or exc}") from None
    return h.hexdigest()


def write_manifest(
    run_dir: str | Path,
    command: str,
    inputs: Mapping[str, Any],
    files: Sequence[str | Path],
    argv: Sequence[str] = (),
    command_line: str = "",
) -> RunManifest:
    """Hash the input ``files`` and write ``run_dir/manifest.json`` (atomically).

    Args:
        run_dir: the run folder (created if needed).
        command: the command that starts the run.
        inputs: the inputs that decide the run's episodes (JSON values).
        files: every file the run reads its inputs from (suites, recipes, sweep specs).
        argv: the command's arguments, without the program.
        command_line: the command line as the user typed it.

    Returns:
        The manifest written.

    Raises:
        ConfigError: ``inputs`` are not JSON values.
        DataFileError: an input file cannot be read.
        OutputPathError: the folder cannot be written.
    """
    manifest = RunManifest(
        command=command,
        inputs=dict(inputs),
        files={str(Path(f).resolve()): file_sha256(f) for f in files},
        argv=list(argv),
        command_line=command_line,
        qpfinger_version=package_version("qpfinger"),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    try:
        text = json.dumps(manifest.to_json(), indent=1)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"run manifest inputs must be JSON values: {exc}") from None
    write_atomic(Path(run_dir) / MANIFEST_FILE, text + "\n")
    return manifest


def read_manifest(run_dir: str | Path) -> RunManifest:
    """Read ``run_dir/manifest.json``.

    Raises:
        DataFileError: the folder has no manifest (not a run folder, or one written before
            manifests existed), or the manifest is corrupted.
    """
    path = Path(run_dir) / MANIFEST_FILE
    if not path.is_file():
        raise DataFileError(
            f"{run_dir} has no {MANIFEST_FILE}: it is not a run folder that can be resumed "
            "(or it was started by a qpfinger without run manifests); start a new run with "
            "--out"
        )
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataFileError(f"{path} cannot be read: {exc}") from None
    return RunManifest.from_json(data, str(path))


def _short(digest: str) -> str:
    return digest[:12]


def manifest_differences(
    manifest: RunManifest, command: str, given: Mapping[str, Any]
) -> list[str]:
    """How the current inputs differ from the run's manifest (empty: the run can go on).

    Args:
        manifest: the run's manifest.
        command: the command that resumes the run.
        given: the inputs the user gives again (only those given: an input left out is
            taken from the manifest), normalised as the run records them (resolved paths).

    Returns:
        One sentence per difference: another command, an input with another value (or one
        the run did not have), a recorded file that is missing or whose SHA-256 changed.
    """
    out: list[str] = []
    if manifest.command != command:
        out.append(f"the run folder was written by {manifest.command!r}, not {command!r}")
    for key, value in given.items():
        if key not in manifest.inputs:
            out.append(f"{key}: the run has no such input (it has {', '.join(manifest.inputs)})")
        elif manifest.inputs[key] != value:
            out.append(f"{key}: the run used {manifest.inputs[key]!r}, now {value!r}")
    for path, digest in manifest.files.items():
        if not Path(path).is_file():
            out.append(f"{path} is missing (the run read it at the start)")
            continue
        now = file_sha256(path)
        if now != digest:
            out.append(
                f"{path} changed since the run started "
                f"(sha256 {_short(digest)}... then, {_short(now)}... now)"
            )
    return out
