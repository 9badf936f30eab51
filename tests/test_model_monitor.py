"""ModelResidualMonitor on the real world: a matching model stays quiet, mismatches flag."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.exceptions import InputError
from qpfinger.hand import HandModel
from qpfinger.perception.model_monitor import ModelResidualMonitor
from qpfinger.simulation import World, WorldMismatch, WorldSettings


def _approach(hand: HandModel, world: World, free: bool = True, ticks: int = 40) -> bool:
    monitor = ModelResidualMonitor(hand.model.damping[hand.idx_v[:4]])
    q0 = hand.neutral()
    q0[:4] = [0.0, 0.35, 0.35, 0.25]
    world.reset(q0)
    q_target = np.array([0.0, 0.75, 0.75, 0.65])
    tau_held = None
    for k in range(ticks):
        st = world.joint_state()
        hand.update(st.q, st.v)
        kin = hand.finger_kinematics("index")
        monitor.update(0.003 * k, kin, tau_held, free)
        tau = kin.M @ (400 * (q_target - kin.q) - 40 * kin.v) + kin.g
        tau = np.clip(tau, -hand.tau_max[:4], hand.tau_max[:4])
        tau16 = hand.gravity_torques()
        tau16[:4] = tau
        world.step(tau16, 3)
        tau_held = tau
    return monitor.flagged


@pytest.mark.parametrize(
    "mismatch",
    [
        WorldMismatch(link_mass_scale=1.2),
        WorldMismatch(link_mass_scale=0.8),
        WorldMismatch(joint_friction=0.01),
        WorldMismatch(torque_offset=(0.02,)),
    ],
)
def test_mismatches_are_flagged_and_a_matching_model_is_not(
    hand_model: HandModel, mismatch: WorldMismatch
) -> None:
    nominal = World(hand_model.description)
    nominal.set_contacts(False)
    assert not _approach(hand_model, nominal)
    world = World(hand_model.description, settings=WorldSettings(mismatch=mismatch))
    world.set_contacts(False)
    assert _approach(hand_model, world)


def test_contact_suspends_the_judgement(hand_model: HandModel) -> None:
    world = World(
        hand_model.description,
        settings=WorldSettings(mismatch=WorldMismatch(torque_offset=(0.02,))),
    )
    world.set_contacts(False)
    assert not _approach(hand_model, world, free=False)


def _first_flag_and_bias(hand: HandModel, dt: float) -> tuple[float, float]:
    """Times [s] at which a constant 0.01 N m residual (a still finger, tau = h - 0.01) is
    flagged and its torque bias first given, at the control period ``dt``."""
    monitor = ModelResidualMonitor(hand.model.damping[hand.idx_v[:4]])
    q = hand.neutral()
    q[:4] = [0.0, 0.35, 0.35, 0.25]
    hand.update(q, np.zeros(16))
    kin = hand.finger_kinematics("index")
    tau = kin.h - 0.01
    flag = bias = float("nan")
    tau_held = None
    for k in range(round(0.2 / dt)):
        t = k * dt
        if monitor.update(t, kin, tau_held, True) and flag != flag:
            flag = t
        if monitor.torque_bias is not None and bias != bias:
            bias = t
        tau_held = tau
    return flag, bias


def test_persistence_and_bias_warmup_are_durations(hand_model: HandModel) -> None:
    """The same spans of time at 333 Hz and at 1 kHz: flagged once 0.009 s of residuals above
    the threshold are judged (guard 0.05 s later), the bias once 0.03 s are; at 1 kHz as
    counts of samples they would come 6 ms and 20 ms earlier."""
    flag_333, bias_333 = _first_flag_and_bias(hand_model, 0.003)
    flag_1k, bias_1k = _first_flag_and_bias(hand_model, 0.001)
    assert flag_333 == pytest.approx(0.05 + 0.009 + 0.001, abs=1e-9)  # next 333 Hz tick
    assert flag_1k == pytest.approx(0.05 + 0.009, abs=1e-9)
    assert bias_333 == pytest.approx(0.05 + 0.03 + 0.001, abs=1e-9)
    assert bias_1k == pytest.approx(0.05 + 0.03, abs=1e-9)


@pytest.mark.parametrize(
    ("key", "value"),
    [("persistence", 0.0), ("persistence", float("nan")), ("bias_warmup", -0.01),
     ("guard", float("inf")), ("threshold", 0.0), ("bias_time", True)],
)  # fmt: skip
def test_bad_settings_are_named(hand_model: HandModel, key: str, value: float) -> None:
    with pytest.raises(InputError, match=f"ModelResidualMonitor {key} must be a finite number"):
        ModelResidualMonitor(hand_model.model.damping[hand_model.idx_v[:4]], **{key: value})
