"""The MuJoCo world: construction, ground-truth contacts, gravity compensation, bad input."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from qpfinger.exceptions import ConfigError, InputError, UnknownNameError
from qpfinger.hand import HandModel
from qpfinger.simulation import ObjectSpec, World, WorldMismatch, WorldSettings
from qpfinger.types import FINGERS


def test_motors_carry_the_torque_caps(hand_model: HandModel) -> None:
    world = World(hand_model.description)
    np.testing.assert_allclose(world.tau_max, hand_model.tau_max)
    np.testing.assert_allclose(
        world.tau_max[:4], [0.31, 0.56, 0.375, 0.24]
    )  # FACTS.md, v4 driver caps
    world.reset(hand_model.neutral())
    world.step(np.full(16, 10.0))
    np.testing.assert_allclose(world.data.actuator_force, world.tau_max)


def test_gravity_compensation_holds_the_hand(hand_model: HandModel) -> None:
    """tau = g(q) from pinocchio, contacts off: < 1e-3 rad drift in 2 s."""
    world = World(hand_model.description)
    world.set_contacts(False)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(5):
        q0 = hand_model.random_configuration(rng)
        world.reset(q0)
        for _ in range(2000):
            st = world.joint_state()
            hand_model.update(st.q, st.v)
            world.step(hand_model.gravity_torques())
        worst = max(worst, float(np.abs(world.joint_state().q - q0).max()))
    assert worst < 1e-3
    assert world.warnings() == {}
    # and without compensation the hand does fall: the test can fail
    world.reset(q0)
    world.step(np.zeros(16), 2000)
    assert np.abs(world.joint_state().q - q0).max() > 1e-2


def _press_index(world: World, hand: HandModel, force: float, steps: int = 600) -> None:
    for _ in range(steps):
        st = world.joint_state()
        hand.update(st.q, st.v)
        kin = hand.finger_kinematics("index", np.array([0.012, 0.0, -0.0077]))
        n = kin.R_WE @ np.array([1.0, 0.0, 0.0])
        tau = np.zeros(16)
        tau[:4] = kin.g + kin.J_v.T @ (force * n) - 0.02 * kin.v
        tau[4:] = hand.gravity_torques()[4:]
        world.step(tau)


def _object_in_front_of_index_pad(hand: HandModel, q: np.ndarray) -> ObjectSpec:
    hand.update(q, np.zeros(16))
    kin = hand.finger_kinematics("index", np.array([0.012, 0.0, -0.0077]))
    n = kin.R_WE[:, 0]
    centre = kin.p_point + n * (0.02 - 0.0005)
    from qpfinger.geometry import matrix_to_rpy

    R = np.column_stack([kin.R_WE[:, 1], kin.R_WE[:, 2], kin.R_WE[:, 0]])
    return ObjectSpec(
        name="block",
        shape="box",
        size=(0.02, 0.02, 0.02),
        position=tuple(centre),
        rpy=tuple(matrix_to_rpy(R)),
        friction=0.8,
    )


def test_contact_ground_truth_is_the_force_of_the_tip_on_the_object(hand_model: HandModel) -> None:
    q = hand_model.neutral()
    obj = _object_in_front_of_index_pad(hand_model, q)
    world = World(hand_model.description, [obj])
    world.reset(q)
    _press_index(world, hand_model, 1.0)
    contacts = world.contacts("index")
    assert contacts, "the index pad must touch the block"
    f = world.total_contact_force("index")
    n = contacts[0].normal
    assert f @ n > 0.8  # pressing: f . n > 0, about the 1 N commanded
    assert abs(f @ n - 1.0) < 0.15
    assert all(c.other == "block" for c in contacts)
    assert all(c.slip_speed < 1e-3 for c in contacts)
    for other in FINGERS[1:]:
        assert world.contacts(other) == []
    assert world.warnings() == {}


def _reference_contacts(world: World, finger: str) -> list[tuple]:
    """The tip's contacts straight from MuJoCo: one MjContact at a time, mj_contactForce, and
    the point velocities of BOTH bodies from their own mj_jac (a fixed body's is zero)."""
    m, d = world.model, world.data
    g_tip = m.geom(f"hand/{finger}_tip_skin").id
    out = []
    for i in range(d.ncon):
        c = d.contact[i]
        if g_tip not in (c.geom1, c.geom2) or c.exclude != 0 or c.efc_address < 0:
            continue
        f6 = np.zeros(6)
        mujoco.mj_contactForce(m, d, i, f6)
        R = np.array(c.frame).reshape(3, 3)
        sign = 1.0 if c.geom1 == g_tip else -1.0
        other = c.geom2 if sign > 0 else c.geom1
        vel = []
        for body in (m.geom_bodyid[g_tip], m.geom_bodyid[other]):
            J = np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, J, None, np.array(c.pos), int(body))
            vel.append(J @ d.qvel)
        dv = vel[0] - vel[1]
        n = sign * R[0]
        slip = float(np.linalg.norm(dv - (dv @ n) * n))
        out.append((np.array(c.pos), n, sign * (R.T @ f6[:3]), slip, m.geom(other).name))
    return out


