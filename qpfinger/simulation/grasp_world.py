"""From a grasp scenario to a MuJoCo world: the free object in the air and the pre-grasp in
which every fingertip touches it.

Geometry (see :mod:`qpfinger.scenario.grasp`): the object's centre is ``object.position``
(default: the centroid of the grasp's fingertip pads at their pre-shape, :data:`PRESHAPE`);
for each finger, the pre-grasp is the configuration that puts its fingertip point
(``contacts.<finger>.location``) on the object's surface, ``squeeze`` deep, with the
fingertip's outward normal against the surface's outward normal: one bounded least-squares
problem over the free fingers' joints (and the object's centre when it is not given), each
fingertip point held to the part of the surface nearest to it (:func:`surface_point`). A
pre-grasp whose fingertip point is not between :data:`MIN_DEPTH` and ``squeeze`` +
:data:`MAX_EXTRA_DEPTH` inside the surface, or whose normals disagree by more than
:data:`NORMAL_TOLERANCE`, is refused before running (``ConfigError``), as is an
object the hand's torques cannot hold (:func:`check_torques`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np

from qpfinger.exceptions import ConfigError
from qpfinger.geometry import matrix_to_rpy, rpy_to_matrix
from qpfinger.hand.hand_model import HandModel
from qpfinger.scenario import GraspScenario, contact_point_on_tip
from qpfinger.simulation.scenario_world import PARKED
from qpfinger.simulation.world import ObjectSpec, World, WorldMismatch, WorldSettings
from qpfinger.types import FINGERS, FloatArray

PRESHAPE: dict[str, tuple[float, float, float, float]] = {
    "index": (0.0, 0.9, 0.6, 0.4),
    "middle": (0.0, 0.9, 0.6, 0.4),
    "ring": (0.0, 0.9, 0.6, 0.4),
    "thumb": (1.3, 0.4, 0.4, 0.5),
}
"""Joint configuration [rad] each finger starts its pre-grasp search from (a power-grasp
pre-shape: fingers half closed, thumb opposed)."""
MIN_DEPTH = 0.0001
"""Least depth [m] of a pre-grasp's fingertip point inside the object's surface (a touch)."""
MAX_EXTRA_DEPTH = 0.0015
"""Largest depth [m] beyond ``object.squeeze`` (deeper: the fingertip is in the object)."""
NORMAL_TOLERANCE = 0.5
"""Largest angle [rad] between the fingertip's normal and the surface's inward normal."""
MAX_STATIC_ACCELERATION = 0.2
"""[m/s^2] the static grasp QP may leave the object at most this acceleration (else the
contacts cannot balance its weight)."""
LIMIT_MARGIN = 0.08
"""[rad] a solved pre-grasp keeps every joint this far inside its limits."""
_NORMAL_WEIGHT = 0.03
"""[m/rad]: the normal residual's weight against the position's in the pre-grasp search."""


def surface_point(
    shape: str, size: tuple[float, ...], centre: FloatArray, R: FloatArray, p: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The point of the object's surface closest to ``p`` (outside the object), and the
    outward normal there, in {W}. ``size``: MuJoCo's (box half-sizes; cylinder and capsule
    radius and half-length along the local z; sphere radius)."""
    x = R.T @ (np.asarray(p, dtype=float) - centre)  # in {O}
    if shape == "sphere":
        n = x / max(float(np.linalg.norm(x)), 1e-12)
        s = size[0] * n
    elif shape == "box":
        half = np.asarray(size, dtype=float)
        inside = np.clip(x, -half, half)
        if np.all(np.abs(x) <= half):  # inside: the nearest face
            k = int(np.argmin(half - np.abs(x)))
            inside[k] = math.copysign(half[k], x[k])
        # the face: the axis along which the point is the most outside (relative)
        k = int(np.argmax(np.abs(x) / half))
        n = np.zeros(3)
        n[k] = math.copysign(1.0, x[k])
        s = inside
        s[k] = n[k] * half[k]
    elif shape in ("cylinder", "capsule"):
        radius, half_len = size[0], size[1]
        z = float(np.clip(x[2], -half_len, half_len))
        radial = np.array([x[0], x[1], 0.0])
        r = float(np.linalg.norm(radial))
        if shape == "capsule" or abs(x[2]) <= half_len or r > radius:
            if shape == "capsule":
                d = x - np.array([0.0, 0.0, z])
                n = d / max(float(np.linalg.norm(d)), 1e-12)
                s = np.array([0.0, 0.0, z]) + radius * n
            else:
                n = radial / max(r, 1e-12)
                s = np.array([0.0, 0.0, z]) + radius * n
        else:  # a flat end of the cylinder
            n = np.array([0.0, 0.0, math.copysign(1.0, x[2])])
            s = np.array([x[0], x[1], n[2] * half_len])
    else:
        raise ConfigError(f"unknown object shape {shape!r}; valid: box, cylinder, sphere, capsule")
    return centre + R @ s, R @ n


