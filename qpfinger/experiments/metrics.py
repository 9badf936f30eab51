"""Numbers of one episode, from its :class:`~qpfinger.simulation.episode_log.EpisodeLog`.

The direction phase starts when the controller first enters it (phase 1) and runs to the end.
Final angles and the final normal force are means over the last 0.5 s (``FINAL_WINDOW``). Both
angles are reported: from the pseudo-force (what the controller sees, what the paper plots) and
from the true contact force MuJoCo knows.

An episode is a **success** when it reached the direction phase with no contact loss and at
most ``SLIP_DISTANCE_MM`` slid in it, no MuJoCo warning and no non-finite command,
theta_meas_final <= 0.05 rad (``SUCCESS_ANGLE``), theta_true_final too wherever the sensor is
calibrated in any way (``[sensor] calibration`` other than "none": the ideal sensor, a fitted
or a file calibration; ``calibrated`` is that boolean and ``calibration`` the mode), and the
true normal force within 20 % of its target (``normal_force_rel_error <=
SUCCESS_FORCE_ERROR``), for every formulation alike. A normal-force target beyond what the
finger can press in its pose (the loop's force bound at the first stable contact,
``force_feasible`` false) is judged against the clamped value the controller was given
(``normal_force_judged``).

A log without the simulation's ground truth (a controller log, the real hand's) gives what the
controller itself recorded: the direction phase, theta_meas_final (to the desired direction,
the reference needs the true normal), the torque ratio, solver failures, non-finite commands,
the tick's time; the metrics of :data:`GROUND_TRUTH_METRICS` are None and ``ground_truth``
says "needs ground truth", as does the failure reason (success needs the true force).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from qpfinger.simulation.episode_log import EpisodeLog

FINAL_WINDOW = 0.5  # [s]
SUCCESS_ANGLE = 0.05  # [rad]
SUCCESS_FORCE_ERROR = 0.2  # [-] |final mean normal force - target| / target
SETTLE_ANGLE = 0.1  # [rad] theta_true settles when it stays below this for good
LOSS_DEBOUNCE = 0.01  # [s] a contact loss must last this long to count
SLIP_DISTANCE_MM = 0.5  # [mm] most the fingertip may slide over the object in the direction phase
NEEDS_GROUND_TRUTH = "needs ground truth"
GROUND_TRUTH_METRICS: tuple[str, ...] = (
    "feasible", "theta_true_final_rad", "settle_time_s", "contact_losses", "slip_fraction",
    "slip_distance_mm", "normal_force_mean", "normal_force_rel_error", "friction_ratio_max",
    "mujoco_warnings",
)  # fmt: skip
"""The metrics only a simulator's ground truth gives (None in a controller log's metrics, and
``ground_truth`` says why)."""


@dataclass(frozen=True)
class EpisodeMetrics:
    """Per-episode figures (JSON names of ``compare-controllers``).

    Two tell a limit cycle from a stall: ``y_switch_rate_hz``, how often the stability output
    y changes per second of the direction phase [Hz] (0 when the contact stays "stable"), and
    ``theta_meas_swing_rad``, the 5th-95th percentile range of theta_meas over the final window
    [rad] (near 0 for a decay that stalls, the cycle's amplitude for an oscillation).
    """

    scenario: str
    formulation: str
    finger: str
    feasible: bool | None
    calibrated: bool
    success: bool
    reached_direction_phase: bool
    theta_meas_final_rad: float
    theta_true_final_rad: float
    settle_time_s: float
    contact_losses: int | None
    slip_fraction: float
    slip_distance_mm: float
    normal_force_mean: float
    normal_force_rel_error: float
    max_torque_ratio: float
    friction_ratio_max: float
    solver_failures: int
    nonfinite_commands: int
    mujoco_warnings: int | None
    tick_us_median: float
    tick_us_p99: float
    failure_reason: str = ""
    calibration: str = "none"
    y_switch_rate_hz: float = float("nan")
    theta_meas_swing_rad: float = float("nan")
    force_feasible: bool | None = None
    normal_force_judged: float = float("nan")
    friction_identified: str = "none"
    friction_coulomb_max_nm: float = float("nan")
    ground_truth: str = ""
    """"" when the log holds the ground truth, else :data:`NEEDS_GROUND_TRUTH` (the metrics
    of :data:`GROUND_TRUTH_METRICS` are then None, ``success`` False)."""

    def to_json(self) -> dict[str, Any]:
        """Plain-JSON dict (NaN becomes None)."""
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in asdict(self).items()
        }


def sensor_calibration(sensor: dict[str, Any]) -> str:
    """The calibration mode of a logged scenario's ``sensor`` table (logs written before the
    ``calibration`` key have ``calibrated``: true is "ideal", false "none")."""
    if "calibration" in sensor:
        return str(sensor["calibration"])
    return "ideal" if sensor.get("calibrated") else "none"


def count_contact_losses(in_contact: np.ndarray, t: np.ndarray) -> int:
    """Contact losses after the first contact that last at least LOSS_DEBOUNCE."""
    idx = np.flatnonzero(in_contact > 0.5)
    if idx.size == 0:
        return 0
    losses = 0
    i = int(idx[0])
    n = len(in_contact)
    while i < n:
        if in_contact[i] < 0.5:
            j = i
            while j < n and in_contact[j] < 0.5:
                j += 1
            end_t = t[j - 1] if j < n else t[-1]
            if end_t - t[i] >= LOSS_DEBOUNCE - 1e-9:
                losses += 1
            i = j
        else:
            i += 1
    return losses


def settling_time(t: np.ndarray, theta: np.ndarray, bound: float = SETTLE_ANGLE) -> float:
    """Settling time [s]: from ``t[0]`` until ``theta`` [rad] enters ``[0, bound)`` for good,
    i.e. the first sample after which every later sample is finite and below ``bound``; NaN
    when the last sample is not (a first crossing followed by an overshoot is not settled).

    Args:
        t: times of the direction phase [s], increasing.
        theta: the angle to the reference at those times [rad].
        bound: the settling band [rad].
    """
    inside = np.isfinite(theta) & (theta < bound)
    if not inside.size or not inside[-1]:
        return float("nan")
    outside = np.flatnonzero(~inside)
    first = int(outside[-1]) + 1 if outside.size else 0
    return float(t[first] - t[0])


def episode_metrics(log: EpisodeLog, formulation: str = "") -> EpisodeMetrics:
    """Compute :class:`EpisodeMetrics` of one episode; a log without ground truth (a
    controller log, e.g. of the real hand) gives the controller's metrics and says
    :data:`NEEDS_GROUND_TRUTH` for the others."""
    if not log.has_ground_truth:
        return _controller_metrics(log, formulation)
    return _episode_metrics(log, formulation)


def _direction_start(phase: np.ndarray) -> tuple[bool, int]:
    """(reached the direction phase, its first tick)."""
    dir_idx = np.flatnonzero(phase == 1)
    reached = dir_idx.size > 0
    return reached, int(dir_idx[0]) if reached else len(phase)


def _final_mean(values: np.ndarray, window: np.ndarray) -> float:
    """Mean of the finite values in the window (NaN when there are none)."""
    vals = values[window]
    vals = vals[np.isfinite(vals)]
    return float(np.mean(vals)) if vals.size else float("nan")


def _tick_stats(tick_us: np.ndarray) -> tuple[float, float]:
    """(median, p99) of the tick's compute time [us]."""
    tick = tick_us[np.isfinite(tick_us)]
    if not tick.size:
        return float("nan"), float("nan")
    return float(np.median(tick)), float(np.percentile(tick, 99))


