"""The normal-force bound of a pose against a brute-force search over the torque box."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.control.force_feasibility import ForceFeasibility
from qpfinger.exceptions import InputError
from qpfinger.geometry import closest_direction_in_cone
from qpfinger.hand import HandModel
from qpfinger.types import FINGERS


def _brute(J, g, T, d, n, bias, fric):
    """The largest f_n = s (d . n) on a fine grid of s whose torques lie in the box."""
    s = np.linspace(0.0, 40.0, 400_001)
    tau = (g - bias)[None, :] + s[:, None] * (J.T @ d)[None, :]
    ok = np.all(np.abs(tau) <= (T - fric)[None, :], axis=1)
    # the feasible set of s is an interval from 0: the last feasible grid point before the
    # first infeasible one
    first_bad = int(np.argmin(ok)) if not ok.all() else len(s)
    return s[first_bad - 1] * float(d @ n) if first_bad > 0 else 0.0, s[1] * float(d @ n)


def test_bound_matches_a_brute_force_search_over_the_torque_box(hand_model: HandModel) -> None:
    rng = np.random.default_rng(3)
    feas = ForceFeasibility(torque_share=0.9)
    checked = 0
    for k in range(40):
        finger = FINGERS[k % 4]
        hand_model.update(hand_model.random_configuration(rng), np.zeros(16))
        kin = hand_model.finger_kinematics(finger, np.array([0.0, 0.0, 0.012]))
        lim = hand_model.limits(finger)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        d = n + 0.9 * rng.normal(size=3)  # often outside the cone: clamped
        bias = rng.normal(scale=0.005, size=4)
        fric = np.full(4, 0.005)
        b = feas.bound(kin.J_v, kin.g, lim.tau_max, n, d, 0.6, bias, fric)
        d_used, _ = closest_direction_in_cone(d, n, 0.6)
        np.testing.assert_allclose(b.direction_W, d_used, atol=1e-12)
        ref, step = _brute(kin.J_v, kin.g, 0.9 * lim.tau_max, d_used, n, bias, fric)
        if not np.isfinite(b.max_normal_force) or ref > 30.0:
            continue  # unbounded on the grid (a joint whose lever is near zero)
        assert ref <= b.max_normal_force <= ref + abs(step) + 1e-12, (k, ref, b)
        checked += 1
    assert checked >= 30


def test_the_thumb_cannot_press_three_newtons_in_a_wide_pose(hand_model: HandModel) -> None:
    """The failure class of the second release: thumb targets of 2.3-3 N beyond its caps."""
    q = hand_model.neutral()
    hand_model.update(q, np.zeros(16))
    kin = hand_model.finger_kinematics("thumb", np.array([0.0, 0.0, 0.012]))
    lim = hand_model.limits("thumb")
    n = kin.J_v @ np.ones(4)
    n /= np.linalg.norm(n)
    b = ForceFeasibility(1.0).bound(kin.J_v, kin.g, lim.tau_max, n, n, 0.8)
    assert 0.0 < b.max_normal_force < np.inf
    # at the bound, the binding joint is at its cap; beyond it, out of the box
    tau = kin.g + kin.J_v.T @ (b.max_normal_force / (b.direction_W @ n) * b.direction_W)
    assert abs(abs(tau[b.binding_joint]) - lim.tau_max[b.binding_joint]) < 1e-9
    assert np.all(np.abs(tau) <= lim.tau_max + 1e-9)


def test_a_pose_that_cannot_hold_itself_has_no_force_and_bad_input_is_refused(
    hand_model: HandModel,
) -> None:
    hand_model.update(hand_model.neutral(), np.zeros(16))
    kin = hand_model.finger_kinematics("index")
    lim = hand_model.limits("index")
    n = np.array([0.0, 0.0, 1.0])
    big_bias = np.array([0.0, 10.0, 0.0, 0.0])  # needs 10 N m more than the caps
    b = ForceFeasibility().bound(kin.J_v, kin.g, lim.tau_max, n, n, 0.5, big_bias)
    assert b.max_normal_force == 0.0 and b.binding_joint == 1
    with pytest.raises(InputError, match="torque_share"):
        ForceFeasibility(0.0)
    with pytest.raises(InputError, match="finite"):
        ForceFeasibility().bound(kin.J_v * np.nan, kin.g, lim.tau_max, n, n, 0.5)
    with pytest.raises(InputError, match="direction"):
        ForceFeasibility().bound(kin.J_v, kin.g, lim.tau_max, n, np.zeros(3), 0.5)
