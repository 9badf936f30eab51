"""Tests of the grasp blocks: the held object's Newton-Euler equation (finite differences of
its momentum, and MuJoCo's free body), each contact point held to the object (finite
differences of both material points), and a static two-finger grasp whose optimal forces
are known in closed form (the internal force along the line of the contacts)."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from qpfinger.control.qp import (
    Chain,
    ContactHold,
    FingertipContact,
    GraspObject,
    ObjectDynamics,
    ObjectPoseTask,
    QPRecipe,
    Variables,
    load_recipe,
    validate_recipe,
)
from qpfinger.exceptions import ConfigError, InputError
from qpfinger.geometry import axis_angle_to_matrix
from qpfinger.hand import HandModel
from qpfinger.types import FingerKinematics, FingerLimits


def expm_so3(w: np.ndarray) -> np.ndarray:
    """exp([w]) (Rodrigues)."""
    angle = float(np.linalg.norm(w))
    return np.eye(3) if angle == 0.0 else axis_angle_to_matrix(w / angle, angle)


@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel.load()


@pytest.fixture(scope="module")
def grasp_recipe() -> QPRecipe:
    return validate_recipe(load_recipe("qp_grasp.toml"), family="qp_grasp")


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    axis = rng.normal(size=3)
    return axis_angle_to_matrix(axis / np.linalg.norm(axis), float(rng.uniform(0.1, 3.0)))


def random_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """A box's inertia (principal moments from random sides), in random principal axes."""
    a, b, c = rng.uniform(0.01, 0.06, 3)
    moments = mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    Q = random_rotation(rng)
    return Q @ np.diag(moments) @ Q.T


def pinch(recipe: QPRecipe, fingers: tuple[str, ...] = ("thumb", "index")):  # type: ignore[no-untyped-def]
    return recipe.build(chains=[(f, 4) for f in fingers], objects=[("object", list(fingers))])


def load_fingers(formulation, hand: HandModel, q, v, points_E, tau_max: float = 10.0):  # type: ignore[no-untyped-def]
    """Give each chain of the formulation the hand's kinematics at a point of its tip."""
    hand.update(q, v)
    kins = {}
    for chain in formulation.chains:
        kin = hand.finger_kinematics(chain.name, points_E[chain.name])
        lim = hand.limits(chain.name)
        chain.update(kin, FingerLimits(np.full(4, tau_max), lim.q_min, lim.q_max, lim.v_max))
        kins[chain.name] = kin
    return kins


def at_point(p: np.ndarray) -> FingerKinematics:
    """Some finger's kinematics with its contact point at ``p`` (what the object reads)."""
    model = HandModel.load()
    model.update(model.neutral(), np.zeros(16))
    return dataclasses.replace(model.finger_kinematics("index"), p_point=np.array(p, float))


def test_object_dynamics_is_the_rate_of_change_of_the_momentum() -> None:
    """Accelerations solved from the block's rows, for random forces at random points on a
    spinning object: m a_c is the sum of the forces and gravity, and the central difference of
    the angular momentum I_W(t) omega(t) about the centre of mass is the sum of the moments."""
    rng = np.random.default_rng(0)
    for trial in range(20):
        contacts = [FingertipContact(f"c{i}", Chain(f"c{i}", 4)) for i in range(3)]
        mass = float(rng.uniform(0.02, 0.3))
        obj = GraspObject("object", contacts, mass, random_inertia(rng, mass))
        c = rng.normal(0.0, 0.05, 3)
        R = random_rotation(rng)
        w = rng.normal(0.0, 5.0, 3)
        obj.update(c, R, rng.normal(0.0, 0.1, 3), w)
        points = c + rng.normal(0.0, 0.03, (3, 3))
        forces = rng.normal(0.0, 2.0, (3, 3))
        V = Variables([(k.name, 4) for k in contacts], [k.name for k in contacts], ["object"])
        block = ObjectDynamics(obj)
        # the block reads each contact's point from its chain's kinematics
        for k, p in zip(contacts, points, strict=True):
            k.chain.kinematics = at_point(p)
        J, r = block.evaluate(V)
        x = np.zeros(V.size)
        for k, f in zip(contacts, forces, strict=True):
            x[V.slice(k.force)] = f
        a_slice = V.slice("accel:object")
        # J_a a = r - J_f f
        rhs = r - J @ x
        a = np.linalg.solve(J[:, a_slice], rhs)
        a_c, alpha = a[:3], a[3:]
        np.testing.assert_allclose(mass * a_c, forces.sum(0) + mass * obj.gravity, rtol=1e-12,
                                   atol=1e-12 * mass * 10.0)  # fmt: skip
        moment = sum(np.cross(p - c, f) for p, f in zip(points, forces, strict=True))

        def momentum(
            t: float, w: np.ndarray = w, alpha: np.ndarray = alpha, R: np.ndarray = R,
            I_O: np.ndarray = obj.inertia_O,
        ) -> np.ndarray:  # fmt: skip
            R_t = expm_so3(t * w) @ R  # exact to O(t^2), which the central difference cancels
            return R_t @ I_O @ R_t.T @ (w + t * alpha)

        h = 1e-5
        dL = (momentum(h) - momentum(-h)) / (2.0 * h)
        scale = float(np.abs(moment).max() + np.abs(obj.inertia_W @ w).max() * np.abs(w).max())
        assert np.abs(dL - moment).max() <= 1e-6 * scale, trial


