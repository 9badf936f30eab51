"""The fused contact force: the taxels where the joints are blind, the joints where the taxels
see part of the contact, and the sources' disagreement."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.exceptions import InputError
from qpfinger.hand import HandModel
from qpfinger.perception import ForceFusion

POINT_E = np.array([0.0, 0.0, 0.012])


def _straight_index(hand: HandModel) -> object:
    q = hand.neutral()
    q[:4] = 0.0  # the index straight: no joint moves the tip along the finger
    hand.update(q, np.zeros(16))
    return hand.finger_kinematics("index", POINT_E)


def test_the_taxels_set_the_force_where_the_joints_are_blind(hand_model: HandModel) -> None:
    kin = _straight_index(hand_model)
    U, S, _ = np.linalg.svd(kin.J_v)
    assert S[-1] < 1e-6 * S[0]  # J_v^T loses rank
    blind = U[:, -1]  # the force direction no joint torque sees
    seen = U[:, 0]
    f_true = 0.4 * blind + 0.3 * seen
    sigma = np.full(4, 0.002)
    r = -kin.J_v.T @ f_true  # the joints' measurement (the world's torque on the finger)
    f_t = f_true + 0.05 * seen  # the taxels off by 0.05 N in the seen direction
    fused = ForceFusion().fuse(kin.J_v, r, sigma, f_t, 0.0, blind)
    assert fused.agree
    # blind direction: the taxels' value; seen direction: nearer the joints' (exact) value
    assert abs(fused.force_W @ blind - 0.4) < 1e-6
    assert abs(fused.force_W @ seen - 0.3) < 0.25 * 0.05
    assert fused.joint_share < 1e-6  # along the blind normal the joints give nothing
    assert fused.covariance[0, 0] > 0


def test_the_joints_set_the_magnitude_where_the_taxels_see_part_of_the_contact(
    hand_model: HandModel,
) -> None:
    hand_model.update(hand_model.neutral(), np.zeros(16))
    kin = hand_model.finger_kinematics("index", POINT_E)
    n = kin.R_WE @ np.array([0.0, 0.0, 1.0])
    f_true = 0.8 * n + 0.2 * np.cross(n, kin.R_WE[:, 0])
    r = -kin.J_v.T @ f_true
    sigma = np.full(4, 0.002)
    fusion = ForceFusion()
    # at the edge the taxels read 40 % of the force, in the right direction
    at_edge = fusion.fuse(kin.J_v, r, sigma, 0.4 * f_true, 0.9, n)
    inside = fusion.fuse(kin.J_v, r, sigma, 0.98 * f_true, 0.0, n)
    assert at_edge.agree and inside.agree
    assert np.linalg.norm(at_edge.force_W - f_true) < 0.05 * np.linalg.norm(f_true)
    assert at_edge.joint_share > 0.9
    assert inside.joint_share < at_edge.joint_share


def test_sources_that_disagree_fall_back_on_the_taxels(hand_model: HandModel) -> None:
    hand_model.update(hand_model.neutral(), np.zeros(16))
    kin = hand_model.finger_kinematics("index", POINT_E)
    n = kin.R_WE @ np.array([0.0, 0.0, 1.0])
    f_t = 0.5 * n
    r = -kin.J_v.T @ (3.0 * n) + np.array([0.05, 0.0, 0.0, 0.0])  # a push elsewhere
    fused = ForceFusion().fuse(kin.J_v, r, np.full(4, 0.002), f_t, 0.0, n)
    assert not fused.agree and fused.chi2 > 18.5
    np.testing.assert_array_equal(fused.force_W, f_t)
    with pytest.raises(InputError, match="sigma_tau"):
        ForceFusion().fuse(kin.J_v, r, np.zeros(4), f_t, 0.0, n)
    with pytest.raises(InputError, match="sigma_0"):
        ForceFusion(sigma_0=0.0)
