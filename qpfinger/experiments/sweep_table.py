"""A sweep's results on disk: one row per episode, streamed as the episodes finish.

Folder of a sweep::

    manifest.json      what was run (:mod:`qpfinger.experiments.run_manifest`, command
                       "sweep"): argv, qpfinger version, spec path and hash, recipes and
                       their hashes, seed, backend, the input files' SHA-256 (written
                       first; ``--resume`` checks it)
    parts/*.json       the rows of the finished episodes (one file per episode, written
                       atomically by the worker as the episode ends; one per batch from a
                       cluster's workers): what ``--resume`` reads to skip them
    results.parquet    the table (pyarrow), rewritten atomically as rows arrive and at the end
    results.csv        the same table as CSV
    report.md, *.png   the map (:mod:`qpfinger.experiments.sweep_report`)

A row holds the episode's identity (``episode`` = its index in the sweep, ``grid_point``,
``sample``, ``scenario``, ``formulation``), every field of its scenario by dotted name
(``object.friction``, ``target.angle``, ...; lists as JSON text), the derived axes' values
(``object.size_scale``, ...), every metric of
:class:`~qpfinger.experiments.metrics.EpisodeMetrics`, ``error`` (an episode that crashed,
or whose worker died twice), ``wall_s`` (its run time in the worker [s]) and ``worker``. The
Parquet file's schema metadata names the swept fields (``qpfinger.swept``), so the report
can be redrawn from the table alone.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, DataFileError
from qpfinger.experiments.run_manifest import (
    MANIFEST_FILE,
    RunManifest,
    manifest_differences,
    read_manifest,
)
from qpfinger.resources import output_dir, write_atomic

TABLE = "results.parquet"
TABLE_CSV = "results.csv"
PARTS = "parts"

ID_COLUMNS = ("episode", "grid_point", "sample", "scenario", "formulation")


def episode_key(index: int, formulation: str) -> str:
    """Identity of one episode of a sweep (its point's index and the formulation)."""
    return f"{index}:{formulation}"


def row_key(row: dict[str, Any]) -> str:
    """:func:`episode_key` of a table row."""
    return episode_key(int(row["episode"]), str(row["formulation"]))


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def recipe_hash(recipe: dict[str, Any]) -> str:
    """sha256 of a loaded recipe (what the controller is built from, ``extends`` resolved)."""
    return hashlib.sha256(json.dumps(recipe, sort_keys=True, default=str).encode()).hexdigest()


def sweep_inputs(
    spec: Any, recipes: Sequence[dict[str, Any]], seed: int | None, backend: str, episodes: int
) -> dict[str, Any]:
    """The inputs a sweep's manifest records (:mod:`qpfinger.experiments.run_manifest`): the
    spec (path, and the hash of its text and of the suite its base came from), the recipes
    and their hashes, the seed, the backend, the number of episodes and the swept fields."""
    return {
        "sweep": spec.name,
        "spec": spec.path,
        "spec_hash": spec.text_hash,
        "formulations": [str(r["name"]) for r in recipes],
        "recipe_hashes": {str(r["name"]): recipe_hash(dict(r)) for r in recipes},
        "seed": seed,
        "backend": backend,
        "episodes": episodes,
        "swept": list(spec.swept_fields),
    }


def sweep_files(spec: Any, recipes: Sequence[dict[str, Any]]) -> list[str]:
    """The files a sweep reads its inputs from: the spec and every recipe file (with the ones
    it extends), for the manifest's hashes."""
    files = [spec.path] if spec.path and Path(spec.path).is_file() else []
    for r in recipes:
        files += [str(f) for f in r.get("_sources", [r.get("_path")]) if f]
    return list(dict.fromkeys(files))


def read_sweep_manifest(folder: Path) -> RunManifest:
    """The manifest of a sweep folder.

    Raises:
        ConfigError: no such folder, no manifest there, or the manifest of another command.
    """
    if not Path(folder).is_dir():
        raise ConfigError(f"--resume {folder}: no such folder")
    try:
        manifest = read_manifest(folder)
    except DataFileError as exc:
        if not (Path(folder) / MANIFEST_FILE).is_file():
            raise ConfigError(
                f"--resume {folder}: no {MANIFEST_FILE} there (not a sweep folder)"
            ) from None
        raise ConfigError(f"--resume {folder}: {exc}") from None
    if manifest.command != "sweep":
        raise ConfigError(f"--resume {folder}: written by {manifest.command!r}, not a sweep folder")
    return manifest


def sweep_differences(manifest: RunManifest, inputs: dict[str, Any]) -> list[str]:
    """What differs between a sweep's manifest and the inputs a resume would run: the spec's
    and the recipes' hashes, the formulations, the seed, and every recorded file's hash."""
    old = manifest.inputs
    out = []
    if old.get("spec_hash") != inputs.get("spec_hash"):
        out.append(f"the sweep spec {old.get('spec')} (or its base suite) changed since")
    for name, h in (old.get("recipe_hashes") or {}).items():
        if inputs.get("recipe_hashes", {}).get(name, h) != h:
            out.append(f"the recipe {name} changed since")
    given = {k: inputs[k] for k in ("formulations", "seed")}
    return out + manifest_differences(manifest, "sweep", given)


def write_episode_part(folder: str | Path, row: dict[str, Any]) -> Path:
    """Write one finished episode's row as its own part file (atomically): what a worker
    does as each episode ends, so that an interrupted batch keeps its finished episodes."""
    clean = {k: _clean(v) for k, v in row.items()}
    name = f"episode-{int(row['episode']):06d}-{_slug(str(row['formulation']))}.json"
    return write_atomic(Path(folder) / PARTS / name, json.dumps([clean], allow_nan=False))


def _slug(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


class ResultTable:
    """The rows of a sweep folder: read back on resume, added as batches finish, written as
    Parquet and CSV."""

    def __init__(
        self, folder: Path, swept: Sequence[str] = (), formulations: Sequence[str] = ()
    ) -> None:
        self.folder = output_dir(folder, "sweep folder")
        self.swept = list(swept)
        self.formulations = list(formulations)
        self.rows: dict[str, dict[str, Any]] = {}
        self._parts = 0
        self.reload()

    def reload(self) -> int:
        """Read the rows of every part file (those of this run's workers too); return how
        many rows are new. A part that does not parse is skipped: its episodes run again."""
        parts = self.folder / PARTS
        new = 0
        if parts.is_dir():
            for p in sorted(parts.glob("*.json")):
                if p.name.startswith("."):  # a temporary file of an atomic write
                    continue
                try:
                    for row in json.loads(p.read_text()):
                        new += row_key(row) not in self.rows
                        self.rows[row_key(row)] = row
                except (OSError, json.JSONDecodeError, KeyError, TypeError):
                    continue
                self._parts += 1
        return new

    def done(self) -> set[str]:
        """Keys of the episodes already in the table."""
        return set(self.rows)

    def add(self, rows: Sequence[dict[str, Any]], write: bool = True) -> None:
        """Add finished rows: with ``write``, as one part file (atomically); without, rows a
        worker has written already (:func:`write_episode_part`)."""
        if not rows:
            return
        clean = [{k: _clean(v) for k, v in r.items()} for r in rows]
        if write:
            self._parts += 1
            stamp = datetime.now().strftime("%Y%m%d%H%M%S%f")
            write_atomic(
                self.folder / PARTS / f"part-{stamp}-{self._parts:05d}.json",
                json.dumps(clean, allow_nan=False),
            )
        for r in clean:
            self.rows[row_key(r)] = r

    def sorted_rows(self) -> list[dict[str, Any]]:
        """Rows in sweep order: by episode, then in the order of the formulations."""
        order = {f: i for i, f in enumerate(self.formulations)}

        def key(r: dict[str, Any]) -> tuple[int, int, str]:
            f = str(r["formulation"])
            return int(r["episode"]), order.get(f, len(order)), f

        return sorted(self.rows.values(), key=key)

    def write(self) -> tuple[Path, Path]:
        """Write ``results.parquet`` and ``results.csv`` (atomically); return their paths."""
        return write_table(self.folder, self.sorted_rows(), self.swept)


def _column_order(rows: Sequence[dict[str, Any]], swept: Sequence[str]) -> list[str]:
    seen: dict[str, None] = dict.fromkeys(ID_COLUMNS)
    for s in swept:
        seen.setdefault(s, None)
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    return list(seen)


def to_frame(rows: Sequence[dict[str, Any]], swept: Sequence[str] = ()) -> Any:
    """The rows as a pandas DataFrame (columns: identity, swept fields, then the rest)."""
    import pandas as pd

    cols = _column_order(rows, swept)
    frame = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
    for c in frame.columns:
        if frame[c].dtype == object:
            vals = [v for v in frame[c] if v is not None]
            if vals and not all(isinstance(v, bool) for v in vals):
                if all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
                    frame[c] = pd.to_numeric(frame[c])
                else:  # one type per column: text
                    frame[c] = frame[c].map(lambda v: None if v is None else str(v))
    return frame


def write_table(
    folder: Path, rows: Sequence[dict[str, Any]], swept: Sequence[str] = ()
) -> tuple[Path, Path]:
    """Write rows as ``results.parquet`` (swept fields in its schema metadata) and
    ``results.csv`` into ``folder``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    frame = to_frame(rows, swept)
    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"qpfinger.swept"] = json.dumps(list(swept)).encode()
    table = table.replace_schema_metadata(meta)
    parquet = write_atomic(folder / TABLE, lambda tmp: pq.write_table(table, tmp))
    csv = write_atomic(folder / TABLE_CSV, frame.to_csv(index=False))
    return parquet, csv


def read_table(path: Path) -> tuple[Any, list[str]]:
    """A sweep's table (a folder, or its ``results.parquet`` / ``results.csv``) as a
    DataFrame, and the swept fields (from the Parquet metadata; for a CSV: the scenario
    fields that take more than one value).

    Raises:
        DataFileError: no table there, or it cannot be read.
    """
    import pandas as pd

    p = Path(path)
    if p.is_dir():
        p = p / TABLE if (p / TABLE).is_file() else p / TABLE_CSV
    if not p.is_file():
        raise DataFileError(f"no sweep table at {path} (looked for {TABLE} and {TABLE_CSV})")
    try:
        if p.suffix == ".parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(p)
            meta = table.schema.metadata or {}
            swept = json.loads(meta.get(b"qpfinger.swept", b"[]"))
            return table.to_pandas(), list(swept)
        frame = pd.read_csv(p)
    except Exception as exc:  # pyarrow and pandas raise many kinds
        raise DataFileError(f"sweep table {p} cannot be read: {exc}") from None
    from qpfinger.scenario.sweep import DERIVED_AXES, VALID_FIELDS

    candidates = [c for c in frame.columns if c in VALID_FIELDS or c in DERIVED_AXES]
    swept = [c for c in candidates if c not in ("seed", "description") and frame[c].nunique() > 1]
    return frame, swept