def test_object_dynamics_predicts_mujoco_free_body() -> None:
    """MuJoCo's free box, spinning, pushed by forces at points of it: its acceleration is the
    one the block's rows give (same mass and inertia)."""
    xml = """<mujoco><option gravity="0 0 -9.81" integrator="RK4"/><worldbody>
      <body name="box" pos="0 0 0.1"><freejoint/>
        <geom type="box" size="0.02 0.03 0.04" mass="0.15" contype="0" conaffinity="0"/>
      </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    body = m.body("box").id
    for _ in range(5):
        mujoco.mj_resetData(m, d)
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        d.qvel[:3] = rng.normal(0.0, 0.2, 3)
        d.qvel[3:6] = rng.normal(0.0, 6.0, 3)  # local frame
        mujoco.mj_forward(m, d)
        points = d.xipos[body] + rng.normal(0.0, 0.02, (2, 3))
        forces = rng.normal(0.0, 1.0, (2, 3))
        d.qfrc_applied[:] = 0.0
        for p, f in zip(points, forces, strict=True):
            mujoco.mj_applyFT(m, d, f, np.zeros(3), p, body, d.qfrc_applied)
        mujoco.mj_forward(m, d)
        mujoco.mj_rnePostConstraint(m, d)  # cacc: the bodies' accelerations
        acc = np.zeros(6)
        mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_BODY, body, acc, 0)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        R = d.ximat[body].reshape(3, 3).copy()
        contacts = [FingertipContact(f"c{i}", Chain(f"c{i}", 4)) for i in range(2)]
        inertia = np.diag(m.body_inertia[body])
        obj = GraspObject("object", contacts, float(m.body_mass[body]), inertia)
        obj.update(d.xipos[body].copy(), R, vel[3:], vel[:3])
        for k, p in zip(contacts, points, strict=True):
            k.chain.kinematics = at_point(p)
        V = Variables([(k.name, 4) for k in contacts], [k.name for k in contacts], ["object"])
        J, r = ObjectDynamics(obj).evaluate(V)
        x = np.zeros(V.size)
        for k, f in zip(contacts, forces, strict=True):
            x[V.slice(k.force)] = f
        s = V.slice("accel:object")
        a = np.linalg.solve(J[:, s], r - J @ x)
        np.testing.assert_allclose(a[3:], acc[:3], rtol=0.0, atol=1e-9 * np.abs(acc).max())
        # the free joint's qacc[:3] is the second derivative of the body's position (its origin
        # is its centre of mass here); MuJoCo's cacc counts gravity as a base acceleration
        np.testing.assert_allclose(a[:3], d.qacc[:3], rtol=0.0, atol=1e-9 * np.abs(acc).max())


@pytest.mark.parametrize("finger", ["thumb", "index"])
def test_contact_hold_rows_are_the_relative_acceleration_of_the_two_material_points(
    hand: HandModel, finger: str
) -> None:
    """For random (qdd, a_o), the rows' residual J x - r is the second central difference of
    (fingertip material point - object material point), both started at the same point with
    the same velocity (so the kd term is zero), and kd adds exactly kd times their relative
    velocity when they differ."""
    rng = np.random.default_rng(2)
    sl = hand.description.finger_slice(finger)
    for _ in range(10):
        q = hand.neutral()
        q[sl] = hand.q_min[sl] + (hand.q_max[sl] - hand.q_min[sl]) * rng.uniform(0.2, 0.8, 4)
        v = np.zeros(16)
        v[sl] = rng.normal(0.0, 1.0, 4)
        qdd = np.zeros(16)
        qdd[sl] = rng.normal(0.0, 20.0, 4)
        point_E = np.array([0.0, 0.012, 0.03])
        hand.update(q, v)
        kin = hand.finger_kinematics(finger, point_E)
        chain = Chain(finger, 4)
        chain.kinematics = kin
        contact = FingertipContact(finger, chain)
        obj = GraspObject("object", [contact], 0.1)
        c = kin.p_point + rng.normal(0.0, 0.03, 3)
        R = random_rotation(rng)
        w = rng.normal(0.0, 4.0, 3)
        v_c = kin.J_v @ kin.v - np.cross(w, kin.p_point - c)  # the same point velocity
        obj.update(c, R, v_c, w)
        a_o = rng.normal(0.0, 5.0, 6)
        r_O = R.T @ (kin.p_point - c)  # the object's material point, in {O}

        def finger_point(
            t: float, q: np.ndarray = q, v: np.ndarray = v, qdd: np.ndarray = qdd,
            point_E: np.ndarray = point_E,
        ) -> np.ndarray:  # fmt: skip
            hand.update(q + v * t + 0.5 * qdd * t * t, v + qdd * t)
            return hand.finger_kinematics(finger, point_E).p_point

        def object_point(
            t: float, w: np.ndarray = w, a_o: np.ndarray = a_o, R: np.ndarray = R,
            c: np.ndarray = c, v_c: np.ndarray = v_c, r_O: np.ndarray = r_O,
        ) -> np.ndarray:  # fmt: skip
            R_t = expm_so3(w * t + 0.5 * a_o[3:] * t * t) @ R
            return c + v_c * t + 0.5 * a_o[:3] * t * t + R_t @ r_O

        h = 1e-4
        fd = [(g(h) - 2.0 * g(0.0) + g(-h)) / (h * h) for g in (finger_point, object_point)]
        V = Variables([(finger, 4)], [finger], ["object"])
        x = np.zeros(V.size)
        x[V.slice(f"qdd:{finger}")] = qdd[sl]
        x[V.slice("accel:object")] = a_o
        for kd in (0.0, 25.0):
            J, r = ContactHold(obj, kd).evaluate(V)
            scale = float(np.abs(fd[0]).max() + np.abs(fd[1]).max())
            np.testing.assert_allclose(J @ x - r, fd[0] - fd[1], rtol=0.0, atol=2e-5 * scale)
        # a relative velocity enters with kd
        obj.update(c, R, v_c + np.array([0.01, -0.02, 0.005]), w)
        _, r0 = ContactHold(obj, 0.0).evaluate(V)
        _, r1 = ContactHold(obj, 25.0).evaluate(V)
        np.testing.assert_allclose(r1 - r0, 25.0 * np.array([0.01, -0.02, 0.005]), rtol=1e-9,
                                   atol=1e-12)  # fmt: skip


def test_static_pinch_has_the_closed_form_internal_force(hand: HandModel) -> None:
    """Two opposing contacts on a static object: the forces balance its weight and the rest,
    the internal force, lies along the line of the contacts, f_1,2 = m|g|/2 e_up +- beta/2 u
    with beta set by the normal-force tasks (and the force regularisation eps):
    beta = 2 W f_n / (W + eps). Gravity is taken across the line of the contacts (any other
    line would make the two normal-force targets conflict with the weight's share). The
    recipe's tasks that would pull on the forces otherwise are left out: the direction tasks
    (their targets are the closed form's) and the torque regularisation (tau = M qdd + h +
    J^T f)."""
    raw = load_recipe("qp_grasp.toml")
    raw["tasks"] = {k: v for k, v in raw["tasks"].items() if k != "force_direction"}
    raw["tasks"]["regularization"] = dict(raw["tasks"]["regularization"], tau=0.0)
    recipe = validate_recipe(raw, family="qp_grasp")
    rng = np.random.default_rng(3)
    for trial in range(5):
        f = pinch(recipe)
        q = hand.neutral()
        for name in ("thumb", "index"):
            sl = hand.description.finger_slice(name)
            q[sl] = hand.q_min[sl] + (hand.q_max[sl] - hand.q_min[sl]) * rng.uniform(0.3, 0.7, 4)
        points_E = {n: np.array([0.0, 0.01, 0.03]) for n in ("thumb", "index")}
        kins = load_fingers(f, hand, q, np.zeros(16), points_E)
        p1, p2 = kins["thumb"].p_point, kins["index"].p_point
        u = (p2 - p1) / np.linalg.norm(p2 - p1)
        up = np.array([0.0, 0.0, 1.0]) - u[2] * u
        up /= np.linalg.norm(up)
        obj = f.object("object")
        mass = float(rng.uniform(0.05, 0.3))
        obj.gravity[:] = -9.81 * up
        obj.set_inertia(mass, random_inertia(rng, mass))
        obj.update(0.5 * (p1 + p2), random_rotation(rng), np.zeros(3), np.zeros(3))
        obj.start()
        # inside the pyramid (mu_in = (1.5 - 0.1) cos(pi/4) = 0.99): the weight's share over
        # the normal force at most 1/1.5
        f_n = float(rng.uniform(1.5, 3.0)) * 0.5 * mass * 9.81
        for contact, n in ((f.contact("thumb"), u), (f.contact("index"), -u)):
            contact.start()
            contact.update(tuple(n), tuple(n), tuple(n), 1.5, f_n, 0.0, 0.0)
        solver = f.make_solver("daqp")
        x = solver.solve(f.assemble()).x
        V = f.variables
        W = f.blocks("normal_force")[0].weight
        eps = f.blocks("regularization")[0].lam  # type: ignore[attr-defined]
        beta = 2.0 * W * f_n / (W + eps)
        weight_share = 0.5 * mass * 9.81 * up
        np.testing.assert_allclose(x[V.slice("force:thumb")], weight_share + 0.5 * beta * u,
                                   rtol=0.0, atol=1e-7)  # fmt: skip
        np.testing.assert_allclose(x[V.slice("force:index")], weight_share - 0.5 * beta * u,
                                   rtol=0.0, atol=1e-7)  # fmt: skip
        internal = x[V.slice("force:thumb")] - x[V.slice("force:index")]
        assert np.linalg.norm(np.cross(internal, u)) <= 1e-7, trial
        np.testing.assert_allclose(x[V.slice("accel:object")], 0.0, atol=1e-6)


def test_grasp_recipe_builds_for_one_to_four_contacts(grasp_recipe: QPRecipe) -> None:
    fingers = ("thumb", "index", "middle", "ring")
    for n in range(1, 5):
        f = grasp_recipe.build(chains=[(c, 4) for c in fingers[:n]],
                               objects=[("object", list(fingers[:n]))])  # fmt: skip
        assert f.variables.size == 4 * n + 3 * n + 4 * n + 6
        assert f.n_eq == 4 * n + 6 + 3 * n
        assert len(f.blocks("object_dynamics")) == 1 and len(f.blocks("friction_pyramid")) == n
        assert isinstance(f.blocks("object_pose")[0], ObjectPoseTask)


def test_object_blocks_are_in_the_registry() -> None:
    from qpfinger.control.qp import CONSTRAINTS, TASKS

    assert [n for n, c in TASKS.items() if c.scope == "object"] == ["object_pose"]
    assert [n for n, c in CONSTRAINTS.items() if c.scope == "object"] == [
        "object_dynamics", "contact_hold"
    ]  # fmt: skip
    assert TASKS["object_pose"] is ObjectPoseTask and CONSTRAINTS["contact_hold"] is ContactHold


def test_grasp_recipes_are_told_apart() -> None:
    raw = load_recipe("qp_grasp.toml")
    with pytest.raises(ConfigError, match='controller must be "qp"'):
        validate_recipe(raw)
    single = dict(load_recipe("qp_direction.toml"), controller="qp_grasp")
    with pytest.raises(ConfigError, match="needs the constraints"):
        validate_recipe(single, family="qp_grasp")
    objectless = {k: v for k, v in raw.items() if not k.startswith("_")}
    objectless["controller"] = "qp"
    with pytest.raises(ConfigError, match="grasp recipe"):
        validate_recipe(objectless)
    recipe = validate_recipe(raw, family="qp_grasp")
    with pytest.raises(ConfigError, match="held object"):
        recipe.build(chains=[("index", 4)])


def test_object_rejects_bad_inertia_and_state() -> None:
    contacts = [FingertipContact("a", Chain("a", 4))]
    with pytest.raises(ConfigError, match="mass must be finite and > 0"):
        GraspObject("o", contacts, -1.0)
    with pytest.raises(ConfigError, match="symmetric positive definite"):
        GraspObject("o", contacts, 0.1, np.diag([1.0, -1.0, 1.0]))
    obj = GraspObject("o", contacts, 0.1)
    with pytest.raises(InputError, match="finite arrays"):
        obj.update(np.array([math.nan, 0, 0]), np.eye(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ConfigError, match="needs at least one contact"):
        GraspObject("o", [], 0.1)
