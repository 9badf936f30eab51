"""The closed loop on the real world, sensor, classifier and controllers."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.control import build_controller
from qpfinger.experiments.metrics import episode_metrics
from qpfinger.scenario import parse_suite
from qpfinger.simulation.runner import run_episode

BASE = {
    "name": "s",
    "finger": "index",
    "duration": 2.0,
    "seed": 3,
    "object": {"shape": "box", "size": [0.02, 0.02, 0.01], "friction": 0.8},
    "approach": {"q_contact": [0.0, 0.6, 0.6, 0.5]},
    "target": {"frame": "normal", "angle": 0.3},
}


def _scenario(**over: object):
    d = {**BASE, **over}
    return parse_suite({"scenario": [d]}).scenarios[0]


@pytest.fixture(scope="module")
def baseline_log():
    return run_episode(_scenario(), build_controller("paper_proportional.toml"), record_frames=True)


def test_rates_and_series(baseline_log) -> None:
    log = baseline_log
    t = log["t"]
    np.testing.assert_allclose(np.diff(t), 0.003, atol=1e-9)  # 333 Hz control on 1 kHz physics
    assert log.n == pytest.approx(2.0 / 0.003, abs=2)
    stamps = np.array([f[0] for f in log.meta["frames"]])
    np.testing.assert_allclose(np.diff(stamps), 1 / 150, atol=1.5e-3)  # 150 Hz tactile
    assert log["q"].shape == (log.n, 4) and log["f_true_W"].shape == (log.n, 3)
    assert np.all(np.isfinite(log["tau"]))
    tau_max = np.asarray(log.meta["limits_tau_max"])
    assert np.all(np.abs(log["tau"]) <= tau_max + 1e-12)
    assert log.meta["mujoco_warnings"] == {}


def test_the_loop_makes_contact_and_switches_to_direction_control(baseline_log) -> None:
    log = baseline_log
    assert log["in_contact"][-1] == 1.0
    first_contact = np.flatnonzero(log["in_contact"] > 0)[0]
    first_direction = np.flatnonzero(log["phase"] == 1)[0]
    assert first_direction > first_contact  # y = 1 only once the contact is there
    assert log.meta["desired_direction_W"] is not None
    assert log.meta["feasible"] is True
    fn = np.einsum("ij,ij->i", log["f_true_W"], np.nan_to_num(log["normal_true_W"]))
    assert np.all(fn[log["phase"] == 1] > 0)  # pressing: f . n > 0


def test_measured_direction_matches_truth_with_a_calibrated_sensor() -> None:
    """The calibrated sensor's force direction against MuJoCo's, on every tick of established
    contact (from 0.1 s after the first one). Not on the direction-control ticks only: with
    the paper's law the classifier toggles between approach and direction control, each
    switch starts a fast turn of the force that the 150 Hz sensor (5 ms latency) follows a
    few ticks late, so the error on those ticks would measure the toggling, not the sensor."""
    log = run_episode(
        _scenario(sensor={"calibrated": True}), build_controller("paper_proportional.toml")
    )
    assert np.any(log["phase"] == 1)  # direction control does run
    contact = log["in_contact"] > 0
    t_contact = log["t"][np.flatnonzero(contact)[0]]
    sel = contact & (log["t"] > t_contact + 0.1) & (log["contact_valid"] > 0)
    assert sel.sum() > 0.5 * log.n
    from qpfinger.geometry import angle_between

    err = [
        angle_between(a, b) for a, b in zip(log["f_meas_W"][sel], log["f_true_W"][sel], strict=True)
    ]
    assert np.median(err) < 0.1


def test_nan_frames_are_detected_and_never_reach_the_hand() -> None:
    sc = _scenario(faults={"nan_frames_at": 1.2, "nan_frames_duration": 0.1})
    for recipe in ("paper_proportional.toml", "qp_direction.toml"):
        log = run_episode(sc, build_controller(recipe))
        assert any(
            e["what"] == "non_finite" and 1.2 <= e["t"] <= 1.35 for e in log.meta["fault_events"]
        ), log.meta["fault_events"]
        assert np.all(np.isfinite(log["tau"]))
        m = episode_metrics(log)
        assert m.nonfinite_commands == 0 and m.mujoco_warnings == 0
        assert log["in_contact"][-1] == 1.0  # contact kept or regained after the fault
