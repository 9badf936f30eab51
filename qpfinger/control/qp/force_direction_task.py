"""Force-direction task, closed on the MEASURED tactile direction.

The task asks the contact force f on the object to be parallel to ``n + T s*``:

    residual = T^T f - s* (n^T f)          (2 rows, [N]),

with T = [o, t] the contact tangents and s* the target tangential-to-normal ratio. This is
linear in f and independent of the force magnitude (the normal-force task sets that), and
``f = f_n (n + T s*)`` makes it zero for every f_n.

The target ratio is the feed-forward of the (feasible) desired direction u_d plus a PI
correction on the error between desired and MEASURED ratios:

    s_d = T^T u_d / (n^T u_d),      s_m = T^T u_m / (n^T u_m),      e = s_d - s_m,
    g   = Ki integral(e dt)                 (the integral's share),
    s*  = C(g + P(s_d + Kp e)),

P the projection onto the pyramid's section (the friction estimate less the margin), C the
projection onto the pyramid of the friction estimate plus the pyramid's ``headroom`` (no
margin), so that model errors (inertia, joint friction, torque offsets, sensor) are corrected
by what the tactile sensor sees.

The integral's share g estimates the disturbance between the ratio the QP asks of its model
and the ratio the sensor measures. It is NOT projected onto the margin's pyramid: the
pyramid constrains the force the contact will feel, the model's force less g, so the
:class:`~qpfinger.control.qp.FrictionPyramid` shifts its facets by g (the contact's
``ratio_offset``) and a correction is no longer cut at the model's cone. Anti-windup: g is
kept within ``max_correction`` and within the pyramid of the friction estimate plus half the
section, at every new sample; it never winds up beyond, and it is never frozen there either.
The proportional part is projected with the feed-forward (P): an outward correction at a
clamped target (a vertex of the pyramid) keeps the vertex, a sideways one slides along a
facet instead of being cancelled. The integral advances only when a NEW tactile sample
arrives and is stored in {W}, so that a change of tangent basis does not scramble it.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from qpfinger.control.qp.base import Scope, Task
from qpfinger.control.qp.chain import ContactLike
from qpfinger.control.qp.contact_tick import ContactTick
from qpfinger.control.qp.friction_pyramid import (
    FrictionPyramid,
    effective_friction,
    project_correction,
    project_ratio,
)
from qpfinger.geometry import Vec3, VecLike, axpy, dot, vec
from qpfinger.jit import kernel
from qpfinger.types import FloatArray

_NO_VECTOR: Vec3 = (0.0, 0.0, 0.0)
_CLAMPED = {"ratio_clamped": True}
_MIN_NORMAL_COMPONENT = 0.2
"""A measured direction with n^T u_m below this (beyond ~78 deg from n) gives no usable ratio."""


@kernel
def direction_ratio(
    u: Vec3, m: Vec3, has_measured: bool, n: Vec3, o: Vec3, t: Vec3, dt: float, kp: float,
    ki: float, max_correction: float, integral: Vec3, mu_in: float, radius: float,
    cs: FloatArray, cap_in: float, cap_radius: float,
) -> tuple[float, float, bool, Vec3, float, float, float, float, float, float]:  # fmt: skip
    """The target ratio s* of :meth:`ForceDirectionTask.update_target` (see the module
    docstring): u the feasible target, m the measurement, (n, o, t) the contact basis,
    (mu_in, radius, cs) the pyramid's section.

    The integral's share g = ki int(e) estimates the disturbance between the ratio the QP
    asks of its model and the one the sensor measures (model errors: masses, joint friction,
    torque offsets); it is kept within max_correction and within the pyramid of radius
    cap_radius + radius / 2 (anti-windup; beyond cap_radius + radius no force would satisfy
    both pyramids) but NOT projected onto the pyramid: the pyramid constrains the force the
    contact will feel, the model's force less that disturbance
    (:class:`~qpfinger.control.qp.FrictionPyramid` shifts its facets by g).
    The proportional part is projected with the feed-forward onto the pyramid:
    s* = C(g + P(s_d + kp e)), P the projection onto the pyramid's section (mu_in, radius: the
    friction estimate less the margin), C the projection onto the pyramid of the friction
    estimate plus the headroom (cap_in, cap_radius: no margin), which caps what the
    disturbance may ask of the model's force (the pyramid's rows are capped alike).

    Returns:
        (s*_o, s*_t, was_clamped, new integral in {W}, e_o, e_t, correction_o, correction_t,
        g_o, g_t): the correction is s* - s_d, g the integral's share.
    """
    c_d = dot(u, n)
    s_d0, s_d1 = (dot(u, o) / c_d, dot(u, t) / c_d) if c_d > 1e-9 else (0.0, 0.0)
    e0 = e1 = 0.0
    candidate = integral
    if has_measured and (kp != 0.0 or ki != 0.0):
        c_m = dot(m, n)
        if c_m > _MIN_NORMAL_COMPONENT:
            e0 = s_d0 - dot(m, o) / c_m
            e1 = s_d1 - dot(m, t) / c_m
            if dt > 0.0 and ki != 0.0:
                # integral of the error, stored in {W}: T e dt
                candidate = axpy(e1 * dt, t, axpy(e0 * dt, o, integral))
    i0, i1 = dot(candidate, o), dot(candidate, t)
    g0, g1 = ki * i0, ki * i1
    size = math.hypot(g0, g1)
    if size > max_correction:  # anti-windup: the integral's share within max_correction
        k = max_correction / size
        g0, g1 = g0 * k, g1 * k
        i0, i1 = i0 * k, i1 * k
    # ... and within the pyramid of radius cap + radius / 2: the shifted pyramid then meets the
    # capped one in a section at least half its own, so the constraints always leave feasible
    # forces
    h0, h1, moved = project_ratio(g0, g1, cap_in + 0.5 * mu_in, cap_radius + 0.5 * radius, cs)
    if moved and ki != 0.0:
        g0, g1 = h0, h1
        i0, i1 = g0 / ki, g1 / ki
    # keep only the in-plane part, so the integral does not grow along n
    integral = (o[0] * i0 + t[0] * i1, o[1] * i0 + t[1] * i1, o[2] * i0 + t[2] * i1)
    p0, p1 = kp * e0, kp * e1
    size = math.hypot(p0, p1)
    if size > max_correction:
        k = max_correction / size
        p0, p1 = p0 * k, p1 * k
    r0, r1, clamped = project_correction(s_d0, s_d1, p0, p1, mu_in, radius, cs)
    r0, r1, capped = project_ratio(r0 + g0, r1 + g1, cap_in, cap_radius, cs)
    return r0, r1, clamped or capped, integral, e0, e1, r0 - s_d0, r1 - s_d1, g0, g1


@kernel
def direction_step(
    u: Vec3, m: Vec3, has_measured: bool, n: Vec3, o: Vec3, t: Vec3, dt: float, kp: float,
    ki: float, max_correction: float, integral: Vec3, mu: float, margin: float,
    headroom: float, cos_half: float, cs: FloatArray, ratio_out: FloatArray,
    offset_out: FloatArray,
) -> tuple[bool, Vec3, float, float, float, float]:  # fmt: skip
    """One tick of the PI (:func:`direction_ratio`) on the pyramid of friction ``mu``: its
    section mu' = max(mu - margin, 0) (apothem mu' cos_half, cos_half = cos(pi/N)) and its
    cap, the pyramid of mu + headroom without margin. Writes s* into ``ratio_out`` and the
    integral's share g into ``offset_out``.

    Returns:
        (was_clamped, new integral in {W}, e_o, e_t, correction_o, correction_t).
    """
    mu_eff = effective_friction(mu, margin)
    mu_cap = effective_friction(mu + headroom, 0.0)  # the estimate plus the headroom, no margin
    r0, r1, clamped, integral, e0, e1, c0, c1, g0, g1 = direction_ratio(
        u, m, has_measured, n, o, t, dt, kp, ki, max_correction, integral, mu_eff * cos_half,
        mu_eff, cs, mu_cap * cos_half, mu_cap,
    )  # fmt: skip
    ratio_out[0] = r0
    ratio_out[1] = r1
    offset_out[0] = g0
    offset_out[1] = g1
    return clamped, integral, e0, e1, c0, c1


@kernel
def direction_rows(n: FloatArray, T: FloatArray, s: FloatArray, J: FloatArray) -> None:
    """J = T^T - s* n^T (2, 3) on the contact force (the right-hand side stays 0)."""
    for i in range(2):
        for k in range(3):
            J[i, k] = T[k, i] - s[i] * n[k]


class ForceDirectionTask(Task):
    """Tangential force along the target direction (residual ``T^T f - s* n^T f``).

    Args:
        contact: the contact.
        weight: weight [cost]/[N]^2.
        kp: proportional gain on the measured ratio error [-].
        ki: integral gain on the measured ratio error [1/s].
        max_correction: bound on the norm of each part of the correction, Kp e and
            Ki int(e) [-].
    """

    name: ClassVar[str] = "force_direction"
    scope: ClassVar[Scope] = "contact"

    def __init__(
        self,
        contact: ContactLike,
        weight: float,
        kp: float = 0.0,
        ki: float = 0.0,
        max_correction: float = 0.5,
    ) -> None:
        super().__init__(2, weight)
        self.contact = contact
        self.kp = float(kp)
        self.ki = float(ki)
        self.max_correction = float(max_correction)
        self.integral: Vec3 = (0.0, 0.0, 0.0)
        """The PI's integral of the ratio error, in {W} [s]."""
        self.last_error = (0.0, 0.0)
        self.last_correction = (0.0, 0.0)

    def variables(self) -> tuple[str, ...]:
        """The contact's force."""
        return (self.contact.force,)

    def advance(self, tick: ContactTick) -> dict[str, Any] | None:
        """The PI's tick: the contact's ``ratio`` s* (and ``ratio_offset``) from its feasible
        target, basis and pyramid and the tick's measurement; the integral advances on new
        samples only (``tick.sample_dt`` > 0)."""
        c = self.contact
        pyr = c.pyramid
        m = tick.measured
        n, o, t = c.basis
        clamped, self.integral, e0, e1, c0, c1 = direction_step(
            c.target, m if m is not None else _NO_VECTOR, m is not None, n, o, t,
            tick.sample_dt, self.kp, self.ki, self.max_correction, self.integral, c.friction,
            pyr.margin, pyr.headroom, pyr.cos_half, pyr.facet_table, c.ratio, c.ratio_offset,
        )  # fmt: skip
        self.last_error = (e0, e1)
        self.last_correction = (c0, c1)
        return _CLAMPED if clamped else None

    def reset(self) -> None:
        """Forget the integral (new episode or new contact)."""
        self.integral = (0.0, 0.0, 0.0)
        self.last_error = (0.0, 0.0)
        self.last_correction = (0.0, 0.0)

    def update_target(
        self, target: VecLike, measured: VecLike | None, dt: float, pyramid: FrictionPyramid
    ) -> bool:
        """Compute the contact's ``ratio`` s* from the feasible target and the measurement.

        The contact's ``normal``, ``tangents`` and ``friction`` must be set (at every tick
        the contact's update runs the same PI through :meth:`advance`; this method takes the
        target given, for tests and inspection).

        Args:
            target: unit feasible target direction in {W} (inside the cone).
            measured: unit measured direction in {W}, or None when there is none.
            dt: time since the previous tactile sample [s]; 0 when no new sample arrived
                (the integral then does not advance).
            pyramid: the contact's friction pyramid.

        Returns:
            True when s* had to be clamped into the pyramid.
        """
        c = self.contact
        T = c.tangents
        n, o, t = vec(c.normal), vec(T[:, 0]), vec(T[:, 1])
        clamped, self.integral, e0, e1, c0, c1 = direction_step(
            vec(target), vec(measured) if measured is not None else _NO_VECTOR,
            measured is not None, n, o, t, float(dt), self.kp, self.ki, self.max_correction,
            self.integral, float(c.friction), pyramid.margin, pyramid.headroom,
            pyramid.cos_half, pyramid.facet_table, c.ratio, c.ratio_offset,
        )  # fmt: skip
        self.last_error = (e0, e1)
        self.last_correction = (c0, c1)
        return bool(clamped)

    def compute(self) -> None:
        """Write ``T^T - s* n^T``; the right-hand side stays 0."""
        c = self.contact
        direction_rows(c.normal, c.tangents, c.ratio, self.out[0])
