"""The estimator of a scenario's calibration mode (qpfinger.simulation.sensor_calibration):
modes, the cache, calibration files, and a closed loop whose true force follows the measured
one with a fitted calibration."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import qpfinger.simulation.runner as runner
from qpfinger.control.factory import build_controller, default_formulations
from qpfinger.exceptions import CalibrationError, ConfigError, DataFileError
from qpfinger.experiments.metrics import episode_metrics
from qpfinger.hand import HandModel
from qpfinger.scenario import load_suite, parse_suite
from qpfinger.simulation.sensor_calibration import (
    cache_dir,
    calibrated_estimator,
    sensor_calibration,
)
from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor
from qpfinger.types import ContactPoint


@pytest.fixture(scope="module")
def layout(hand_model: HandModel) -> TaxelLayout:
    return TaxelLayout.load("index", description=hand_model.description)


def _frame(layout: TaxelLayout, settings: TactileSensorSettings) -> tuple[Any, np.ndarray]:
    assert layout.surface is not None
    p, n = layout.surface.from_chart(np.array([0.1]), np.array([0.026]))
    force = 1.2 * n[0] + np.array([0.0, 0.0, 0.3])
    c = ContactPoint(p[0], n[0], force, 0.0)
    return XelaSensor(layout, settings).measure(0.0, [c], np.zeros(3), np.eye(3)), force


def test_modes_none_and_ideal(layout: TaxelLayout) -> None:
    raw, newtons = calibrated_estimator(layout, TactileSensorSettings(), "none")
    assert not newtons and not raw.in_newtons
    ideal_settings = TactileSensorSettings(calibrated=True)
    est, newtons = calibrated_estimator(layout, ideal_settings, "ideal")
    assert newtons
    frame, force = _frame(layout, ideal_settings)
    assert np.linalg.norm(est.estimate(frame, np.eye(3)).force_W - force) < 0.1
    with pytest.raises(ConfigError, match="calibrated=True"):
        calibrated_estimator(layout, TactileSensorSettings(), "ideal")


def test_reference_and_in_situ_are_fitted_once_and_cached(
    layout: TaxelLayout, hand_model: HandModel, tmp_path: Path
) -> None:
    """The first call fits (on the rig) and writes the cache; the next reads it; another seed
    is another calibration; rate and latency do not change it. The cache is the test run's
    folder (QPFINGER_CACHE_DIR), not the package folder."""
    assert str(cache_dir()) == os.environ["QPFINGER_CACHE_DIR"]
    s = TactileSensorSettings(seed=7)
    est, newtons = calibrated_estimator(layout, s, "reference", hand_model)
    assert newtons and est.in_newtons
    files = sorted((cache_dir() / "calibration").glob("reference_index_seed7_*.json"))
    assert len(files) == 1
    stamp = files[0].stat().st_mtime_ns
    again = sensor_calibration("index", replace(s, rate_hz=500.0, latency_s=0.0), "reference")
    assert files[0].stat().st_mtime_ns == stamp  # read from the cache, not refitted
    np.testing.assert_array_equal(again.force_map.weights, est.force_map.weights)  # type: ignore[union-attr]
    other = sensor_calibration("index", replace(s, seed=8), "reference", hand=hand_model)
    assert not np.array_equal(other.force_map.weights, again.force_map.weights)
    frame, force = _frame(layout, s)
    e = est.estimate(frame, np.eye(3))
    angle = np.degrees(
        np.arccos(e.force_W @ force / np.linalg.norm(e.force_W) / np.linalg.norm(force))
    )
    assert angle < 3.0 and abs(np.linalg.norm(e.force_W) / np.linalg.norm(force) - 1) < 0.08
    situ, _ = calibrated_estimator(layout, s, "in_situ", hand_model)
    assert situ.force_map is not None and situ.force_map is not est.force_map
    # a broken cache entry is refitted, not trusted
    files[0].write_text("{broken")
    fixed = sensor_calibration("index", s, "reference", hand=hand_model)
    np.testing.assert_array_equal(fixed.force_map.weights, again.force_map.weights)


def test_a_calibration_file_mode(
    layout: TaxelLayout, hand_model: HandModel, tmp_path: Path
) -> None:
    s = TactileSensorSettings(seed=7)
    cal = sensor_calibration("index", s, "reference", hand=hand_model)
    path = cal.save(tmp_path / "mine.json")
    est, newtons = calibrated_estimator(layout, s, str(path))
    assert newtons
    np.testing.assert_array_equal(est.force_map.weights, cal.force_map.weights)  # type: ignore[union-attr]
    with pytest.raises(CalibrationError, match="for finger 'index', not 'ring'"):
        calibrated_estimator(TaxelLayout.load("ring"), s, str(path))
    with pytest.raises(DataFileError, match="does not exist"):
        calibrated_estimator(layout, s, str(tmp_path / "nope.json"))
    with pytest.raises(ConfigError):
        calibrated_estimator(layout, s, " ")


def test_the_true_force_follows_the_measured_one_with_a_fitted_calibration() -> None:
    """index_cylinder_pad of the default suite (uncalibrated sensor, seed 5) with the QP: read
    raw, the true direction ends 0.09 rad from the target while the measured one is within
    0.01; read through the reference calibration fitted for this sensor, the true final
    angle follows the measured one within 0.015 rad (measured: 0.013 vs 0.003) and is within
    0.05 rad of the target. (On the flat pads part of the line contact lies beyond the array's
    proximal row, which no calibration can see: test_contact_estimator's edge share.)"""
    suite = load_suite("default.toml")
    scenario = suite.get("index_cylinder_pad")
    recipe = {p.stem: p for p in default_formulations()}["qp_direction"]
    out = {}
    for mode in ("none", "reference"):
        sc = scenario.model_copy(
            update={"sensor": scenario.sensor.model_copy(update={"calibration": mode})}
        )
        out[mode] = episode_metrics(runner.run_episode(sc, build_controller(recipe)))
    raw, ref = out["none"], out["reference"]
    assert raw.theta_meas_final_rad < 0.05 and raw.theta_true_final_rad > 0.06
    assert abs(ref.theta_true_final_rad - ref.theta_meas_final_rad) < 0.015
    assert ref.theta_true_final_rad < 0.05 and ref.calibration == "reference"
    assert ref.success and ref.contact_losses == 0 and ref.slip_fraction == 0.0


def test_a_press_beyond_the_thumbs_torques_is_clamped_to_what_it_can_press() -> None:
    """The thumb on a 28.5 mm sphere asked for 2.67 N with the ideal sensor: at its torque
    limits the hand makes about 2 N. Before the direction phase the loop bounds the target by
    what the thumb's torques can press in its pose through the contact Jacobian (0.9 of the
    caps: 1.95 N), reports it (force_feasible false) and judges the force against it. (Before
    the bound the normal-force PI raised its command towards 2.67 N and bounds that followed
    the command made the QP infeasible for 245 ticks; bounds that bracket the target and the
    command kept it solvable, and the clamp keeps the target within the hand's reach.)"""
    suite = parse_suite({"scenario": [{
        "name": "thumb_hard_press", "finger": "thumb", "seed": 25232,
        "object": {"shape": "sphere", "size": [0.0285], "friction": 0.97},
        "approach": {"q_contact": [1.0, 0.3, 0.4, 0.4]},
        "target": {"frame": "normal", "angle": 0.184, "normal_force": 2.67},
        "sensor": {"rate_hz": 896.0, "latency_s": 0.0092, "noise_scale": 2.78,
                   "calibration": "ideal"},
        "mismatch": {"link_mass_scale": 1.0, "joint_friction": 0.003, "torque_offset": -0.0034},
        "control": {"friction_estimate": 0.795},
    }]})  # fmt: skip
    recipe = {p.stem: p for p in default_formulations()}["qp_direction"]
    log = runner.run_episode(suite.get("thumb_hard_press"), build_controller(recipe))
    m = episode_metrics(log)
    assert m.force_feasible is False and log.meta["normal_force_target"] == 2.67
    assert 1.6 < m.normal_force_judged < 2.3  # the bound of this pose (1.95 N)
    assert m.normal_force_judged == log.meta["normal_force_reachable"]
    events = {e["what"] for e in log.meta["fault_events"]}
    assert "force_infeasible" in events
    # the approach closes the thumb one way: its friction is reported, not separated
    fric = log.meta["joint_friction"]["at_contact"]
    assert "friction_not_identified" in events and not any(fric["converged"])
    assert m.friction_identified in ("one_way", "none")
    # none of the 245 infeasible ticks the command-following bounds gave
    assert m.solver_failures == 0
    assert m.normal_force_mean > 1.6 and m.normal_force_rel_error < 0.2
    assert m.success and m.theta_meas_final_rad < 0.05 and m.contact_losses == 0
