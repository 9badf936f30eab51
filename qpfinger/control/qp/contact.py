"""One fingertip contact of a formulation: its force variable, its state and its blocks.

A :class:`FingertipContact` groups what belongs to one contact: the force variable
``force:<name>`` (the force of its fingertip on the object, in {W} [N]), the contact's tick
data (normal, tangent basis, target ratio, rotation error, pivot anchor, orientation
reference, friction, normal-force target) and the blocks that act on it -- the pivot task,
the rotation task about the contact, the normal-force task and bounds, the force-direction
task with its PI, the friction pyramid -- and its term J_c^T of its chain's dynamics. One
finger pressing is one contact; a pinch is two.

Once per tick :meth:`FingertipContact.update` turns the estimated contact and the desired
direction into the contact's data, in ONE compiled call (:func:`contact_geometry`): the
target clamped into the friction cone (the pyramid's :func:`~qpfinger.geometry.closest_in_cone`),
the tangent basis with o along the target's tangential part (a vertex of the pyramid there),
the rotation that takes the measured direction onto the target, and the force-direction PI.
Each of these formulas lives with its class (:mod:`qpfinger.geometry`,
:mod:`~qpfinger.control.qp.friction_pyramid`, :mod:`~qpfinger.control.qp.force_direction_task`);
the kernel here only composes them.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import numpy as np

from qpfinger.control.qp.base import Block
from qpfinger.control.qp.chain import Chain
from qpfinger.control.qp.force_direction_task import ForceDirectionTask, direction_ratio
from qpfinger.control.qp.friction_pyramid import FrictionPyramid, effective_friction
from qpfinger.control.qp.normal_force_task import NormalForceTask
from qpfinger.control.qp.pivot_task import PivotTask
from qpfinger.exceptions import ConfigError
from qpfinger.geometry import (
    Vec3,
    angle_axis_between,
    closest_in_cone,
    dot,
    norm,
    perpendicular,
    reject,
    tangent_basis,
)
from qpfinger.jit import kernel
from qpfinger.types import FingerKinematics, FloatArray

_NO_VECTOR: Vec3 = (0.0, 0.0, 0.0)
_MAX_SAMPLE_DT = 0.1
"""Longest tick interval the pivot anchor integrates [s]."""


@kernel
def contact_geometry(
    desired: Vec3, n: Vec3, hint: Vec3, has_hint: bool, measured: Vec3, has_measured: bool,
    mu: float, margin: float, headroom: float, cos_half: float, cs: FloatArray, has_task: bool,
    dt: float, kp: float, ki: float, max_correction: float, integral: Vec3,
    normal_out: FloatArray, tangents_out: FloatArray, axis_out: FloatArray,
    ratio_out: FloatArray, offset_out: FloatArray,
) -> tuple[Vec3, bool, float, float, bool, Vec3, float, float, float, float]:  # fmt: skip
    """The contact's data of one tick, in one compiled call (``offset_out`` gets the
    force-direction PI's integral share, the estimated disturbance the pyramid follows).

    1. target: ``desired`` if it lies in the cone of half-angle atan(mu') about n, else the
       closest direction on its boundary (:func:`~qpfinger.geometry.closest_in_cone`);
       mu' = max(mu - margin, 0), the pyramid's apothem mu_in = mu' cos_half (cos(pi/N));
    2. tangent basis (o, t, n) (:func:`~qpfinger.geometry.tangent_basis`), o along the
       target's tangential part (else the previous tick's ``hint``), written to
       ``normal_out``/``tangents_out``;
    3. rotation (theta, r) taking the measured direction onto the target
       (:func:`~qpfinger.geometry.angle_axis_between`; ``axis_out`` gets r), and theta
       against the desired direction when the target was clamped;
    4. with a force-direction task, its target ratio s* (the PI closed on the measured
       direction, :func:`~qpfinger.control.qp.force_direction_task.direction_ratio`) into
       ``ratio_out``, capped at the pyramid of mu + headroom (the pyramid's own cap).

    Returns:
        (o, target_clamped, theta, theta_desired, ratio_clamped, integral, e_o, e_t,
        correction_o, correction_t).
    """
    mu_eff = effective_friction(mu, margin)
    mu_in = mu_eff * cos_half
    mu_cap = effective_friction(mu + headroom, 0.0)  # the estimate plus the headroom, no margin
    if not has_hint or abs(dot(hint, n)) > 0.99:
        hint = perpendicular(n)
    target, clamped = closest_in_cone(desired, n, mu_eff, hint)
    along = target if norm(reject(target, n)) > 1e-6 else hint
    o, t = tangent_basis(n, along)
    for i in range(3):
        normal_out[i] = n[i]
        tangents_out[i, 0] = o[i]
        tangents_out[i, 1] = t[i]
    theta = theta_desired = 0.0
    if has_measured:
        _, theta, _, _, axis = angle_axis_between(measured, target, 1e-12)
        for i in range(3):
            axis_out[i] = axis[i]
        theta_desired = angle_axis_between(measured, desired, 1e-12)[1] if clamped else theta
    ratio_clamped = False
    e0 = e1 = c0 = c1 = 0.0
    if has_task:
        r0, r1, ratio_clamped, integral, e0, e1, c0, c1, g0, g1 = direction_ratio(
            target, measured, has_measured, n, o, t, dt, kp, ki, max_correction, integral,
            mu_in, mu_eff, cs, mu_cap * cos_half, mu_cap,
        )  # fmt: skip
        ratio_out[0] = r0
        ratio_out[1] = r1
        offset_out[0] = g0
        offset_out[1] = g1
    return o, clamped, theta, theta_desired, ratio_clamped, integral, e0, e1, c0, c1


@kernel
def jacobian_transpose_into(J_c: FloatArray, out: FloatArray) -> None:
    """out (nv, 3) = J_c^T: the contact's term of its chain's dynamics rows [m]."""
    for i in range(J_c.shape[1]):
        for k in range(3):
            out[i, k] = J_c[k, i]


class ContactStep(NamedTuple):
    """What :meth:`FingertipContact.update` found this tick.

    Attributes:
        target_clamped: the desired direction lay outside the cone (the closest direction on
            its boundary is the target).
        theta: angle of the rotation from the measured direction onto the target [rad]
            (0 without a measurement).
        theta_desired: the same onto the desired direction [rad].
        ratio_clamped: the force-direction PI's ratio was projected onto the pyramid.
        anchor_reset: the pivot anchor jumped onto the contact point (a slip).
    """

    target_clamped: bool
    theta: float
    theta_desired: float
    ratio_clamped: bool
    anchor_reset: bool


class FingertipContact:
    """One contact of a formulation (see the module docstring).

    Args:
        name: the contact's name (its force variable is ``force:<name>``).
        chain: the chain of joints whose fingertip makes the contact; the contact registers
            itself on it (its term of the chain's dynamics).

    Attributes:
        kinematics: its chain's terms (:attr:`Chain.kinematics`), taken at the contact point:
            ``J_v`` is the contact Jacobian J_c and ``p_point`` the contact point p_c (a chain
            has one contact, whose point is the chain's operational point).
        normal: (3,) unit outward normal n in {W} (into the object): n^T f > 0 presses.
        tangents: (3, 2) T = [o, t], (o, t, n) right-handed, o along the target's tangential
            part (a vertex of the friction pyramid there).
        ratio: (2,) target tangential-to-normal ratio s* in (o, t): f parallel to n + T s*.
        ratio_offset: (2,) the part of s* that compensates the estimated disturbance between
            the model's force and the measured one (the force-direction PI's integral share):
            the friction pyramid constrains s* less it, the force the contact will feel.
        theta, axis: rotation (angle [rad], unit axis in {W}) from the MEASURED force
            direction onto the (feasible) target.
        anchor: (3,) pivot anchor p_c0 in {W} [m] (see
            :class:`~qpfinger.control.qp.PivotTask`).
        orientation: (3, 3) reference orientation of the fingertip frame {E} in {W}: the
            orientation at the start of the direction phase.
        friction: friction coefficient the controller is told [-] (the pyramid subtracts its
            margin).
        normal_force_target: the normal-force target f_n* [N]; normal_force: what the QP asks
            of its model, the target or, closed on a measured force in newtons, the target
            corrected by the normal-force task's PI [N].
        blocks: the contact's blocks by name (the formulation registers them).
    """

    def __init__(self, name: str, chain: Chain) -> None:
        self.name = str(name)
        self.chain = chain
        if chain.contacts:
            raise ConfigError(
                f"chain {chain.name!r} has a contact already: a chain's kinematics are taken "
                "at its one contact point (a pinch is two chains, one contact each)"
            )
        chain.contacts.append(self)
        self.normal = np.array([0.0, 0.0, 1.0])
        self.tangents = np.eye(3)[:, :2].copy()
        self.ratio = np.zeros(2)
        self.ratio_offset = np.zeros(2)
        self.theta = 0.0
        self.axis = np.array([0.0, 0.0, 1.0])
        self.anchor = np.zeros(3)
        self.orientation = np.eye(3)
        self.friction = 0.8
        self.normal_force = 0.5
        self.normal_force_target = 0.5
        self.blocks: dict[str, Block] = {}
        self._pyramid: FrictionPyramid | None = None
        self._direction: ForceDirectionTask | None = None
        self._pivot: PivotTask | None = None
        self._normal_task: NormalForceTask | None = None
        self._tangent: Vec3 | None = None
        self._last_tick_t: float | None = None

    @property
    def force(self) -> str:
        """Name of its force variable."""
        return f"force:{self.name}"

    @property
    def kinematics(self) -> FingerKinematics:
        """Its chain's terms at this tick, taken at the contact point (see the attributes)."""
        k = self.chain.kinematics
        if k is None:
            raise ConfigError(f"contact {self.name!r}: update its chain first (Chain.update)")
        return k

    def block(self, name: str) -> Block | None:
        """The contact's block called ``name`` (None when the formulation has none)."""
        return self.blocks.get(name)

    def attach(self, block: Block) -> None:
        """Register one of the contact's blocks (the formulation does, once, when built)."""
        self.blocks[block.name] = block
        # the blocks the contact's update drives, found once by name
        pyramid = self.blocks.get("friction_pyramid")
        self._pyramid = pyramid if isinstance(pyramid, FrictionPyramid) else None
        self._direction = cast("ForceDirectionTask | None", self.blocks.get("force_direction"))
        self._pivot = cast("PivotTask | None", self.blocks.get("pivot"))
        normal = self.blocks.get("normal_force")
        self._normal_task = normal if isinstance(normal, NormalForceTask) else None

    @property
    def pyramid(self) -> FrictionPyramid:
        """The contact's friction pyramid (every contact has one)."""
        if self._pyramid is None:
            raise ConfigError(f"contact {self.name!r} has no friction_pyramid constraint")
        return self._pyramid

    @property
    def direction(self) -> ForceDirectionTask | None:
        """The contact's force-direction task, if the formulation has one."""
        return self._direction

    @property
    def pivot(self) -> PivotTask | None:
        """The contact's pivot task, if the formulation has one."""
        return self._pivot

    def reset(self) -> None:
        """Forget the episode: tangent hint, tick time, the blocks' own state."""
        self._tangent = None
        self._last_tick_t = None
        for b in self.blocks.values():
            reset = getattr(b, "reset", None)
            if reset is not None:
                reset()

    def start(self) -> None:
        """The direction phase starts: the pivot anchor is the contact point now, the
        orientation reference the fingertip's orientation now (the chain's kinematics: update
        the chain first); the PI and the anchor's history start afresh."""
        kinematics = self.kinematics
        self.anchor[:] = kinematics.p_point
        self.orientation[:] = kinematics.R_WE
        self._last_tick_t = None
        for name in ("pivot", "force_direction", "normal_force"):
            b = self.blocks.get(name)
            if b is not None:
                b.reset()  # type: ignore[attr-defined]

    def update(
        self,
        normal: Vec3,
        measured: Vec3 | None,
        desired: Vec3,
        friction: float,
        normal_force: float,
        sample_dt: float,
        t: float,
        measured_normal_force: float | None = None,
    ) -> ContactStep:
        """This tick's contact data from the estimated contact and the desired direction (the
        chain must have this tick's kinematics, at the estimated contact point).

        Args:
            normal: unit estimated contact normal in {W}.
            measured: unit measured force direction in {W} (None without a measurement).
            desired: unit desired force direction in {W}.
            friction: friction coefficient the controller is told [-].
            normal_force: normal-force target [N].
            sample_dt: time since the previous NEW tactile sample [s], 0 when none arrived
                (the direction integral advances on new samples only).
            t: controller time [s] (the pivot anchor rolls with the contact between ticks).
            measured_normal_force: the normal force the sensor measures [N] (None when the
                sensor does not measure newtons): with gains on it, the normal-force task
                and bounds ask the model for the target corrected by a PI on it
                (:meth:`~qpfinger.control.qp.NormalForceTask.command`).
        """
        kinematics = self.kinematics
        self.friction = friction
        self.normal_force_target = normal_force
        nf = self._normal_task
        if nf is not None and nf.closed_loop:
            self.normal_force = nf.command(normal_force, measured_normal_force, sample_dt)
        else:
            self.normal_force = normal_force
        pyr = self.pyramid
        task = self._direction
        hint = self._tangent
        if task is not None:
            kp, ki, max_correction, integral = task.pi_state()
        else:
            kp = ki = max_correction = 0.0
            integral = _NO_VECTOR
        o, clamped, theta, theta_desired, ratio_clamped, integral, e0, e1, c0, c1 = (
            contact_geometry(
                desired, normal, hint if hint is not None else _NO_VECTOR, hint is not None,
                measured if measured is not None else _NO_VECTOR, measured is not None,
                friction, pyr.margin, pyr.headroom, pyr.cos_half, pyr.facet_table, task is not None,
                sample_dt, kp, ki, max_correction,
                integral, self.normal, self.tangents, self.axis, self.ratio, self.ratio_offset,
            )
        )  # fmt: skip
        self._tangent = o
        self.theta = theta  # 0 without a measurement
        if task is not None:
            task.advance(integral, (e0, e1), (c0, c1))
        # the pivot anchor rolls with the contact, so that p_c - p_c0 is the slip (only used,
        # hence only kept up to date, when the pivot has a position gain)
        anchor_reset = False
        pivot = self._pivot
        if pivot is not None and pivot.kp != 0.0:
            last = self._last_tick_t
            tick_dt = t - last if last is not None and math.isfinite(t) else 0.0
            self._last_tick_t = t if math.isfinite(t) else last
            anchor_reset = pivot.update_anchor(
                self.anchor, kinematics.p_point, kinematics.J_v @ kinematics.v,
                min(max(tick_dt, 0.0), _MAX_SAMPLE_DT),
            )  # fmt: skip
        return ContactStep(bool(clamped), theta, theta_desired, bool(ratio_clamped), anchor_reset)

    def write_dynamics_term(self, out: FloatArray) -> None:
        """Write J_c^T (nv, 3) into ``out``: the contact's columns of its chain's dynamics."""
        jacobian_transpose_into(self.chain.kinematics.J_v, out)  # type: ignore[union-attr]
