"""In-situ contact forces from the joint torques (qpfinger.calibration.in_situ) against
MuJoCo's contact force in the rig's static poses."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.calibration import InSituSettings, in_situ_forces
from qpfinger.exceptions import CalibrationError
from qpfinger.hand import HandModel
from qpfinger.simulation.calibration_rig import RigSettings, record_presses, replay
from qpfinger.tactile import TactileSensorSettings

RIG = RigSettings(grid_pitch=0.005)
"""16 spots (poses)."""


def _errors(est: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = np.linalg.norm(truth, axis=1)
    ang = np.degrees(
        np.arctan2(np.linalg.norm(np.cross(est, truth), axis=1), np.einsum("ij,ij->i", est, truth))
    )
    return ang, np.abs(np.linalg.norm(est, axis=1) - m) / np.maximum(m, 1e-9), m


def test_forces_from_torques_match_mujoco_in_static_poses(hand_model: HandModel) -> None:
    """Quasi-static presses of the nominal hand: f = (J J^T)^-1 J (tau - g) at the contact
    point the TAXELS estimate is MuJoCo's contact force within 1.5 % (median) and 1.5 deg
    above 0.3 N; the torque bias found over the 16 poses is below 1 mN m."""
    rec = record_presses("index", RIG, hand=hand_model)
    data = replay(rec, TactileSensorSettings(seed=0))
    est = in_situ_forces(data, hand_model)
    ang, rel, m = _errors(est.force_W, rec.true_force_W)
    big = m > 0.3
    assert np.median(rel[big]) < 0.015 and np.median(ang[big]) < 1.5
    assert np.percentile(rel[big], 90) < 0.08
    assert np.abs(est.bias).max() < 1e-3
    # in {E}, the frame of the calibration's labels, against the truth in MuJoCo's tip frame
    truth_E = np.einsum("nji,nj->ni", data.R_WE, rec.true_force_W)
    _, rel_E, _ = _errors(est.force_E, truth_E)
    assert np.median(rel_E[big]) < 0.015
    # the redundant equation's residual: what no contact force explains [N m]
    assert np.median(est.residual) < 2e-3


def test_the_torque_bias_of_the_flexion_joints_is_found_over_many_poses(
    hand_model: HandModel,
) -> None:
    """A 5 mN m offset on every joint of the simulated hand: the bias estimated from the one
    redundant equation per pose recovers it on the three flexion joints (the abduction
    joint's is not observable from them: a point contact's null motion is planar) and the
    forces improve several-fold over ignoring it."""
    rig = RigSettings(grid_pitch=0.005, torque_offset=0.005)
    rec = record_presses("index", rig, hand=hand_model)
    data = replay(rec, TactileSensorSettings(seed=0))
    with_bias = in_situ_forces(data, hand_model)
    without = in_situ_forces(data, hand_model, InSituSettings(estimate_bias=False))
    # the motors' torque plus the offset balance g + J^T f: the bias is -offset
    np.testing.assert_allclose(with_bias.bias[1:], -0.005, atol=1e-3)
    _, rel_b, _ = _errors(with_bias.force_W, rec.true_force_W)
    _, rel_0, _ = _errors(without.force_W, rec.true_force_W)
    assert np.median(rel_b) < 0.5 * np.median(rel_0)


def test_too_few_poses_are_refused(hand_model: HandModel) -> None:
    rec = record_presses("index", RigSettings(grid_pitch=0.009), hand=hand_model)
    data = replay(rec, TactileSensorSettings(seed=0))
    with pytest.raises(CalibrationError, match=r"at least 8 poses .* has 5"):
        in_situ_forces(data.subset(data.spot < 5), hand_model)