@dataclass(frozen=True)
class GraspSetup:
    """What a grasp episode needs from its scenario.

    Attributes:
        world: the MuJoCo world (hand + the free object).
        q_start: (16,) the pre-grasp [rad] (the other fingers parked).
        contact_points_E: each finger's planned contact point in {E} [m].
        surface_points: each finger's contact point on the object at the pre-grasp, {W} [m].
        surface_normals: the object's outward normal there, {W}.
        obj: the object's spec.
    """

    world: World
    q_start: FloatArray
    contact_points_E: dict[str, FloatArray]
    surface_points: dict[str, FloatArray]
    surface_normals: dict[str, FloatArray]
    obj: ObjectSpec


def _parked(hand: HandModel) -> FloatArray:
    q = hand.neutral()
    for f in FINGERS:
        q[hand.description.finger_slice(f)] = PARKED[f]
    return np.clip(q, hand.q_min, hand.q_max)


def _tip_points(
    scenario: GraspScenario, hand: HandModel
) -> dict[str, tuple[FloatArray, FloatArray]]:
    out: dict[str, tuple[FloatArray, FloatArray]] = {}
    for f in scenario.fingers:
        fd = hand.description.finger(f)
        out[f] = contact_point_on_tip(scenario.contacts[f].location, fd.tip_radius,
                                      fd.tip_half_length, fd.tip_centre_z)  # fmt: skip
    return out


def _solve(
    scenario: GraspScenario, hand: HandModel, points: dict[str, tuple[FloatArray, FloatArray]]
) -> tuple[FloatArray, FloatArray]:
    """(q (16,), object centre): every finger whose pre-grasp is not given, and the centre
    when ``object.position`` is not given, such that each fingertip point sits ``squeeze``
    inside the surface nearest to it, its normal against the surface's and its line through
    the centre, and the contact normals balancing each other (least squares, a weak pull
    toward :data:`PRESHAPE` and the
    pads' centroid)."""
    from scipy.optimize import least_squares

    o = scenario.object
    R_O = rpy_to_matrix(*o.rpy)
    q0 = _parked(hand)
    free: list[str] = []
    for f in scenario.fingers:
        given = scenario.contacts[f].q_pregrasp
        q0[hand.description.finger_slice(f)] = PRESHAPE[f] if given is None else given
        if given is None:
            free.append(f)
    q0 = np.clip(q0, hand.q_min, hand.q_max)
    hand.update(q0, np.zeros(16))
    pads = [hand.finger_kinematics(f, points[f][0]).p_point for f in scenario.fingers]
    c0 = np.mean(pads, axis=0)
    fixed_centre = o.position is not None
    if fixed_centre:
        c0 = np.array(o.position, dtype=float)
    slices = [hand.description.finger_slice(f) for f in free]
    # joints kept LIMIT_MARGIN inside their limits: a held object that moves must not push a
    # finger into a limit (its acceleration bound and the contact held to the object would
    # then leave the grasp QP no solution)
    q_lo, q_hi = hand.q_min + LIMIT_MARGIN, hand.q_max - LIMIT_MARGIN
    lo = np.concatenate([q_lo[s] for s in slices] + ([] if fixed_centre else [c0 - 0.1]))
    hi = np.concatenate([q_hi[s] for s in slices] + ([] if fixed_centre else [c0 + 0.1]))
    x0 = np.concatenate([np.clip(q0[s], q_lo[s], q_hi[s]) for s in slices]
                        + ([] if fixed_centre else [c0]))  # fmt: skip

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        q = q0.copy()
        for i, s in enumerate(slices):
            q[s] = x[4 * i : 4 * i + 4]
        return q, (c0 if fixed_centre else x[4 * len(slices) :])

    def residual(x: FloatArray) -> FloatArray:
        q, c = unpack(x)
        hand.update(q, np.zeros(16))
        out = []
        balance = np.zeros(3)
        for f in scenario.fingers:
            pt_E, n_E = points[f]
            kin = hand.finger_kinematics(f, pt_E)
            n = kin.R_WE @ n_E
            balance += n
            # the surface point nearest the fingertip (seen from just outside it): the point
            # sits squeeze deep, on the face (no tangential offset), its normal against it
            surf, m = surface_point(o.shape, o.size, c, R_O, kin.p_point - 0.01 * n)
            d = kin.p_point - surf
            depth = float(d @ m)
            # the normal's line through the centre: a normal force has no moment about it
            lever = np.cross(kin.p_point - c, n)
            out += [np.array([10.0 * (depth + o.squeeze)]), d - depth * m,
                    _NORMAL_WEIGHT * (n + m), 3.0 * lever]  # fmt: skip
        # equal normal forces balance each other: the grasp squeezes without pushing the
        # object away (opposed pads in a pinch)
        out.append(0.5 * _NORMAL_WEIGHT * balance)
        out.append(0.01 * (x[: 4 * len(slices)] - x0[: 4 * len(slices)]) * _NORMAL_WEIGHT)
        if not fixed_centre:
            out.append(0.01 * (x[4 * len(slices) :] - c0))
        return np.concatenate(out)

    if len(x0):
        x = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12,
                          max_nfev=400).x  # fmt: skip
    else:
        x = x0
    return unpack(x)


