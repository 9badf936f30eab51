"""From a scenario to a MuJoCo world: object placement and the hand's start configuration.

The object is placed so that, at ``approach.q_contact``, the chosen fingertip point touches it
(see :mod:`qpfinger.scenario`); the other fingers are parked away from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpfinger.geometry import matrix_to_rpy
from qpfinger.hand.hand_model import HandModel
from qpfinger.scenario import Scenario, contact_point_on_tip
from qpfinger.simulation.world import ObjectSpec, World, WorldMismatch, WorldSettings
from qpfinger.types import FINGERS, FloatArray

PARKED: dict[str, tuple[float, float, float, float]] = {
    "index": (0.0, -0.15, 0.0, 0.0),
    "middle": (0.0, -0.15, 0.0, 0.0),
    "ring": (0.0, -0.15, 0.0, 0.0),
    "thumb": (0.3, 0.0, 0.0, 0.0),
}
"""Joint configuration [rad] of the fingers that a scenario does not use: straight, slightly
extended, thumb rotated away from the palm."""

FLEXION_JOINTS: dict[str, tuple[int, ...]] = {
    "index": (1, 2, 3),
    "middle": (1, 2, 3),
    "ring": (1, 2, 3),
    "thumb": (2, 3),
}
"""The joints that close each finger (``approach.open`` and ``approach.press`` act on them)."""


@dataclass(frozen=True)
class EpisodeSetup:
    """What the runner needs from a scenario: world, start and target configurations."""

    world: World
    q_start: FloatArray  # (16,) [rad]
    q_target: FloatArray  # (4,) [rad] the finger's PD target
    q_hold: FloatArray  # (16,) [rad] hold positions of the other fingers
    contact_point_E: FloatArray  # the planned contact point in {E} [m]
    obj: ObjectSpec


def _clip(hand: HandModel, finger: str, q: FloatArray) -> FloatArray:
    s = hand.description.finger_slice(finger)
    return np.clip(q, hand.q_min[s], hand.q_max[s])


def place_object(scenario: Scenario, hand: HandModel) -> tuple[ObjectSpec, FloatArray]:
    """Object pose so that the fingertip point touches it at ``q_contact``.

    Returns:
        (object spec, contact point in {E}).
    """
    finger = scenario.finger
    fd = hand.description.finger(finger)
    q = hand.neutral()
    for f in FINGERS:
        q[hand.description.finger_slice(f)] = PARKED[f]
    q[hand.description.finger_slice(finger)] = scenario.approach.q_contact
    q = np.clip(q, hand.q_min, hand.q_max)
    hand.update(q, np.zeros(16))
    p_tip, R = hand.tip_pose(finger)
    pt_E, n_E = contact_point_on_tip(
        scenario.approach.contact_location, fd.tip_radius, fd.tip_half_length, fd.tip_centre_z
    )
    p = p_tip + R @ pt_E
    n = R @ n_E  # outward normal of the tip = into the object
    lateral = R[:, 1] - (R[:, 1] @ n) * n
    lateral /= np.linalg.norm(lateral)
    third = np.cross(n, lateral)
    o = scenario.object
    gap = o.gap
    if o.shape == "box":
        depth = o.size[2]
        rot = np.column_stack([lateral, third, n])  # local z along n
    elif o.shape == "sphere":
        depth = o.size[0]
        rot = np.column_stack([lateral, third, n])
    else:  # cylinder / capsule: axis along the tip's lateral axis
        depth = o.size[0]
        rot = np.column_stack([third, n, lateral])  # local z (axis) = lateral
    centre = p + n * (depth + gap)
    spec = ObjectSpec(
        name="object",
        shape=o.shape,
        size=tuple(o.size),
        position=(float(centre[0]), float(centre[1]), float(centre[2])),
        rpy=tuple(float(x) for x in matrix_to_rpy(rot)),  # type: ignore[arg-type]
        friction=o.friction,
        fixed=o.fixed,
        mass=o.mass,
    )
    return spec, pt_E


SUPPORT_HALF_SIZE = (0.05, 0.05, 0.005)  # [m] the plate a free object rests on


def support_under(obj: ObjectSpec) -> ObjectSpec:
    """A fixed plate whose top touches the lowest point of a free object, so that the object
    rests where the scenario placed it (same friction as the object)."""
    from qpfinger.geometry import rpy_to_matrix

    R = rpy_to_matrix(*obj.rpy)
    if obj.shape == "box":
        reach = float(np.abs(R[2, :]) @ np.asarray(obj.size))
    elif obj.shape == "sphere":
        reach = obj.size[0]
    elif obj.shape == "capsule":
        reach = obj.size[0] + obj.size[1] * abs(R[2, 2])
    else:  # cylinder: radius across the axis, half-height along it
        axis_z = abs(R[2, 2])
        reach = obj.size[1] * axis_z + obj.size[0] * float(np.sqrt(max(0.0, 1 - axis_z**2)))
    x, y, z = obj.position
    top = z - reach
    return ObjectSpec(
        name="support",
        shape="box",
        size=SUPPORT_HALF_SIZE,
        position=(x, y, top - SUPPORT_HALF_SIZE[2]),
        friction=obj.friction,
        fixed=True,
    )


def build_episode(scenario: Scenario, hand: HandModel) -> EpisodeSetup:
    """World and configurations of one scenario (the hand model is only used for geometry)."""
    finger = scenario.finger
    obj, pt_E = place_object(scenario, hand)
    objects = [obj] if obj.fixed else [obj, support_under(obj)]
    mm = scenario.mismatch
    world = World(
        hand.description,
        objects,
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
    ap = scenario.approach
    qc = np.array(ap.q_contact, dtype=float)
    flex = list(FLEXION_JOINTS[finger])
    q_start_f = qc.copy()
    q_start_f[flex] -= ap.open
    q_target_f = qc.copy()
    q_target_f[flex] += ap.press
    if ap.q_start is not None:
        q_start_f = np.array(ap.q_start, dtype=float)
    if ap.q_target is not None:
        q_target_f = np.array(ap.q_target, dtype=float)
    q0 = np.zeros(16)
    for f in FINGERS:
        q0[hand.description.finger_slice(f)] = PARKED[f]
    s = hand.description.finger_slice(finger)
    q0[s] = q_start_f
    q0 = np.clip(q0, hand.q_min, hand.q_max)
    return EpisodeSetup(
        world=world,
        q_start=q0,
        q_target=_clip(hand, finger, q_target_f),
        q_hold=q0.copy(),
        contact_point_E=pt_E,
        obj=obj,
    )
