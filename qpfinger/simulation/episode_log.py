"""The record of one simulated episode: the controller log plus the simulation's ground truth.

Two records side by side, at the control rate (n ticks):

* the CONTROLLER LOG (:class:`~qpfinger.loop.ControllerLog`, what any world records; see
  :mod:`qpfinger.loop.controller_log`): t, q, v, tau, f_meas_W, theta_meas, p, y,
  contact_valid, phase, nonfinite, solver_failure, tick_us;
* the GROUND TRUTH only a simulator knows (:data:`GROUND_TRUTH_SERIES`): f_true_W [N] (n, 3)
  true total contact force of the tip on the object, normal_true_W (n, 3) mean true normal,
  theta_true [rad] angle of f_true_W to the desired direction f_d, theta_meas_ref,
  theta_true_ref [rad] angles to the reference direction (f_d when feasible, else the closest
  direction on the friction cone about the current TRUE normal), in_contact (true contact),
  slip_speed [m/s] (max over contact points), slip_distance [m] (distance the fingertip has
  slid over the object since the start, :meth:`World.slide_distance`), fault_active (an
  injected fault's window is open), world_tick_us (the world's whole tick: reading the joint
  state, the loop's tick, ``set_torques`` [us]; the controller log's ``tick_us`` is the
  loop's alone).

Saved as one ``.npz`` file (:func:`~qpfinger.loop.controller_log.write_log`: both records,
named as such, and the metadata as JSON), written atomically. Logs of the first releases
(format 1, one flat record) load as they are; a log without ground truth (a real hand's
controller log) loads too (:attr:`EpisodeLog.has_ground_truth` is False). Loading a truncated
or corrupted file raises :class:`~qpfinger.exceptions.DataFileError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import DataFileError
from qpfinger.loop.controller_log import (
    CONTROLLER_SERIES,
    PHASES,
    ControllerLog,
    read_log,
    write_log,
)
from qpfinger.loop.series_builder import SeriesBuilder

GROUND_TRUTH_SERIES: dict[str, tuple[int, ...]] = {
    "f_true_W": (3,),
    "normal_true_W": (3,),
    "theta_true": (),
    "theta_meas_ref": (),
    "theta_true_ref": (),
    "in_contact": (),
    "slip_speed": (),
    "slip_distance": (),
    "fault_active": (),
    "world_tick_us": (),
}
"""The series of the simulation's own record (what only the simulated world knows: the ground
truth, the injected faults' windows, the world's whole tick [us])."""

SERIES_SHAPES: dict[str, tuple[int, ...]] = {**CONTROLLER_SERIES, **GROUND_TRUTH_SERIES}
"""Every series of a one-finger simulated episode (``(4,)``: the finger's joint count)."""

__all__ = ["GROUND_TRUTH_SERIES", "PHASES", "SERIES_SHAPES", "EpisodeLog", "LogBuilder"]


@dataclass
class EpisodeLog(ControllerLog):
    """Arrays of one episode (both records, see the module docstring) and its metadata: a
    controller log with the simulation's ground-truth record beside it."""

    @property
    def has_ground_truth(self) -> bool:
        """The log holds the simulation's ground-truth record (a real hand's does not)."""
        return all(k in self.series for k in GROUND_TRUTH_SERIES)

    @property
    def controller(self) -> ControllerLog:
        """The controller log alone (the series any world records)."""
        return ControllerLog(
            {k: v for k, v in self.series.items() if k not in GROUND_TRUTH_SERIES}, self.meta
        )

    @classmethod
    def of(cls, controller: ControllerLog, truth: dict[str, np.ndarray] | None = None,
           meta: dict[str, Any] | None = None) -> EpisodeLog:  # fmt: skip
        """An episode of a controller log and (optionally) a ground-truth record and its
        metadata (merged over the controller's)."""
        return cls({**controller.series, **(truth or {})}, {**controller.meta, **(meta or {})})

    def save(self, path: str | Path) -> Path:
        """Write the log atomically to ``path`` (``.npz``, mode 0666 less the umask); return
        the path.

        Raises:
            OutputPathError: ``path`` is a folder or cannot be written.
        """
        return write_log(path, self.series, self.meta, tuple(GROUND_TRUTH_SERIES))

    def export_mcap(self, path: str | Path) -> Path:
        """Write both records as MCAP (:func:`~qpfinger.loop.mcap_export.export_mcap`; the
        ground truth's channels say so in their metadata)."""
        from qpfinger.loop.mcap_export import export_mcap

        return export_mcap(self.series, self.meta, path, tuple(GROUND_TRUTH_SERIES))

    @classmethod
    def load(cls, path: str | Path) -> EpisodeLog:
        """Read a log written by :meth:`save` (or a controller log, or a format-1 log).

        Raises:
            DataFileError: missing, truncated or corrupted file, a newer format, or missing
                controller series (or only part of the ground truth).
        """
        series, meta, _ = read_log(path, "episode log")
        missing = [k for k in CONTROLLER_SERIES if k not in series]
        truth = [k for k in GROUND_TRUTH_SERIES if k in series]
        if truth and len(truth) < len(GROUND_TRUTH_SERIES):
            # format 1 had no world_tick_us: its ticks' tick_us are the world's
            if "world_tick_us" not in series and "tick_us" in series:
                series["world_tick_us"] = series["tick_us"]
            missing += [k for k in GROUND_TRUTH_SERIES if k not in series]
        if missing:
            raise DataFileError(f"episode log {path} lacks the series {missing}")
        return cls(series, meta)


class LogBuilder(SeriesBuilder):
    """Preallocated arrays of both records filled one control tick at a time.

    Args:
        capacity: ticks allocated at first (the arrays grow when needed).
        nv: joints of the logged finger (the width of q, v and tau).
    """

    def __init__(self, capacity: int, nv: int = 4) -> None:
        super().__init__({k: ((nv,) if s == (4,) else s) for k, s in SERIES_SHAPES.items()},
                         capacity)  # fmt: skip

    def build(self, meta: dict[str, Any]) -> EpisodeLog:
        """The finished log (arrays trimmed to the ticks recorded)."""
        return EpisodeLog(self.arrays(), meta)