@pytest.mark.parametrize("fixed", [True, False])
def test_contacts_match_mujoco_directly(hand_model: HandModel, fixed: bool) -> None:
    """World.contacts against an independent computation, for a fixed block and for a free
    block moving under the pressing fingertip (the slip is then relative to the block)."""
    q = hand_model.neutral()
    obj = dataclasses.replace(_object_in_front_of_index_pad(hand_model, q), fixed=fixed, mass=0.1)
    world = World(hand_model.description, [obj])
    world.reset(q)
    _press_index(world, hand_model, 1.0, steps=300 if fixed else 5)
    if not fixed:
        # the block slides sideways under the pad
        dof = world.model.jnt_dofadr[world.model.joint("block_free").id]
        world.data.qvel[dof : dof + 6] = [0.01, -0.02, 0.005, 0.3, -0.2, 0.1]
        world.forward()
    assert _reference_contacts(world, "index"), "the index pad must touch the block"
    for finger in FINGERS:
        ref = _reference_contacts(world, finger)
        got = world.contacts(finger)
        assert len(got) == len(ref)
        for c, (pos, n, f, slip, other) in zip(got, ref, strict=True):
            # 1e-12 of each quantity's scale: any CPU's rounding, never a wrong contact
            np.testing.assert_allclose(c.position, pos, rtol=0, atol=1e-12)
            np.testing.assert_allclose(c.normal, n, rtol=0, atol=1e-12)
            np.testing.assert_allclose(c.force, f, rtol=1e-12, atol=1e-12 * np.abs(f).max())
            assert c.slip_speed == pytest.approx(slip, rel=1e-9, abs=1e-12)
            assert c.other == other == "block"
    got = world.contacts("index")
    assert all(c.force @ c.normal > 0 for c in got)
    if not fixed:
        # the block's own velocity enters the slip: the tip alone moves far slower
        assert max(c.slip_speed for c in got) > 5e-3


def test_stiffness_of_the_skin_is_a_few_newtons_per_mm(hand_model: HandModel) -> None:
    q = hand_model.neutral()
    obj = _object_in_front_of_index_pad(hand_model, q)
    world = World(hand_model.description, [obj])
    depth = []
    for force in (0.5, 1.5):
        world.reset(q)
        _press_index(world, hand_model, force)
        depth.append(-float(np.mean([c.dist for c in world.data.contact[: world.data.ncon]])))
    stiffness = (1.5 - 0.5) / (depth[1] - depth[0]) / 1000.0  # N/mm
    assert 1.5 < stiffness < 6.0  # documented: about 3 N/mm


def test_bad_world_inputs(hand_model: HandModel) -> None:
    with pytest.raises(UnknownNameError, match="box, cylinder, sphere, capsule"):
        ObjectSpec(shape="cone")
    with pytest.raises(ConfigError, match="radius"):
        ObjectSpec(shape="sphere", size=(0.01, 0.02))
    with pytest.raises(ConfigError, match="friction"):
        ObjectSpec(friction=-1.0)
    with pytest.raises(UnknownNameError, match="hand"):
        World(hand_model.description, settings=WorldSettings(scene="moon"))
    world = World(hand_model.description)
    with pytest.raises(InputError, match="NaN"):
        world.step(np.full(16, np.nan))
    with pytest.raises(InputError, match="shape"):
        world.reset(np.zeros(4))
    with pytest.raises(UnknownNameError):
        world.contacts("pinky")
    with pytest.raises(ConfigError, match="torque_offset"):
        World(
            hand_model.description,
            settings=WorldSettings(mismatch=WorldMismatch(torque_offset=(0.1, 0.2))),
        )
    assert world.warnings() == {}


def test_mismatch_changes_the_simulated_hand_only(hand_model: HandModel) -> None:
    world = World(
        hand_model.description,
        settings=WorldSettings(
            mismatch=WorldMismatch(link_mass_scale=1.2, joint_friction=0.01, torque_offset=(0.02,))
        ),
    )
    nominal = World(hand_model.description)
    b = world.hand_bodies
    np.testing.assert_allclose(world.model.body_mass[b], 1.2 * nominal.model.body_mass[b])
    assert np.all(world.model.dof_frictionloss[world.dof_adr] == 0.01)
    world.reset(hand_model.neutral())
    np.testing.assert_allclose(world.data.qfrc_applied[world.dof_adr], 0.02)


@pytest.mark.parametrize("shape", ["box", "sphere"])
@pytest.mark.parametrize("force", [0.2, 1.0, 3.0])
def test_a_held_load_inside_the_cone_does_not_creep(
    hand_model: HandModel, shape: str, force: float
) -> None:
    """Creep under 0.9 mu f_n held for 1 s stays below a tenth of the old 1 mm/s slip
    threshold at every force the schema allows (the no-slip solver of the scenes)."""
    from qpfinger.simulation.creep import measure_creep

    c = measure_creep("index", shape, force, ratio=0.9, hand=hand_model)
    assert c.in_contact
    assert c.normal_force == pytest.approx(force, rel=0.1)
    assert c.creep_speed < 1e-4, c
    assert c.max_slip_speed < 1e-4, c


def test_a_load_outside_the_cone_still_slides(hand_model: HandModel) -> None:
    """The stick-slip the classifier learns from: 1.3 mu f_n slides, and the slid distance
    is the integral of the sliding speed."""
    from qpfinger.simulation.creep import measure_creep

    c = measure_creep("index", "sphere", 1.0, ratio=1.3, hand=hand_model)
    assert c.friction_ratio == pytest.approx(1.0, abs=0.02)
    assert c.creep_speed > 1e-3  # above the 1 mm/s slip threshold
    assert c.slid > 1e-3


def test_slide_distance_of_a_normal_press_is_nil_and_reset_clears_it(
    hand_model: HandModel,
) -> None:
    q = hand_model.neutral()
    world = World(hand_model.description, [_object_in_front_of_index_pad(hand_model, q)])
    world.reset(q)
    for _ in range(200):  # a tick every 3 ms, as the runner reads it
        _press_index(world, hand_model, 1.0, steps=3)
        slid = world.slide_distance("index")
    assert world.contacts("index")
    assert slid < 5e-6  # [m] pressing along the normal slides nothing
    world.reset(q)
    assert world.slide_distance("index") == 0.0
    with pytest.raises(UnknownNameError):
        world.slide_distance("pinky")
