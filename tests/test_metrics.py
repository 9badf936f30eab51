"""Episode metrics on hand-made logs: losses, slip, final angles, success."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.experiments.metrics import episode_metrics
from qpfinger.geometry import closest_direction_in_cone
from qpfinger.simulation.episode_log import SERIES_SHAPES, EpisodeLog


def _log(
    n: int = 400, dt: float = 0.003, calibrated: bool = False, **series: np.ndarray
) -> EpisodeLog:
    s = {k: np.zeros((n, *shape)) for k, shape in SERIES_SHAPES.items()}
    s["t"] = np.arange(n) * dt
    s["phase"][100:] = 1
    s["in_contact"][50:] = 1
    s["normal_true_W"][:] = [0, 0, -1]
    s["f_true_W"][:] = [0, 0, -0.5]
    s["tau"][:] = 0.1
    s["tick_us"][:] = 50.0
    s.update(series)
    meta = {
        "scenario": {"name": "syn", "sensor": {"calibrated": calibrated}},
        "controller": {"name": "c"},
        "finger": "index",
        "feasible": True,
        "normal_force_target": 0.5,
        "slip_threshold": 1e-3,
        "limits_tau_max": [0.2, 0.2, 0.2, 0.2],
        "object": {"friction": 0.8},
        "counts": {},
        "mujoco_warnings": {},
    }
    return EpisodeLog(s, meta)


def test_a_clean_episode_succeeds() -> None:
    n = 400
    k = np.arange(n) - 100.0  # the direction phase starts at tick 100
    th = np.where(k < 0, 0.3, 0.3 * np.exp(-np.clip(k, 0, None) / 40.0) + 0.005)
    m = episode_metrics(_log(theta_meas_ref=th, theta_true_ref=th))
    assert m.success, m.failure_reason
    assert m.contact_losses == 0 and m.slip_fraction == 0.0
    assert m.theta_meas_final_rad < 0.05
    assert m.normal_force_rel_error == pytest.approx(0.0)
    assert m.max_torque_ratio == pytest.approx(0.5)
    assert m.settle_time_s == pytest.approx(0.003 * 46, abs=0.004)  # 40 ln(0.3/0.095) ticks


def test_losses_are_debounced_and_counted() -> None:
    contact = np.ones(400)
    contact[:50] = 0
    contact[200:202] = 0  # 6 ms: not a loss
    contact[300:310] = 0  # 30 ms: a loss
    th = np.full(400, 0.01)
    m = episode_metrics(_log(in_contact=contact, theta_meas_ref=th, theta_true_ref=th))
    assert m.contact_losses == 1
    assert not m.success and "contact losses" in m.failure_reason


def test_slip_and_angles_make_failures() -> None:
    slip = np.zeros(400)
    slip[150:170] = 5e-3
    slid = np.cumsum(slip * 0.003) + 2e-3  # 2 mm before the direction phase do not count
    slid[:100] = np.linspace(0.0, 2e-3, 100)
    th = np.full(400, 0.2)
    m = episode_metrics(
        _log(slip_speed=slip, slip_distance=slid, theta_meas_ref=th, theta_true_ref=th)
    )
    assert m.slip_fraction == pytest.approx(20 / 300)
    assert m.slip_distance_mm == pytest.approx(0.3, abs=0.02)
    assert not m.success
    assert "slip" not in m.failure_reason  # 0.3 mm <= 0.5 mm
    assert "theta_meas_final" in m.failure_reason


def test_slip_is_a_distance_over_the_direction_phase() -> None:
    th = np.full(400, 0.01)
    creep = np.cumsum(np.full(400, 0.9e-3 * 0.003))  # 0.9 mm/s, below the old 1 mm/s
    m = episode_metrics(_log(slip_distance=creep, theta_meas_ref=th, theta_true_ref=th))
    assert m.slip_fraction == 0.0
    assert m.slip_distance_mm == pytest.approx(0.9 * 0.9, abs=0.01)  # 0.9 s of phase
    assert not m.success and "slip 0.81 mm > 0.5 mm" in m.failure_reason
    small = np.cumsum(np.full(400, 0.4e-3 * 0.003))
    assert episode_metrics(_log(slip_distance=small, theta_meas_ref=th, theta_true_ref=th)).success


def test_calibrated_episode_also_needs_the_true_angle() -> None:
    meas = np.full(400, 0.01)
    true = np.full(400, 0.2)
    assert episode_metrics(_log(theta_meas_ref=meas, theta_true_ref=true)).success
    m = episode_metrics(_log(calibrated=True, theta_meas_ref=meas, theta_true_ref=true))
    assert not m.success and "calibrated" in m.failure_reason


@pytest.mark.parametrize("mode", ["reference", "in_situ", "my_calibration.json"])
def test_any_calibration_is_judged_on_the_true_angle(mode: str) -> None:
    """A fitted (or file) calibration is judged on theta_true like the ideal sensor; the
    metrics carry the mode and keep the boolean."""
    meas = np.full(400, 0.01)
    true = np.full(400, 0.2)
    log = _log(theta_meas_ref=meas, theta_true_ref=true)
    log.meta["scenario"]["sensor"] = {"calibration": mode}
    m = episode_metrics(log)
    assert not m.success and "theta_true_final" in m.failure_reason
    assert m.calibrated and m.calibration == mode
    assert m.to_json()["calibration"] == mode
    log.meta["scenario"]["sensor"] = {"calibration": "none"}
    m = episode_metrics(log)
    assert m.success and not m.calibrated and m.calibration == "none"


def test_reference_direction_is_the_cone_boundary_when_infeasible() -> None:
    n = np.array([0.0, 0.0, 1.0])
    inside = np.array([np.sin(0.3), 0.0, np.cos(0.3)])
    d, ok = closest_direction_in_cone(inside, n, mu=0.5)
    assert ok and np.allclose(d, inside)
    outside = np.array([np.sin(1.0), 0.0, np.cos(1.0)])
    d, ok = closest_direction_in_cone(outside, n, mu=0.5)
    assert not ok
    assert np.arccos(d @ n) == pytest.approx(np.arctan(0.5))
    assert d[1] == pytest.approx(0.0) and d[0] > 0  # same plane, same side


@pytest.mark.parametrize(("fn", "ok"), [(0.5, True), (0.59, True), (0.41, True), (0.61, False)])
def test_success_needs_the_normal_force_within_20_percent(fn: float, ok: bool) -> None:
    """The normal force counts for every formulation: a 22 % error fails, 18 % passes."""
    th = np.full(400, 0.01)
    f = np.zeros((400, 3))
    f[:, 2] = -fn
    m = episode_metrics(_log(theta_meas_ref=th, theta_true_ref=th, f_true_W=f))
    assert m.normal_force_rel_error == pytest.approx(abs(fn - 0.5) / 0.5)
    assert m.success is ok, m.failure_reason
    if not ok:
        assert m.failure_reason == "normal force 0.610 N is 22% off its target 0.500 N (> 20%)"


def test_settle_time_is_when_theta_true_stays_below_the_band() -> None:
    """A first crossing followed by an overshoot is not settled: the settling time is when
    theta_true enters 0.1 rad for good; an episode that ends above it has none."""
    n = 400
    k = np.arange(n) - 100.0
    th = np.where(k < 0, 0.3, 0.3 * np.exp(-np.clip(k, 0, None) / 40.0) + 0.005)
    th[200:230] = 0.15  # an excursion after the first crossing (tick 146)
    m = episode_metrics(_log(theta_meas_ref=th, theta_true_ref=th))
    assert m.settle_time_s == pytest.approx(0.003 * 130)
    ends_above = th.copy()
    ends_above[380:] = 0.186
    assert np.isnan(episode_metrics(_log(theta_true_ref=ends_above)).settle_time_s)