def object_centre(scenario: GraspScenario, hand: HandModel) -> FloatArray:
    """The object's centre [m]: ``object.position``, or where the pre-grasp search puts it."""
    if scenario.object.position is not None:
        return np.array(scenario.object.position, dtype=float)
    return _solve(scenario, hand, _tip_points(scenario, hand))[1]


def pregrasp(
    scenario: GraspScenario, hand: HandModel
) -> tuple[FloatArray, FloatArray, dict[str, FloatArray], dict[str, FloatArray],
           dict[str, FloatArray]]:  # fmt: skip
    """The pre-grasp: (q (16,), object centre, contact points in {E}, surface points and
    outward normals in {W}) (see the module docstring).

    Raises:
        ConfigError: a fingertip that does not touch the object (names the finger and by how
            much it misses).
    """
    o = scenario.object
    R_O = rpy_to_matrix(*o.rpy)
    points = _tip_points(scenario, hand)
    q, centre = _solve(scenario, hand, points)
    hand.update(q, np.zeros(16))
    points_E: dict[str, FloatArray] = {}
    surface: dict[str, FloatArray] = {}
    normals: dict[str, FloatArray] = {}
    for f in scenario.fingers:
        pt_E, n_E = points[f]
        kin = hand.finger_kinematics(f, pt_E)
        s, n = surface_point(o.shape, o.size, centre, R_O, kin.p_point - 0.01 * (kin.R_WE @ n_E))
        depth = float((s - kin.p_point) @ n)  # > 0: the fingertip point is inside
        angle = math.acos(float(np.clip(-(kin.R_WE @ n_E) @ n, -1.0, 1.0)))
        if not (MIN_DEPTH <= depth <= o.squeeze + MAX_EXTRA_DEPTH) or angle > NORMAL_TOLERANCE:
            where = scenario.contacts[f].location
            side = (f"{1e3 * -depth:.1f} mm outside" if depth < 0.0
                    else f"{1e3 * depth:.1f} mm deep in")  # fmt: skip
            raise ConfigError(
                f"scenario {scenario.name}: the pre-grasp does not touch: finger {f}'s "
                f"fingertip ({where}) ends {side} the {o.shape}, its normal {angle:.2f} rad off "
                f"the surface's (a touch is {1e3 * MIN_DEPTH:.1f} to "
                f"{1e3 * (o.squeeze + MAX_EXTRA_DEPTH):.1f} mm deep and at most "
                f"{NORMAL_TOLERANCE} rad off; move object.position, resize the object or give "
                "contacts.<finger>.q_pregrasp)"
            )
        points_E[f] = pt_E
        surface[f] = s
        normals[f] = n
    return q, centre, points_E, surface, normals


def build_grasp_episode(scenario: GraspScenario, hand: HandModel) -> GraspSetup:
    """World and pre-grasp of one grasp scenario (the hand model is used for geometry only).

    Raises:
        ConfigError: a pre-grasp that does not touch (:func:`pregrasp`).
    """
    q, centre, points_E, surface, normals = pregrasp(scenario, hand)
    o = scenario.object
    spec = ObjectSpec(
        name="object",
        shape=o.shape,
        size=tuple(o.size),
        position=(float(centre[0]), float(centre[1]), float(centre[2])),
        rpy=tuple(float(x) for x in matrix_to_rpy(rpy_to_matrix(*o.rpy))),  # type: ignore[arg-type]
        friction=o.friction,
        fixed=False,
        mass=o.mass,
        condim=4,  # a fingertip's pad resists spinning about its normal
    )
    mm = scenario.mismatch
    world = World(
        hand.description,
        [spec],
        WorldSettings(
            scene="hand",
            timestep=1.0 / scenario.control.physics_hz,
            mismatch=WorldMismatch(
                link_mass_scale=mm.link_mass_scale,
                joint_friction=mm.joint_friction,
                torque_offset=(mm.torque_offset,),
            ),
        ),
    )
    return GraspSetup(world, q, points_E, surface, normals, spec)