def _switching(
    s: dict[str, np.ndarray], theta: str, window: np.ndarray, reached: bool, start: int
) -> tuple[float, float]:
    """(theta's 5th-95th percentile swing over the final window [rad], y switches per second
    of the direction phase [1/s]): what tells a limit cycle from a stall."""
    vals = s[theta][window]
    vals = vals[np.isfinite(vals)]
    swing = float(np.percentile(vals, 95) - np.percentile(vals, 5)) if vals.size else math.nan
    t = s["t"]
    rate = math.nan
    if reached and len(t) - start > 1 and t[-1] > t[start]:
        y_dir = s["y"][start:] > 0.5
        rate = float(np.count_nonzero(y_dir[1:] != y_dir[:-1]) / (t[-1] - t[start]))
    return swing, rate


def _controller_metrics(log: EpisodeLog, formulation: str) -> EpisodeMetrics:
    """The metrics of a controller log alone (no ground truth)."""
    s = log.series
    meta = log.meta
    t = s["t"]
    sc = meta.get("scenario", {})
    reached, start = _direction_start(s["phase"])
    window = (t >= t[-1] - FINAL_WINDOW) & (np.arange(len(t)) >= start) if len(t) else t > 0
    theta_meas = _final_mean(s["theta_meas"], window)
    swing, rate = _switching(s, "theta_meas", window, reached, start)
    tau_max = np.asarray(meta["limits_tau_max"])
    max_ratio = float(np.max(np.abs(s["tau"]) / tau_max)) if len(t) else 0.0
    counts = meta.get("counts", {})
    calibration = sensor_calibration(sc.get("sensor", {})) if sc else str(
        meta.get("calibration", "none"))  # fmt: skip
    median, p99 = _tick_stats(s["tick_us"])
    nan = float("nan")
    return EpisodeMetrics(
        scenario=str(sc.get("name", meta.get("name", ""))),
        formulation=formulation or str(meta.get("controller", {}).get("name", "")),
        finger=str(meta.get("finger", "")),
        feasible=None,
        calibrated=calibration != "none",
        success=False,
        reached_direction_phase=reached,
        theta_meas_final_rad=theta_meas,
        theta_true_final_rad=nan,
        settle_time_s=nan,
        contact_losses=None,
        slip_fraction=nan,
        slip_distance_mm=nan,
        normal_force_mean=nan,
        normal_force_rel_error=nan,
        max_torque_ratio=max_ratio,
        friction_ratio_max=nan,
        solver_failures=int(counts.get("solver_failures", 0)),
        nonfinite_commands=int(counts.get("nonfinite_commands", 0)),
        mujoco_warnings=None,
        tick_us_median=median,
        tick_us_p99=p99,
        failure_reason=f"success {NEEDS_GROUND_TRUTH}",
        calibration=calibration,
        y_switch_rate_hz=rate,
        theta_meas_swing_rad=swing,
        ground_truth=NEEDS_GROUND_TRUTH,
    )


