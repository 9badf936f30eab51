"""Metrics of a grasp episode: did the object stay put, and did every contact's force turn
where it was wanted.

Per episode (:class:`GraspMetrics`): ``object_dropped`` (the object fell more than
:data:`DROP_DISTANCE` below its start, or lost every contact), the object's position and
rotation drift from its start at the end [mm, rad], and per contact
(:class:`ContactMetrics`): the distance it slid [mm], theta_meas_final and theta_true_final
(the measured and the TRUE force direction against the contact's feasible target, medians of
the last :data:`FINAL_WINDOW` s [rad]), whether its target was feasible (inside the friction
cone) and balanceable (the hand QP's planned force, the closest the object's balance allows,
ends within :data:`BALANCE_TOL` of it; a target that is not is judged against that planned
direction, as an infeasible one is against the closest direction on the cone), its
normal-force error (true normal force less its target, same window [N]).

Success: not dropped, drift <= :data:`MAX_DRIFT_MM` mm and <= :data:`MAX_DRIFT_RAD` rad, no
contact slid beyond :data:`MAX_SLIP_MM` mm, and every feasible contact target within
:data:`THETA_TOL` rad (measured; true as well where the sensor reads newtons, a calibrated
mode). Metrics that need the ground truth (true direction, true force, slip, the object's
pose) say so in their names (``true``) or are the simulator's by nature (pose, slip).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from qpfinger.geometry import angle_between, matrix_to_axis_angle
from qpfinger.simulation.grasp_runner import GraspEpisodeLog

DROP_DISTANCE = 0.02
"""[m] the object fell this far below its start: dropped."""
MAX_DRIFT_MM = 5.0
MAX_DRIFT_RAD = 0.1
MAX_SLIP_MM = 2.0
THETA_TOL = 0.05
"""[rad] a feasible contact target is reached within this angle."""
FINAL_WINDOW = 0.3
"""[s] the final values are medians over the last part of the episode."""
BALANCE_TOL = 0.05
"""[rad] a contact's target is not balanceable when the hand QP's planned force stays
farther than this from it (the object's balance does not allow it)."""


@dataclass(frozen=True)
class ContactMetrics:
    """One contact of a grasp episode (see the module docstring)."""

    finger: str
    slip_distance_mm: float
    theta_meas_final: float
    theta_true_final: float
    feasible: bool | None
    balanceable: bool | None
    normal_force_error: float
    target_reached: bool


@dataclass(frozen=True)
class GraspMetrics:
    """One grasp episode (see the module docstring)."""

    scenario: str
    controller: str
    object_dropped: bool
    object_position_drift_mm: float
    object_rotation_drift_rad: float
    contacts: tuple[ContactMetrics, ...]
    nonfinite_commands: int
    fallbacks: int
    success: bool

    def as_dict(self) -> dict[str, object]:
        """Plain data (reports, JSON)."""
        return asdict(self)


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise angle between (T, 3) vectors [rad] (NaN where either is zero or NaN)."""
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.einsum("ij,ij->i", a, b) / (na * nb)
    return np.arccos(np.clip(c, -1.0, 1.0))


def _final(x: np.ndarray, t: np.ndarray) -> float:
    window = x[t >= t[-1] - FINAL_WINDOW]
    window = window[np.isfinite(window)]
    return float(np.median(window)) if window.size else math.nan


def grasp_metrics(log: GraspEpisodeLog) -> GraspMetrics:
    """The metrics of one grasp episode (see the module docstring)."""
    s, meta = log.series, log.meta
    t = s["t"]
    pos = s["object_position"]
    p0 = np.asarray(meta["initial_object_position"], dtype=float)
    R0 = np.asarray(meta["initial_object_rotation"], dtype=float)
    fell = float(p0[2] - pos[:, 2].min())
    fingers = list(meta["fingers"])
    touching = np.zeros(len(t), dtype=bool)
    for f in fingers:
        touching |= s[f"in_contact:{f}"] > 0.5
    lost_all = bool((~touching[len(t) // 10 :]).any()) if len(t) > 10 else False
    dropped = fell > DROP_DISTANCE or lost_all
    drift_mm = 1e3 * float(np.linalg.norm(pos[-1] - p0))
    R_end = s["object_rotation"][-1]
    drift_rad = float(matrix_to_axis_angle(R_end @ R0.T)[1])
    calibrated = meta["scenario"]["sensor"]["calibration"] != "none"
    contacts = []
    for f in fingers:
        feasible = meta["feasible"].get(f)
        meas = _final(s[f"theta_meas:{f}"], t)
        true = _final(s[f"theta_true:{f}"], t)
        balanceable: bool | None = None
        planned = s.get(f"force_qp:{f}")
        last = t >= t[-1] - FINAL_WINDOW
        refs = s[f"reference:{f}"][last]
        if (planned is not None and feasible is not None
                and np.isfinite(planned[last]).all(axis=1).any()
                and np.isfinite(refs).all(axis=1).any()):  # fmt: skip
            plan = np.nanmean(planned[last], axis=0)
            ref = np.nanmean(refs, axis=0)
            if np.all(np.isfinite(plan)) and np.all(np.isfinite(ref)):
                balanceable = angle_between(plan, ref) <= BALANCE_TOL
                if not balanceable:  # judged against the balanced direction
                    meas = _final(_angles(s[f"f_meas:{f}"], planned), t)
                    true = _final(_angles(s[f"f_true:{f}"], planned), t)
        slip_mm = 1e3 * float(np.nanmax(s[f"slip_distance:{f}"]))
        fn_err = _final(s[f"normal_force_true:{f}"], t) - float(meta["normal_force_target"][f])
        reached = feasible is None or (meas <= THETA_TOL and (not calibrated or true <= THETA_TOL))
        contacts.append(
            ContactMetrics(f, slip_mm, meas, true, feasible, balanceable, fn_err, bool(reached))
        )
    counts = meta["counts"]
    ctrl = meta["controller"]
    name = ctrl.get("name") if isinstance(ctrl, dict) and "name" in ctrl else "per_finger"
    success = (
        not dropped
        and drift_mm <= MAX_DRIFT_MM
        and drift_rad <= MAX_DRIFT_RAD
        and all(c.slip_distance_mm <= MAX_SLIP_MM for c in contacts)
        and all(c.target_reached for c in contacts)
        and counts["nonfinite_commands"] == 0
    )
    return GraspMetrics(
        scenario=str(meta["scenario"]["name"]), controller=str(name), object_dropped=dropped,
        object_position_drift_mm=drift_mm, object_rotation_drift_rad=drift_rad,
        contacts=tuple(contacts), nonfinite_commands=int(counts["nonfinite_commands"]),
        fallbacks=int(counts["fallbacks"]), success=bool(success),
    )  # fmt: skip
