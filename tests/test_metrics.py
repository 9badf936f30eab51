"""Episode metrics on hand-made logs: losses, slip, final angles, success."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.experiments.metrics import episode_metrics
from qpfinger.simulation.episode_log import SERIES_SHAPES, EpisodeLog
from qpfinger.simulation.runner import reference_direction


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
    th = np.full(400, 0.2)
    m = episode_metrics(_log(slip_speed=slip, theta_meas_ref=th, theta_true_ref=th))
    assert m.slip_fraction == pytest.approx(20 / 300)
    assert not m.success
    assert "slip" in m.failure_reason and "theta_meas_final" in m.failure_reason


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
    d, ok = reference_direction(inside, n, mu=0.5)
    assert ok and np.allclose(d, inside)
    outside = np.array([np.sin(1.0), 0.0, np.cos(1.0)])
    d, ok = reference_direction(outside, n, mu=0.5)
    assert not ok
    assert np.arccos(d @ n) == pytest.approx(np.arctan(0.5))
    assert d[1] == pytest.approx(0.0) and d[0] > 0  # same plane, same side