def _episode_metrics(log: EpisodeLog, formulation: str) -> EpisodeMetrics:
    """The metrics of a simulated episode (controller log and ground truth)."""
    s = log.series
    meta = log.meta
    t = s["t"]
    sc = meta["scenario"]
    phase = s["phase"]
    dir_idx = np.flatnonzero(phase == 1)
    reached = dir_idx.size > 0
    start = int(dir_idx[0]) if reached else len(t)
    window = (t >= t[-1] - FINAL_WINDOW) & (np.arange(len(t)) >= start)
    feasible = meta.get("feasible")

    def final(name: str) -> float:
        vals = s[name][window]
        vals = vals[np.isfinite(vals)]
        return float(np.mean(vals)) if vals.size else float("nan")

    theta_meas = final("theta_meas_ref")
    swing, y_switch_rate = _switching(s, "theta_meas_ref", window, reached, start)
    theta_true = final("theta_true_ref")
    settle = settling_time(t[start:], s["theta_true_ref"][start:]) if reached else float("nan")
    losses = count_contact_losses(s["in_contact"], t)
    losses_dir = count_contact_losses(s["in_contact"][start:], t[start:]) if reached else 0
    slip_dir = s["slip_speed"][start:] > meta.get("slip_threshold", 1e-3)
    slip_fraction = float(np.mean(slip_dir)) if reached and slip_dir.size else 0.0
    slid = s["slip_distance"][start:] if reached else np.zeros(0)
    slip_mm = float(1e3 * (slid[-1] - slid[0])) if slid.size else 0.0
    # a target beyond what the finger can press in its pose is judged against the clamped
    # value the controller was given (as an infeasible direction against the cone)
    clamped = meta.get("normal_force_clamped")
    fn_target = float(meta.get("normal_force_target", 0.5) if clamped is None else clamped)
    f_true = s["f_true_W"]
    n_true = s["normal_true_W"]
    fn = np.einsum("ij,ij->i", f_true, np.nan_to_num(n_true))
    fn_w = fn[window]
    fn_mean = float(np.mean(fn_w)) if fn_w.size else float("nan")
    fn_err = abs(fn_mean - fn_target) / fn_target if fn_w.size else float("nan")
    tau_max = np.asarray(meta["limits_tau_max"])
    max_ratio = float(np.max(np.abs(s["tau"]) / tau_max)) if len(t) else 0.0
    mu = float(meta["object"]["friction"])
    ft = f_true - fn[:, None] * np.nan_to_num(n_true)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.linalg.norm(ft, axis=1) / (mu * fn)
    sel = (np.arange(len(t)) >= start) & (fn > 0.05) & np.isfinite(ratio)
    friction_ratio = float(np.max(ratio[sel])) if np.any(sel) else float("nan")
    counts = meta.get("counts", {})
    warnings = int(sum(meta.get("mujoco_warnings", {}).values()))
    calibration = sensor_calibration(sc["sensor"])
    calibrated = calibration != "none"
    reasons = []
    if not reached:
        reasons.append("never reached the direction phase")
    if losses_dir:
        reasons.append(f"{losses_dir} contact losses")
    if slip_mm > SLIP_DISTANCE_MM:
        reasons.append(f"slip {slip_mm:.2f} mm > {SLIP_DISTANCE_MM} mm in the direction phase")
    if not (theta_meas <= SUCCESS_ANGLE):
        reasons.append(f"theta_meas_final {theta_meas:.3f} rad > {SUCCESS_ANGLE}")
    if calibrated and not (theta_true <= SUCCESS_ANGLE):
        reasons.append(
            f"theta_true_final {theta_true:.3f} rad > {SUCCESS_ANGLE} (calibrated: {calibration})"
        )
    if reached and not (fn_err <= SUCCESS_FORCE_ERROR):
        reasons.append(
            f"normal force {fn_mean:.3f} N is {fn_err:.0%} off its target {fn_target:.3f} N "
            f"(> {SUCCESS_FORCE_ERROR:.0%})"
        )
    if warnings:
        reasons.append(f"MuJoCo warnings {meta.get('mujoco_warnings')}")
    if counts.get("nonfinite_commands", 0):
        reasons.append("non-finite commands")
    tick = s["tick_us"][np.isfinite(s["tick_us"])]
    return EpisodeMetrics(
        scenario=str(sc["name"]),
        formulation=formulation or str(meta["controller"].get("name", "")),
        finger=str(meta["finger"]),
        feasible=feasible,
        calibrated=calibrated,
        success=not reasons,
        reached_direction_phase=reached,
        theta_meas_final_rad=theta_meas,
        theta_true_final_rad=theta_true,
        settle_time_s=settle,
        contact_losses=losses,
        slip_fraction=slip_fraction,
        slip_distance_mm=slip_mm,
        normal_force_mean=fn_mean,
        normal_force_rel_error=fn_err,
        max_torque_ratio=max_ratio,
        friction_ratio_max=friction_ratio,
        solver_failures=int(counts.get("solver_failures", 0)),
        nonfinite_commands=int(counts.get("nonfinite_commands", 0)),
        mujoco_warnings=warnings,
        tick_us_median=float(np.median(tick)) if tick.size else float("nan"),
        tick_us_p99=float(np.percentile(tick, 99)) if tick.size else float("nan"),
        failure_reason="; ".join(reasons),
        calibration=calibration,
        y_switch_rate_hz=y_switch_rate,
        theta_meas_swing_rad=swing,
        force_feasible=meta.get("force_feasible"),
        normal_force_judged=fn_target,
        **_friction_fields(meta.get("joint_friction")),
    )


def _friction_fields(report: dict[str, Any] | None) -> dict[str, Any]:
    """``friction_identified`` ("separated" when every joint's Coulomb friction was told
    apart, "one_way" when some joint moved one way only, "none") and the largest identified
    Coulomb friction [N m], from the episode's ``joint_friction`` report."""
    if not report:
        return {}
    fin = report["final"]
    conv, one = list(fin["converged"]), list(fin["one_way"])
    kind = "separated" if all(conv) else ("one_way" if any(one) or any(conv) else "none")
    fc = [float(x) for x, ok in zip(fin["coulomb"], conv, strict=True) if ok]
    return {"friction_identified": kind,
            "friction_coulomb_max_nm": max(fc) if fc else float("nan")}  # fmt: skip