def static_grasp_torques(
    scenario: GraspScenario, hand: HandModel, setup: GraspSetup, recipe: str = "qp_grasp.toml"
) -> dict[str, FloatArray]:
    """The joint torques [N m] of each finger that hold the object at rest at the pre-grasp
    with the scenario's normal-force targets: the grasp recipe's QP at that configuration
    (contact targets along the normals, the object's true mass and inertia of its shape), its
    torque limits lifted so that the answer is what holding NEEDS.

    Raises:
        ConfigError: no contact forces inside the friction pyramids and normal-force bounds
            balance the object's weight (the QP has no solution, or only one in which the
            object accelerates by more than :data:`MAX_STATIC_ACCELERATION`; names the
            friction and the forces).
    """
    from qpfinger.control.qp import FingertipContact, load_recipe, validate_recipe
    from qpfinger.exceptions import NoSolutionFound, SolverError
    from qpfinger.types import FingerLimits

    r = validate_recipe(load_recipe(recipe), family="qp_grasp")
    fingers = list(scenario.fingers)
    f = r.build(chains=[(n, 4) for n in fingers], objects=[("object", fingers)])
    q = setup.q_start
    hand.update(q, np.zeros(16))
    for n in fingers:
        kin = hand.finger_kinematics(n, setup.contact_points_E[n])
        lim = hand.limits(n)
        f.chain(n).update(kin, FingerLimits(np.full(4, 1e3), lim.q_min, lim.q_max, lim.v_max))
    o = scenario.object
    obj = f.object("object")
    obj.set_inertia(o.mass, shape_inertia(o.shape, o.size, o.mass))
    obj.update(np.asarray(setup.obj.position), rpy_to_matrix(*o.rpy), np.zeros(3), np.zeros(3))
    obj.start()
    mu = scenario.friction_estimate
    for n in fingers:
        c = cast("FingertipContact", f.contact(n))
        c.start()
        i0, i1, i2 = (float(x) for x in -setup.surface_normals[n])
        inward = (i0, i1, i2)
        c.update(inward, inward, inward, mu, scenario.contacts[n].target.normal_force, 0.0, 0.0)
    forces = ", ".join(f"{n} {scenario.contacts[n].target.normal_force} N" for n in fingers)
    try:
        x = f.make_solver("daqp").solve(f.assemble()).x
    except (NoSolutionFound, SolverError):
        x = None
    # the object's equation is hard and its pose a task: a QP that can only let the object
    # accelerate has no static grasp either
    a_c = None if x is None else x[f.variables.slice("accel:object")][:3]
    if a_c is None or float(np.linalg.norm(a_c)) > MAX_STATIC_ACCELERATION:
        raise ConfigError(
            f"scenario {scenario.name}: the {o.mass} kg {o.shape} cannot be held at friction "
            f"{mu} with normal forces {forces} (each at most twice its target): raise the "
            "normal forces or the friction, or lighten the object"
        )
    assert x is not None
    return {n: x[f.variables.slice(f"tau:{n}")] for n in fingers}


def check_torques(scenario: GraspScenario, hand: HandModel, setup: GraspSetup) -> None:
    """Refuse, before running, an object the hand's torques cannot hold at the pre-grasp
    (:func:`static_grasp_torques` beyond a joint's limit).

    Raises:
        ConfigError: "needs at least X N m on <finger> joint <j> (its limit is Y N m)".
    """
    need = static_grasp_torques(scenario, hand, setup)
    for n, tau in need.items():
        limit = hand.limits(n).tau_max
        over = np.abs(tau) - limit
        j = int(np.argmax(over))
        if over[j] > 0.0:
            raise ConfigError(
                f"scenario {scenario.name}: holding the {scenario.object.mass} kg "
                f"{scenario.object.shape} needs at least {abs(float(tau[j])):.3f} N m on {n} "
                f"joint {j} (its limit is {float(limit[j]):.3f} N m): lighten the object, "
                "lower the normal forces or raise the friction"
            )


def shape_inertia(shape: str, size: tuple[float, ...], mass: float) -> FloatArray:
    """(3, 3) inertia of a solid shape about its centre, in its frame (MuJoCo's sizes) [kg m^2]."""
    if shape == "sphere":
        return np.eye(3) * 0.4 * mass * size[0] ** 2
    if shape == "box":
        a, b, c = (2.0 * x for x in size)
        return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    r, h = size[0], 2.0 * size[1]
    if shape == "capsule":
        h = h + 2.0 * r * 0.75  # the hemispheres' share, approximately
    side = mass * (3.0 * r * r + h * h) / 12.0
    return np.diag([side, side, 0.5 * mass * r * r])
