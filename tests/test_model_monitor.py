"""ModelResidualMonitor on the real world: a matching model stays quiet, mismatches flag."""

from __future__ import annotations

import numpy as np
import pytest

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
