"""The controller log: what any world records of a run, and the ``.npz`` it is saved in.

What the controller saw and did, at the control rate (n ticks), and nothing only a simulator
knows (that is the simulation's ground-truth record beside it,
:class:`~qpfinger.simulation.episode_log.EpisodeLog`). Series of the FIRST controlled finger
(the log's ``finger``), others under ``<finger>.<series>``:

    t [s] (the controller's clock), q, v [rad, rad/s] (n, nv), tau [N m] (n, nv) the guarded
    torques sent, f_meas_W (n, 3) measured (pseudo-)force in {W} (zeros without a valid
    estimate), theta_meas [rad] its angle to the desired direction f_d (NaN before f_d is
    fixed), p, y (stability), contact_valid (estimator), phase (0 approach, 1 direction,
    2 fallback), nonfinite (the controller's torque was non-finite and was replaced),
    solver_failure, tick_us (compute time of the tick [us], shared by every finger).

Metadata (JSON): the controllers, targets, counts (``nonfinite_commands``,
``solver_failures``, ``clipped_commands``), the events the loop detected (``fault_events``),
the last command's scalars.

File format (``.npz``, :data:`LOG_FORMAT_VERSION` 2): the series as arrays, the metadata as
a JSON string ``meta_json`` and ``log_format_json`` = {"version": 2, "controller": [...],
"ground_truth": [...]} naming which series are which. Files without ``log_format_json``
(version 1, the first releases) hold the same series and load as they are; a newer version
fails with one line naming it. Written atomically (a temporary file, then rename).
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import DataFileError
from qpfinger.resources import write_atomic

LOG_FORMAT_VERSION = 2
"""Version of the ``.npz`` layout this qpfinger writes (1: no ``log_format_json``)."""

PHASES: dict[str, int] = {"approach": 0, "direction": 1, "fallback": 2}
"""The codes of the ``phase`` series."""

TICK_SERIES: dict[str, tuple[int, ...]] = {"t": (), "tick_us": ()}
"""Series shared by every finger of a tick."""

FINGER_SERIES: dict[str, tuple[int, ...]] = {
    "q": (4,),
    "v": (4,),
    "tau": (4,),
    "f_meas_W": (3,),
    "theta_meas": (),
    "p": (),
    "y": (),
    "contact_valid": (),
    "phase": (),
    "nonfinite": (),
    "solver_failure": (),
}
"""Series of one controlled finger (``(4,)``: the finger's joint count)."""

CONTROLLER_SERIES: dict[str, tuple[int, ...]] = {**TICK_SERIES, **FINGER_SERIES}
"""The series of a one-finger controller log."""


def finger_series_name(finger: str, name: str, first: bool) -> str:
    """The log's name of a finger's series: plain for the first finger, else
    ``<finger>.<name>``."""
    return name if first else f"{finger}.{name}"


def controller_shapes(fingers: Mapping[str, int]) -> dict[str, tuple[int, ...]]:
    """Per-tick shapes of the controller log of these controlled fingers (name -> joint
    count), the first unprefixed."""
    shapes = dict(TICK_SERIES)
    for i, (finger, nv) in enumerate(fingers.items()):
        for name, shape in FINGER_SERIES.items():
            shapes[finger_series_name(finger, name, i == 0)] = (nv,) if shape == (4,) else shape
    return shapes


def write_log(path: str | Path, series: Mapping[str, np.ndarray], meta: Mapping[str, Any],
              ground_truth: tuple[str, ...] = ()) -> Path:  # fmt: skip
    """Write series and metadata atomically in the log format (see the module docstring);
    ``ground_truth``: the names of the series only a simulator knows."""
    fmt = {
        "version": LOG_FORMAT_VERSION,
        "controller": [k for k in series if k not in ground_truth],
        "ground_truth": [k for k in series if k in ground_truth],
    }
    arrays: dict[str, Any] = {
        "meta_json": np.array(json.dumps(dict(meta))),
        "log_format_json": np.array(json.dumps(fmt)),
        **series,
    }
    return write_atomic(path, lambda tmp: np.savez_compressed(tmp, **arrays))


def read_log(
    path: str | Path, what: str = "log"
) -> tuple[dict[str, np.ndarray], dict[str, Any], dict[str, Any]]:
    """(series, meta, format) of a log file (``format``: the ``log_format_json`` dict, or
    ``{"version": 1}``).

    Raises:
        DataFileError: missing, truncated or corrupted file, or a newer format version.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{what} {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"]))
            fmt = json.loads(str(z["log_format_json"])) if "log_format_json" in z.files else {}
            series = {k: z[k] for k in z.files if k not in ("meta_json", "log_format_json")}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        raise DataFileError(f"{what} {path} is truncated or corrupted: {exc}") from None
    version = fmt.get("version", 1) if isinstance(fmt, dict) else None
    if version not in (1, LOG_FORMAT_VERSION):
        raise DataFileError(
            f"{what} {path} has log format version {version!r}; this qpfinger reads versions 1 "
            f"and {LOG_FORMAT_VERSION}"
        )
    return series, meta, fmt if version != 1 else {"version": 1}


@dataclass
class ControllerLog:
    """The series (see the module docstring) and metadata of one run of the loop."""

    series: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.series[key]

    @property
    def n(self) -> int:
        """Number of control ticks."""
        return int(self.series["t"].shape[0])

    @property
    def fingers(self) -> tuple[str, ...]:
        """The controlled fingers (the first is the log's ``finger``)."""
        return tuple(self.meta.get("fingers", [self.meta.get("finger", "")]))

    def save(self, path: str | Path) -> Path:
        """Write the log atomically to ``path`` (``.npz``); return the path.

        Raises:
            OutputPathError: ``path`` is a folder or cannot be written.
        """
        return write_log(path, self.series, self.meta)

    @classmethod
    def load(cls, path: str | Path) -> ControllerLog:
        """Read the controller's part of a log (a controller log or a simulation episode).

        Raises:
            DataFileError: missing, truncated or corrupted file, a newer format, or missing
                series.
        """
        series, meta, fmt = read_log(path, "controller log")
        names = fmt.get("controller") or [k for k in series if k in CONTROLLER_SERIES]
        missing = [k for k in CONTROLLER_SERIES if k not in series]
        if missing:
            raise DataFileError(f"controller log {path} lacks the series {missing}")
        return cls({k: series[k] for k in names if k in series}, meta)
