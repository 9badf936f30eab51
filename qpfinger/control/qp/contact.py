"""One fingertip contact of a formulation: its force variable, its state and its blocks.

A :class:`FingertipContact` groups what belongs to one contact: the force variable
``force:<name>`` (the force of its fingertip on the object, in {W} [N]), the contact's tick
data (normal, tangent basis, target ratio, rotation error, pivot anchor, orientation
reference, friction, normal-force target) and the blocks that act on it -- the pivot task,
the rotation task about the contact, the normal-force task and bounds, the force-direction
task with its PI, the friction pyramid -- and its term J_c^T of its chain's dynamics. One
finger pressing is one contact; a pinch is two.

Once per tick :meth:`FingertipContact.update` computes the tick's GEOMETRY from the estimated
contact and the desired direction, in ONE compiled call (:func:`contact_geometry`): the target
clamped into the friction cone (:func:`~qpfinger.geometry.closest_in_cone`), the tangent basis
with o along the target's tangential part (a vertex of the pyramid there) and the rotation
that takes the measured direction onto the target. Then it advances its STATEFUL blocks
through the one protocol of :class:`~qpfinger.control.qp.Block` (``start``/``advance``/
``reset``, with a :class:`~qpfinger.control.qp.contact_tick.ContactTick`): each owns its
state -- the force-direction PI its integral, the normal-force task its PI and trust rule,
the pivot its anchor -- and the contact names none of them. A new stateful task is one
module.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from qpfinger.control.qp.base import Block
from qpfinger.control.qp.chain import Chain
from qpfinger.control.qp.contact_tick import ContactTick
from qpfinger.control.qp.friction_pyramid import FrictionPyramid, effective_friction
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
TICK_DATA: tuple[str, ...] = (
    "normal", "tangents", "ratio", "ratio_offset", "theta", "axis", "anchor", "orientation",
    "friction", "normal_force", "normal_force_target",
)  # fmt: skip
"""The contact's tick data its blocks read (the one list: see the attributes of
:class:`FingertipContact`; :class:`~qpfinger.control.qp.synthetic.ContactData` copies it)."""
_MAX_SAMPLE_DT = 0.1
"""Longest tick interval the pivot anchor integrates [s]."""


@kernel
def contact_geometry(
    desired: Vec3, n: Vec3, hint: Vec3, has_hint: bool, measured: Vec3, has_measured: bool,
    mu: float, margin: float, normal_out: FloatArray, tangents_out: FloatArray,
    axis_out: FloatArray,
) -> tuple[Vec3, Vec3, Vec3, bool, float, float]:  # fmt: skip
    """The contact's geometry of one tick, in one compiled call.

    1. target: ``desired`` if it lies in the cone of half-angle atan(mu') about n, else the
       closest direction on its boundary (:func:`~qpfinger.geometry.closest_in_cone`);
       mu' = max(mu - margin, 0);
    2. tangent basis (o, t, n) (:func:`~qpfinger.geometry.tangent_basis`), o along the
       target's tangential part (else the previous tick's ``hint``), written to
       ``normal_out``/``tangents_out``;
    3. rotation (theta, r) taking the measured direction onto the target
       (:func:`~qpfinger.geometry.angle_axis_between`; ``axis_out`` gets r), and theta
       against the desired direction when the target was clamped.

    Returns:
        (o, t, target, target_clamped, theta, theta_desired).
    """
    mu_eff = effective_friction(mu, margin)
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
    return o, t, target, clamped, theta, theta_desired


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
        report: what the stateful blocks reported this tick (:meth:`Block.advance`), e.g.
            ``ratio_clamped`` (the force-direction PI's ratio was projected onto the
            pyramid), ``anchor_reset`` (the pivot anchor jumped onto the contact point: a
            slip), ``normal_force_measured`` and ``normal_force_command`` [N].
    """

    target_clamped: bool
    theta: float
    theta_desired: float
    report: dict[str, Any]

    @property
    def ratio_clamped(self) -> bool:
        """The force-direction PI's ratio was projected onto the pyramid."""
        return bool(self.report.get("ratio_clamped", False))

    @property
    def anchor_reset(self) -> bool:
        """The pivot anchor jumped onto the contact point (a slip)."""
        return bool(self.report.get("anchor_reset", False))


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
        anchor: (3,) pivot anchor p_c0 in {W} [m], the pivot task's own (see
            :class:`~qpfinger.control.qp.PivotTask`; a contact without one keeps a zero).
        target: the feasible target direction of this tick (unit, {W}); basis: (n, o, t) of
            this tick (tuples, for the stateful blocks' kernels).
        orientation: (3, 3) reference orientation of the fingertip frame {E} in {W}: the
            orientation at the start of the direction phase.
        friction: friction coefficient the controller is told [-] (the pyramid subtracts its
            margin).
        normal_force_target: the normal-force target f_n* [N]; normal_force: what the QP asks
            of its model, the target or, closed on a measured force in newtons, the target
            corrected by the normal-force task's PI [N].
        blocks: the contact's blocks by name (the formulation registers them).
    """

    contact_type = "fingertip"
    """The name recipes build it by (:meth:`~qpfinger.control.qp.QPRecipe.build`)."""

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
        self.orientation = np.eye(3)
        self.friction = 0.8
        self.normal_force = 0.5
        self.normal_force_target = 0.5
        self.target: Vec3 = (0.0, 0.0, 1.0)
        self.basis: tuple[Vec3, Vec3, Vec3] = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        self.blocks: dict[str, Block] = {}
        self._anchor = np.zeros(3)
        self._pyramid: FrictionPyramid | None = None
        self._stateful: tuple[Block, ...] = ()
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

    @property
    def anchor(self) -> FloatArray:
        """(3,) the pivot anchor p_c0 in {W} [m]: a block's that owns one (``anchor``
        attribute: the pivot task), else a zero the contact keeps (writable in place)."""
        for b in self._stateful:
            a = getattr(b, "anchor", None)
            if isinstance(a, np.ndarray):
                return a
        return self._anchor

    def block(self, name: str) -> Block | None:
        """The contact's block called ``name`` (None when the formulation has none)."""
        return self.blocks.get(name)

    def attach(self, block: Block) -> None:
        """Register one of the contact's blocks (the formulation does, once, when built)."""
        self.blocks[block.name] = block
        if isinstance(block, FrictionPyramid):
            self._pyramid = block
        # the blocks with state, advanced at every tick in the recipe's order
        self._stateful = tuple(b for b in self.blocks.values() if b.is_stateful())

    @property
    def pyramid(self) -> FrictionPyramid:
        """The contact's friction pyramid (every contact has one)."""
        if self._pyramid is None:
            raise ConfigError(f"contact {self.name!r} has no friction_pyramid constraint")
        return self._pyramid

    def reset(self) -> None:
        """Forget the episode: tangent hint, tick time, the blocks' own state."""
        self._tangent = None
        self._last_tick_t = None
        for b in self.blocks.values():
            b.reset()

    def start(self) -> None:
        """The direction phase starts: the orientation reference is the fingertip's
        orientation now (the chain's kinematics: update the chain first), and every block
        starts its state afresh (:meth:`Block.start`: the pivot's anchor is the contact point
        now, the PIs' integrals zero)."""
        kinematics = self.kinematics
        self.orientation[:] = kinematics.R_WE
        self._last_tick_t = None
        for b in self.blocks.values():
            b.start()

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
        edge_share: float = 0.0,
    ) -> ContactStep:
        """This tick's contact data from the estimated contact and the desired direction (the
        chain must have this tick's kinematics, at the estimated contact point): the geometry
        (:func:`contact_geometry`), then every stateful block advanced
        (:meth:`Block.advance`).

        Args:
            normal: unit estimated contact normal in {W}.
            measured: unit measured force direction in {W} (None without a measurement).
            desired: unit desired force direction in {W}.
            friction: friction coefficient the controller is told [-].
            normal_force: normal-force target [N] (the command too, unless a block closes a
                loop on it).
            sample_dt: time since the previous NEW tactile sample [s], 0 when none arrived
                (the integrals advance on new samples only).
            t: controller time [s] (the pivot anchor rolls with the contact between ticks).
            measured_normal_force: the normal force the sensor measures [N] (None when the
                sensor does not measure newtons); its trust rule is the normal-force task's.
            edge_share: share of the signal on the array's boundary taxels [-].
        """
        self.friction = friction
        self.normal_force_target = normal_force
        self.normal_force = normal_force
        pyr = self.pyramid
        hint = self._tangent
        o, tt, target, clamped, theta, theta_desired = contact_geometry(
            desired, normal, hint if hint is not None else _NO_VECTOR, hint is not None,
            measured if measured is not None else _NO_VECTOR, measured is not None,
            friction, pyr.margin, self.normal, self.tangents, self.axis,
        )  # fmt: skip
        self._tangent = o
        self.target = target
        self.basis = (normal, o, tt)
        self.theta = theta  # 0 without a measurement
        last = self._last_tick_t
        tick_dt = t - last if last is not None and math.isfinite(t) else 0.0
        self._last_tick_t = t if math.isfinite(t) else last
        tick = ContactTick(measured, measured_normal_force, edge_share, sample_dt,
                           min(max(tick_dt, 0.0), _MAX_SAMPLE_DT), t)  # fmt: skip
        report: dict[str, Any] = {}
        for b in self._stateful:
            r = b.advance(tick)
            if r:
                report.update(r)
        return ContactStep(bool(clamped), theta, theta_desired, report)

    def write_dynamics_term(self, out: FloatArray) -> None:
        """Write J_c^T (nv, 3) into ``out``: the contact's columns of its chain's dynamics."""
        jacobian_transpose_into(self.chain.kinematics.J_v, out)  # type: ignore[union-attr]
