"""The momentum observer and the friction identification on the MuJoCo finger: a known
external force at the fingertip, an injected Coulomb + viscous friction and torque offset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpfinger.exceptions import InputError
from qpfinger.hand import HandModel
from qpfinger.perception import FrictionIdentifier, MomentumObserver
from qpfinger.simulation import World, WorldMismatch, WorldSettings

Q0 = np.array([0.0, 0.5, 0.5, 0.4])
DT_TICK = 0.003  # 3 physics steps of 1 ms


def _hold(
    hand: HandModel, world: World, force: np.ndarray, compensate: bool, ticks: int,
    on_tick: int, point_E: np.ndarray,
) -> tuple[list[float], list[np.ndarray], list]:  # fmt: skip
    """Hold the index finger at Q0 (computed-torque PD, 20 rad/s, and 0.3 N m/rad) and push
    its tip with ``force`` at ``point_E`` from tick ``on_tick``; with ``compensate`` the
    controller also cancels the force (-J^T F), so that the finger stays where it is."""
    q0 = hand.neutral()
    q0[:4] = Q0
    world.reset(q0)
    obs = MomentumObserver(hand.model.damping[hand.idx_v[:4]])
    tau_held = None
    f_now = np.zeros(3)
    times, residuals, kins = [], [], []
    for k in range(ticks):
        t = world.time
        st = world.joint_state()
        hand.update(st.q, st.v)
        kin = hand.finger_kinematics("index", point_E)
        r = obs.update(t, kin, tau_held)
        times.append(t)
        residuals.append(r)
        kins.append(kin)
        if k == on_tick:
            world.push_fingertip("index", force, kin.p_point)
            f_now = force if compensate else np.zeros(3)
        e = Q0 - kin.q
        tau = 0.3 * e + kin.M @ (400 * e - 40 * kin.v) + kin.g - kin.J_v.T @ f_now
        tau16 = hand.gravity_torques() + 2.0 * (q0 - st.q) - 0.05 * st.v
        tau16[:4] = tau
        world.step(tau16, 3)
        tau_held = tau
    assert not obs.diverged
    return times, residuals, kins


def test_observer_follows_a_step_of_external_force_with_its_time_constant(
    hand_model: HandModel,
) -> None:
    world = World(hand_model.description)
    world.set_contacts(False)
    force = np.array([0.3, -0.2, 0.4])
    point_E = np.array([0.0, 0.0, 0.01])
    on = 50
    times, res, kins = _hold(hand_model, world, force, True, 200, on, point_E)
    # the force acts from the step after tick `on`; tau_ext = J^T f on the finger
    for k in range(on + 1, 200):
        ref = kins[k].J_v.T @ force
        elapsed = times[k] - times[on]
        expected = 1.0 - math.exp(-50.0 * elapsed)  # K_O = 50 /s
        share = float(res[k] @ ref / (ref @ ref))
        assert abs(share - expected) < 0.02, (k, share, expected)
    ref = kins[-1].J_v.T @ force
    assert np.max(np.abs(res[-1] - ref)) < 0.02 * np.max(np.abs(ref))
    # before the push the observer sees nothing (a matching model at rest)
    assert np.max(np.abs(res[on])) < 1e-3 * np.max(np.abs(ref))


def test_observer_sees_the_force_of_a_deflected_finger_at_steady_state(
    hand_model: HandModel,
) -> None:
    world = World(hand_model.description)
    world.set_contacts(False)
    force = np.array([0.0, 0.05, 0.08])
    point_E = np.array([0.0, 0.0, 0.01])
    _, res, kins = _hold(hand_model, world, force, False, 400, 20, point_E)
    assert np.linalg.norm(kins[-1].q - Q0) > 0.01  # it moved under the push
    assert np.linalg.norm(kins[-1].v) < 1e-3  # and settled
    ref = kins[-1].J_v.T @ force
    assert np.max(np.abs(res[-1] - ref)) < 0.02 * np.max(np.abs(ref))


def _excite(hand: HandModel, mismatch: WorldMismatch, ticks: int, both_ways: bool) -> object:
    world = World(hand.description, settings=WorldSettings(mismatch=mismatch))
    world.set_contacts(False)
    q0 = hand.neutral()
    q0[:4] = [0.0, 0.6, 0.6, 0.5]
    world.reset(q0)
    obs = MomentumObserver(hand.model.damping[hand.idx_v[:4]])
    fid = FrictionIdentifier()
    amp = np.array([0.2, 0.3, 0.3, 0.3])
    w = np.array([5.0, 6.0, 7.0, 8.0])
    tau_held = None
    for _ in range(ticks):
        t = world.time
        st = world.joint_state()
        hand.update(st.q, st.v)
        kin = hand.finger_kinematics("index")
        obs.update(t, kin, tau_held)
        fid.update(t, kin.v, obs.impulse_rate, True)
        if both_ways:
            qd, vd, ad = (
                q0[:4] + amp * np.sin(w * t),
                amp * w * np.cos(w * t),
                -amp * w * w * np.sin(w * t),
            )
        else:  # a ramp one way, like an approach
            qd, vd, ad = q0[:4] + 0.8 * t, np.full(4, 0.8), np.zeros(4)
        tau = kin.M @ (ad + 400 * (qd - kin.q) + 40 * (vd - kin.v)) + kin.h
        tau16 = hand.gravity_torques() + 2.0 * (q0 - st.q) - 0.05 * st.v
        tau16[:4] = tau
        world.step(tau16, 3)
        tau_held = tau
    return fid.estimate()


def test_friction_identification_recovers_injected_coulomb_viscous_and_offset(
    hand_model: HandModel,
) -> None:
    mm = WorldMismatch(joint_friction=0.006, joint_viscous=0.01, torque_offset=(0.004,))
    est = _excite(hand_model, mm, 333, both_ways=True)
    assert np.all(est.converged)
    np.testing.assert_allclose(est.coulomb, 0.006, rtol=0.2)
    np.testing.assert_allclose(est.viscous, 0.01, rtol=0.2)
    np.testing.assert_allclose(est.offset, 0.004, rtol=0.2)


def test_friction_identification_says_when_one_way_motion_cannot_separate_coulomb(
    hand_model: HandModel,
) -> None:
    mm = WorldMismatch(joint_friction=0.006, torque_offset=(0.004,))
    est = _excite(hand_model, mm, 80, both_ways=False)
    assert not np.any(est.converged)
    assert np.all(est.one_way) and np.all(np.isnan(est.coulomb))
    # moving +: the constant it sees is offset - F_c
    np.testing.assert_allclose(est.offset, 0.004 - 0.006, atol=0.2 * 0.006)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(InputError, match="gain > 0"):
        MomentumObserver(np.zeros(4), gain=0.0)
    with pytest.raises(InputError, match="damping"):
        MomentumObserver(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(InputError, match="v_min > 0"):
        FrictionIdentifier(v_min=0.0)
