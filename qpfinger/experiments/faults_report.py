"""The faults table of a comparison: for each episode with injected faults, whether the
controller detected each fault and how fast, whether the TASK recovered from it and how fast,
and the worst torque.

Recovered means the task recovered, not merely that the fingertip touched something again.
The task is **back** at a control tick t when, over the hold window [t, t + RECOVERY_HOLD]
(0.25 s), the controller is in the direction phase, the fingertip is in contact and does not
slip (true sliding speed at most the episode's slip threshold, 1 mm/s) at every tick, and
theta_meas_ref, the measured direction's angle to the reference (the target, or for a target
outside the friction cone the closest direction on the cone), is at most
:data:`~qpfinger.experiments.metrics.SUCCESS_ANGLE` (0.05 rad) at t and in the mean over the
window. The first such tick t_r also
starts a clean stretch: no contact loss (debounced as in the metrics) and no slip from t_r to
the end of the episode, or to the start of the next fault.

* A fault that ends at t_e (NaN frames, dropped frames, a frozen or saturated sensor, a bump,
  a solver failure): ``time_to_recover_s`` = t_r - t_e for the first t_r >= t_e that is back
  and starts a clean stretch; **recovered** when that is at most RECOVERY_TIME (1 s).
* A persistent fault (extra latency or noise, a friction drop, model mismatch): judged at the
  end, on the final window of the metrics (the last 0.5 s): recovered when over it the mean
  theta_meas_ref is at most 0.05 rad and every tick is in contact, in the direction phase and
  not slipping; ``time_to_recover_s`` = t_r - (start of the fault) for the first t_r after
  the fault started that is back and starts a clean stretch to the end (None when not
  recovered).

For a fault that ends, ``time_to_recover_s`` is also given when it exceeds 1 s (then not
recovered), and None when the task never came back.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.experiments.metrics import FINAL_WINDOW, SUCCESS_ANGLE, count_contact_losses
from qpfinger.simulation.episode_log import PHASES, EpisodeLog

DETECTED_AS: dict[str, tuple[str, ...]] = {
    "nan_frames": ("non_finite",),
    "drop_frames": ("stale",),
    "freeze_sensor": ("frozen", "stale"),
    "saturate": ("saturated",),
    "extra_latency": ("late",),
    "noise": ("noisy",),
    "friction_drop": ("contact_unstable",),
    "bump": ("contact_unstable",),
    "solver_fail": ("solver_failure",),
    "mass_mismatch": ("model_mismatch",),
    "joint_friction": ("model_mismatch",),
    "torque_offset": ("model_mismatch",),
}
"""Which events of the loop count as detecting each injected fault."""

DETECTION_WINDOW = 0.5  # [s] after the end of a fault, a detection still counts
RECOVERY_TIME = 1.0  # [s] after the end of a fault, the task must be back within this
RECOVERY_HOLD = 0.25  # [s] the task must stay back this long to count as back


class _Task:
    """Per-tick state of the task in one log: back (with the hold window) and clean."""

    def __init__(self, log: EpisodeLog) -> None:
        s = log.series
        self.t = s["t"]
        n = len(self.t)
        threshold = float(log.meta.get("slip_threshold", 1e-3))
        self.in_contact = s["in_contact"]
        self.slip = s["slip_speed"] > threshold
        good = (self.in_contact > 0.5) & ~self.slip & (s["phase"] == PHASES["direction"])
        theta = s["theta_meas_ref"]
        finite = np.isfinite(theta)
        # window [t_i, t_i + hold] of every tick, as index ranges [i, end_i)
        self.window_end = np.searchsorted(self.t, self.t + RECOVERY_HOLD - 1e-9, side="right")
        good_sum = np.concatenate([[0], np.cumsum(good)])
        theta_sum = np.concatenate([[0.0], np.cumsum(np.where(finite, theta, 0.0))])
        finite_sum = np.concatenate([[0], np.cumsum(finite)])
        i = np.arange(n)
        e = self.window_end
        count = e - i
        n_finite = finite_sum[e] - finite_sum[i]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_theta = (theta_sum[e] - theta_sum[i]) / n_finite
        self.back = (
            (good_sum[e] - good_sum[i] == count)
            & (n_finite > 0)
            & (mean_theta <= SUCCESS_ANGLE)
            & (np.where(finite, theta, np.inf) <= SUCCESS_ANGLE)
        )
        self.good = good
        self.theta = theta

    def clean_until(self, i: int, horizon: float) -> bool:
        """No contact loss and no slip from tick ``i`` to time ``horizon``."""
        sel = slice(i, int(np.searchsorted(self.t, horizon, side="right")))
        if np.any(self.slip[sel]):
            return False
        return count_contact_losses(self.in_contact[sel], self.t[sel]) == 0

    def first_back(self, after: float, horizon: float) -> int | None:
        """The first tick at or after ``after`` that is back and clean until ``horizon``."""
        for i in np.flatnonzero(self.back & (self.t >= after - 1e-9)):
            if self.clean_until(int(i), horizon):
                return int(i)
        return None

    def final_ok(self) -> bool:
        """The final window (last FINAL_WINDOW) holds the task: contact, no slip, direction
        phase at every tick and mean theta_meas_ref <= SUCCESS_ANGLE."""
        sel = self.t >= self.t[-1] - FINAL_WINDOW
        theta = self.theta[sel]
        theta = theta[np.isfinite(theta)]
        return bool(np.all(self.good[sel]) and theta.size and np.mean(theta) <= SUCCESS_ANGLE)


def fault_rows(log: EpisodeLog, formulation: str) -> list[dict[str, Any]]:
    """Rows of the faults table for one episode (empty without faults)."""
    windows = log.meta.get("faults", {})
    if not windows:
        return []
    s = log.series
    t = s["t"]
    if len(t) == 0:
        return []
    t_end = float(t[-1])
    events = log.meta.get("fault_events", [])
    tau_max = np.asarray(log.meta["limits_tau_max"])
    worst = float(np.max(np.abs(s["tau"]) / tau_max))
    task = _Task(log)
    starts = sorted(float(a) for a, _ in windows.values())
    rows = []
    has_solver = log.meta.get("controller", {}).get("solver") is not None
    for name, (start, end) in windows.items():
        persistent = end < 0
        detect_until = t_end if persistent else end + DETECTION_WINDOW
        kinds = DETECTED_AS.get(name, ())
        detections = [
            e["t"] for e in events if e["what"] in kinds and start - 1e-9 <= e["t"] <= detect_until
        ]
        detected: bool | None = bool(detections)
        if name == "solver_fail" and not has_solver:
            detected = None  # a controller without a solver: nothing to fail
        if persistent:
            recovered = task.final_ok()
            i = task.first_back(start, t_end) if recovered else None
            ttr = None if i is None else float(t[i] - start)
        else:
            later = [a for a in starts if a > end + 1e-9]
            horizon = min([t_end, *later])
            i = task.first_back(end, horizon)
            ttr = None if i is None else float(t[i] - end)
            recovered = ttr is not None and ttr <= RECOVERY_TIME + 1e-9
        rows.append(
            {
                "scenario": log.meta["scenario"]["name"],
                "formulation": formulation,
                "fault": name,
                "persistent": persistent,
                "detected": detected,
                "time_to_detect_s": (detections[0] - start) if detections else None,
                "recovered": recovered,
                "time_to_recover_s": ttr,
                "worst_torque_ratio": worst,
            }
        )
    return rows


def faults_table(out_dir: Path, episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Faults rows of every episode of a run folder."""
    rows: list[dict[str, Any]] = []
    for e in episodes:
        if e.get("error"):
            continue
        p = out_dir / "episodes" / f"{e['suite']}__{e['scenario']}__{e['formulation']}.npz"
        if p.is_file():
            log = EpisodeLog.load(p)
            rows += fault_rows(log, e["formulation"])
    return rows
