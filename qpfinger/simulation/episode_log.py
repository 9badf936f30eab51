"""The record of one episode: time series at the control rate plus JSON metadata.

Saved as one ``.npz`` file (arrays, and the metadata as a JSON string under ``meta_json``),
written atomically (temporary file, then rename; mode 0666 less the umask), so an interrupted
run never leaves a half-written log. Loading a truncated or corrupted file raises
:class:`~qpfinger.exceptions.DataFileError` naming the file.

Series (n = number of control ticks; finger joints only):
    t [s], q, v [rad, rad/s] (n, nv), tau [N m] (n, nv) (nv: the finger's joints, 4 on the
    Allegro hand), f_meas_W (n, 3) measured pseudo-force in
    {W}, f_true_W [N] (n, 3) true total contact force of the tip on the object, normal_true_W
    (n, 3), theta_meas, theta_true [rad] angle to the desired direction f_d,
    theta_meas_ref, theta_true_ref [rad] angle to the reference direction (f_d when feasible,
    else the closest direction on the friction cone about the current true normal), p, y
    (stability), in_contact (true contact), slip_speed [m/s] (max over contact points),
    slip_distance [m] (distance the fingertip has slid over the object since the start,
    :meth:`World.slide_distance`), contact_valid (estimator),
    phase (0 approach, 1 direction, 2 fallback), nonfinite (controller returned a non-finite
    or out-of-limit torque that was sanitised), solver_failure, fault_active, tick_us
    (compute time of the control tick [us]).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import DataFileError
from qpfinger.resources import write_atomic

SERIES_SHAPES: dict[str, tuple[int, ...]] = {
    "t": (),
    "q": (4,),
    "v": (4,),
    "tau": (4,),
    "f_meas_W": (3,),
    "f_true_W": (3,),
    "normal_true_W": (3,),
    "theta_meas": (),
    "theta_true": (),
    "theta_meas_ref": (),
    "theta_true_ref": (),
    "p": (),
    "y": (),
    "in_contact": (),
    "slip_speed": (),
    "slip_distance": (),
    "contact_valid": (),
    "phase": (),
    "nonfinite": (),
    "solver_failure": (),
    "fault_active": (),
    "tick_us": (),
}

PHASES = {"approach": 0, "direction": 1, "fallback": 2}


@dataclass
class EpisodeLog:
    """Arrays of one episode (see the module docstring) and its metadata dict."""

    series: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.series[key]

    @property
    def n(self) -> int:
        """Number of control ticks."""
        return int(self.series["t"].shape[0])

    def save(self, path: str | Path) -> Path:
        """Write the log atomically to ``path`` (``.npz``, mode 0666 less the umask); return
        the path.

        Raises:
            OutputPathError: ``path`` is a folder or cannot be written.
        """
        arrays: dict[str, Any] = {"meta_json": np.array(json.dumps(self.meta)), **self.series}
        return write_atomic(path, lambda tmp: np.savez_compressed(tmp, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> EpisodeLog:
        """Read a log written by :meth:`save`.

        Raises:
            DataFileError: missing, truncated or corrupted file, or missing series.
        """
        path = Path(path)
        if not path.is_file():
            raise DataFileError(f"episode log {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta_json"]))
                series = {k: z[k] for k in z.files if k != "meta_json"}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            raise DataFileError(f"episode log {path} is truncated or corrupted: {exc}") from None
        missing = [k for k in SERIES_SHAPES if k not in series]
        if missing:
            raise DataFileError(f"episode log {path} lacks the series {missing}")
        return cls(series, meta)


class LogBuilder:
    """Preallocated arrays filled one control tick at a time.

    Args:
        capacity: ticks allocated at first (the arrays grow when needed).
        nv: joints of the logged finger (the width of q, v and tau).
    """

    def __init__(self, capacity: int, nv: int = 4) -> None:
        shapes = {k: ((nv,) if s == (4,) else s) for k, s in SERIES_SHAPES.items()}
        self._data = {k: np.full((capacity, *shape), np.nan) for k, shape in shapes.items()}
        self._capacity = capacity
        self._i = 0

    def append(self, **values: Any) -> None:
        """Record one tick; keys are series names."""
        i = self._i
        data = self._data
        if i >= self._capacity:
            for k, arr in data.items():
                data[k] = np.concatenate([arr, np.full_like(arr, np.nan)])
            self._capacity = next(iter(data.values())).shape[0]
        for k, val in values.items():
            data[k][i] = val
        self._i = i + 1

    def build(self, meta: dict[str, Any]) -> EpisodeLog:
        """The finished log (arrays trimmed to the ticks recorded)."""
        return EpisodeLog({k: v[: self._i].copy() for k, v in self._data.items()}, meta)
