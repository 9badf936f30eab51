"""Files: where the project's data folders are (``urdf/``, ``sim/``, ``formulations/``), and how
the tool writes its outputs.

In a built wheel the data folders are copied into ``qpfinger/data/<folder>``; in a source
checkout or an editable install they are read in place at the top of the repository.

Every file the tool writes goes through :func:`write_atomic` (a temporary file renamed into
place, so that an interrupted run never leaves half a file, with the usual mode: 0666 less the
umask), and every output path a user gives is checked first by :func:`output_dir` or
:func:`output_file` (one clear error instead of a traceback halfway through a run).
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, DataFileError, OutputPathError

_PACKAGE_DIR = Path(__file__).resolve().parent
DATA_FOLDERS = ("formulations", "sim", "urdf")


def data_dir(folder: str) -> Path:
    """Return the directory of one data folder.

    Args:
        folder: one of ``"formulations"``, ``"sim"``, ``"urdf"``.

    Raises:
        DataFileError: unknown folder name, or the folder is missing from the installation.
    """
    if folder not in DATA_FOLDERS:
        raise DataFileError(f"unknown data folder {folder!r}; valid: {', '.join(DATA_FOLDERS)}")
    for candidate in (_PACKAGE_DIR / "data" / folder, _PACKAGE_DIR.parent / folder):
        if candidate.is_dir():
            return candidate
    raise DataFileError(
        f"data folder {folder!r} not found next to the qpfinger package ({_PACKAGE_DIR}); "
        "reinstall qpfinger"
    )


def data_path(folder: str, *parts: str) -> Path:
    """Return the path of a file inside a data folder, checking that it exists."""
    path = data_dir(folder).joinpath(*parts)
    if not path.exists():
        raise DataFileError(f"data file {path} does not exist")
    return path


def resolve_user_path(path: str | Path, folder: str, subdir: str | None = None) -> Path:
    """Resolve a user-given path: as given if it exists, else relative to a data folder.

    This lets a user write ``--suite default.toml`` or ``--suite sim/suites/default.toml``
    as well as a path of their own.

    Args:
        path: what the user gave.
        folder: the data folder to look in (``"sim"``, ``"formulations"``, ...).
        subdir: look only in this subfolder of it (``"suites"``, ``"sweeps"``), and list
            only its files when nothing is found.
    """
    p = Path(path).expanduser()
    if p.exists():
        return p.resolve()
    base = data_dir(folder)
    subdirs = [d for d in base.iterdir() if d.is_dir()]
    if subdir is not None:
        subdirs = [d for d in subdirs if d.name == subdir]
    names = [p] if p.suffix else [p, p.with_name(p.name + ".toml")]  # "default" = "default.toml"
    for q in names:
        for candidate in (base / q, base.parent / q, base / q.name, *(d / q.name for d in subdirs)):
            if candidate.exists():
                return candidate.resolve()
    shipped = sorted({f.stem for d in (base, *subdirs) for f in d.glob("*.toml")})
    raise DataFileError(
        f"file {str(path)!r} not found (also looked in {base}); "
        f"the shipped ones are: {', '.join(shipped) or 'none'}"
    )


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; ``what`` names it in errors (``"suite"``, ``"formulation"``).

    Raises:
        DataFileError: the path is a folder or cannot be read.
        ConfigError: not valid TOML, or not text.
    """
    if path.is_dir():
        raise DataFileError(f"{what} {path} is a folder, not a TOML file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {path} is not a text TOML file") from None
    except OSError as exc:
        raise DataFileError(f"{what} {path} cannot be read: {exc}") from None


def _umask() -> int:
    """The process's umask (read by setting it, then restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, data: bytes | str | Callable[[Path], None]) -> Path:
    """Write ``data`` to ``path`` atomically, with mode 0666 less the umask.

    Args:
        path: the file to write; its folder is created if needed.
        data: the bytes or text to write, or a function that writes the file at the
            temporary path it is given (for writers that want a path, e.g. ``np.savez``).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OutputPathError: ``path`` is a folder, or its folder cannot be created or written.
    """
    p = output_file(path)
    # the same suffix as the target: writers such as np.savez append theirs otherwise
    try:
        fd, tmp_name = tempfile.mkstemp(
            dir=p.parent, prefix=f".{p.stem}.", suffix=f".tmp{p.suffix}"
        )
    except OSError as exc:
        raise OutputPathError(f"{p} cannot be written: {exc.strerror or exc}") from None
    tmp = Path(tmp_name)
    try:
        if callable(data):
            os.close(fd)
            data(tmp)
        else:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files
        os.replace(tmp, p)
    except OutputPathError:
        raise
    except OSError as exc:  # a full disk, a file system that refuses the rename
        raise OutputPathError(f"{p} cannot be written: {exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return p


def _writable_folder(folder: Path, what: str) -> None:
    """Raise unless a file can be created in ``folder``: the permission bits first, then a
    probe file (the only test that also holds for root, a read-only mount or /proc)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {folder} is not writable")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".qpfinger-probe-")
    except OSError as exc:
        raise OutputPathError(f"{what} {folder} is not writable: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def output_dir(path: str | Path, what: str = "output folder") -> Path:
    """Check that ``path`` can be (or is) a writable folder, create it, and return it.

    Raises:
        OutputPathError: ``path`` (or one of its parents) is a file, or the folder cannot be
            created or written.
    """
    p = Path(path).expanduser()
    for parent in (p, *p.parents):
        if parent.exists() and not parent.is_dir():
            raise OutputPathError(f"{what} {p}: {parent} is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"{what} {p} cannot be created: {exc.strerror or exc}") from None
    _writable_folder(p, what)
    return p


def output_file(path: str | Path, what: str = "output file") -> Path:
    """Check that ``path`` can be written as a file (its folder is created), and return it.

    Raises:
        OutputPathError: ``path`` is a folder, a parent is a file, or the place is not
            writable.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        raise OutputPathError(f"{what} {p} is a folder, not a file")
    output_dir(p.parent, f"folder of the {what}")
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputPathError(f"{what} {p} is not writable")
    return p


def package_version(name: str) -> str:
    """Installed version of a distribution; for qpfinger run from a source checkout, the
    version in its ``pyproject.toml``; else ``"unknown"``."""
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        pass
    if name == "qpfinger":
        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        try:
            return str(tomllib.loads(pyproject.read_text())["project"]["version"])
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            pass
    return "unknown"
