"""Linearised friction cone: a pyramid with N facets around the contact normal, with a margin.

The Coulomb cone of the force on the object, ``||T^T lam|| <= mu n^T lam``, is replaced by
its INNER linearisation (as TSID's ``ContactPoint`` does): the regular N-gon inscribed in the
circle of radius ``mu' = max(mu - margin, 0)``, i.e. N facets

    t_k^T lam <= mu_in n^T lam,   t_k = cos(phi_k) o + sin(phi_k) t,
    phi_k = (2k + 1) pi / N,      mu_in = mu' cos(pi / N),      k = 0..N-1.

The vertices of the pyramid lie at phi = 2 k pi / N, on the cone of half-angle atan(mu'):
one of them along ``o``. The controller aligns ``o`` with the tangential part of the target
direction, so the closest feasible direction on the boundary of the (margin-reduced)
circular cone is exactly a vertex of the pyramid, hence feasible for the QP, and the whole
pyramid stays inside the circular cone of mu': the linearisation is always conservative.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp.base import Constraint, Kind, Scope
from qpfinger.control.qp.chain import ContactLike
from qpfinger.exceptions import ConfigError
from qpfinger.geometry import Vec3, VecLike, closest_in_cone, vec
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def clamp_ratio(s0: float, s1: float, mu_in: float, cs: FloatArray) -> tuple[float, float, bool]:
    """Radial rescale of the ratio s into the section ``max_k c_k^T s <= mu_in`` of the
    pyramid (``cs`` (N, 2) the facet normals c_k in (o, t)): (s0', s1', was_clamped)."""
    worst = cs[0, 0] * s0 + cs[0, 1] * s1
    for k in range(1, cs.shape[0]):
        rate = cs[k, 0] * s0 + cs[k, 1] * s1
        if rate > worst:
            worst = rate
    if worst <= mu_in + 1e-12 * (1.0 + mu_in):  # on the boundary counts as inside
        return s0, s1, False
    if mu_in <= 0.0 or worst <= 0.0:
        return 0.0, 0.0, True
    k = mu_in / worst
    return s0 * k, s1 * k, True


@kernel
def vertex(radius: float, k: int, facets: int) -> tuple[float, float]:
    """Vertex k of the section: radius (cos 2k pi/N, sin 2k pi/N) (vertex 0 along o)."""
    phi = 2.0 * k * math.pi / facets
    return radius * math.cos(phi), radius * math.sin(phi)


@kernel
def project_ratio(
    s0: float, s1: float, mu_in: float, radius: float, cs: FloatArray
) -> tuple[float, float, bool]:
    """The point of the section (the regular N-gon with vertices radius (cos 2k pi/N,
    sin 2k pi/N)) closest to s: (p0, p1, was_outside)."""
    worst = cs[0, 0] * s0 + cs[0, 1] * s1
    for k in range(1, cs.shape[0]):
        rate = cs[k, 0] * s0 + cs[k, 1] * s1
        if rate > worst:
            worst = rate
    if worst <= mu_in + 1e-12 * (1.0 + mu_in):
        return s0, s1, False
    facets = cs.shape[0]
    best0 = best1 = 0.0
    best_d = math.inf
    for k in range(facets):
        a0, a1 = vertex(radius, k, facets)
        b0, b1 = vertex(radius, (k + 1) % facets, facets)
        d0, d1 = b0 - a0, b1 - a1
        dd = d0 * d0 + d1 * d1
        u = ((s0 - a0) * d0 + (s1 - a1) * d1) / dd if dd > 0.0 else 0.0
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        p0, p1 = a0 + u * d0, a1 + u * d1
        dist = (s0 - p0) * (s0 - p0) + (s1 - p1) * (s1 - p1)
        if dist < best_d:
            best0, best1, best_d = p0, p1, dist
    return best0, best1, True


@kernel
def project_correction(
    b0: float, b1: float, c0: float, c1: float, mu_in: float, radius: float, cs: FloatArray
) -> tuple[float, float, bool]:
    """``base + correction`` projected onto the section, ``base`` first rescaled inside:
    (r0, r1, was_clamped)."""
    b0, b1, base_clamped = clamp_ratio(b0, b1, mu_in, cs)
    r0, r1, outside = project_ratio(b0 + c0, b1 + c1, mu_in, radius, cs)
    return r0, r1, base_clamped or outside


@kernel
def effective_friction(mu: float, margin: float) -> float:
    """mu' = max(mu - margin, 0): the circular cone the pyramid is inscribed in [-]."""
    return max(mu - margin, 0.0)


@kernel
def inner_coefficient(mu: float, margin: float, cos_half: float) -> float:
    """mu_in = mu' cos(pi/N), the apothem of the pyramid's section [-] (``cos_half`` =
    cos(pi/N))."""
    return effective_friction(mu, margin) * cos_half


@kernel
def pyramid_rows(
    n: FloatArray, T: FloatArray, mu: float, margin: float, headroom: float, cos_half: float,
    cs: FloatArray, offset: FloatArray, J: FloatArray,
) -> None:  # fmt: skip
    """Rows c_k o^T + s_k t^T - mu_k n^T (N, 3) on the contact force (the right-hand side is
    0), mu_k = min(mu_in + (c_k, s_k) . g, (mu + headroom) cos_half); (c_k, s_k) = ``cs[k]``
    the facet normals in (o, t), T = [o, t], mu_in = :func:`inner_coefficient` (mu, margin,
    cos_half), g = ``offset`` the ratio the model's force is shifted by (the estimated
    disturbance): the facets hold the ratio of the force less g, and the MODEL's force never
    beyond the pyramid of mu + headroom (no margin)."""
    mu_in = inner_coefficient(mu, margin, cos_half)
    cap = inner_coefficient(mu + headroom, 0.0, cos_half)
    g0, g1 = offset[0], offset[1]
    for f in range(cs.shape[0]):
        c, sn = cs[f, 0], cs[f, 1]
        mu_f = mu_in + c * g0 + sn * g1
        if mu_f > cap:  # the model's force never beyond the estimate plus the headroom
            mu_f = cap
        for k in range(3):
            J[f, k] = (c * T[k, 0] + sn * T[k, 1]) - mu_f * n[k]


class FrictionPyramid(Constraint):
    """Friction pyramid of the contact force: ``facets`` rows ``(t_k - mu_k n)^T f <= 0``,
    mu_k = min(mu_in + c_k . g, (mu + headroom) cos(pi/N)) with g the contact's
    ``ratio_offset`` (the estimated disturbance between the model's force and the measured one,
    zero without feedback): the pyramid holds the force the contact will feel, ``f`` less that
    disturbance, and the model's force never leaves the pyramid of the friction estimate plus
    the headroom (what the disturbance may use beyond the margin).

    The headroom is the authority the tactile feedback has over the model: with link masses,
    joint friction and torque offsets off by what the scenario schema allows, the force the
    model must be asked for to get a measured ratio inside the cone lies outside the model's
    cone by up to ~0.3 (sweep ``random``: with no headroom 14 of 200 episodes ended with the
    direction PI stuck at that cap). It is bounded, not infinite, because the disturbance
    estimate also carries the errors of the estimated contact normal (a few degrees on flat
    faces), which the shifted facets cannot see.

    Also the reusable geometric object behind the target clamping
    (:meth:`closest_feasible_direction`) and the direction-ratio clamp (:meth:`clamp_ratio`).

    Args:
        contact: the contact (None: the geometry alone, e.g. for analysis).
        facets: number N of facets (>= 3) [-].
        margin: subtracted from the friction coefficient the controller is told:
            mu' = max(mu - margin, 0) [-].
        headroom: how far beyond the friction estimate the MODEL's force may go to follow
            the measured disturbance g (its ratio, >= 0) [-]; 0: never beyond the estimate.
    """

    name: ClassVar[str] = "friction_pyramid"
    kind: ClassVar[Kind] = "inequality"
    scope: ClassVar[Scope] = "contact"

    def __init__(
        self, contact: ContactLike | None, facets: int = 4, margin: float = 0.1,
        headroom: float = 0.0,
    ) -> None:  # fmt: skip
        if int(facets) != facets or facets < 3:
            raise ConfigError(f"friction_pyramid.facets must be an integer >= 3, got {facets!r}")
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ConfigError(f"friction_pyramid.margin must be finite and >= 0, got {margin!r}")
        if not (math.isfinite(headroom) and headroom >= 0.0):
            raise ConfigError(
                f"friction_pyramid.headroom must be finite and >= 0, got {headroom!r}"
            )
        self.headroom = float(headroom)
        super().__init__(int(facets))
        self.contact = contact
        self.facets = int(facets)
        self.margin = float(margin)
        phi = (2.0 * np.arange(self.facets) + 1.0) * math.pi / self.facets
        self._cs = np.vstack([np.cos(phi), np.sin(phi)])  # (2, N): facet normals in (o, t)
        self._csT = np.ascontiguousarray(self._cs.T)  # (N, 2)
        self._facets_2d = [(float(c), float(s)) for c, s in self._csT]
        self._cos_half = math.cos(math.pi / self.facets)

    @property
    def facet_table(self) -> FloatArray:
        """(N, 2) facet normals c_k in (o, t) (the kernels' ``cs``)."""
        return self._csT

    def variables(self) -> tuple[str, ...]:
        """The contact's force."""
        assert self.contact is not None, "a pyramid without a contact has no rows"
        return (self.contact.force,)

    def effective_friction(self, mu: float) -> float:
        """mu' = max(mu - margin, 0): the circular cone the pyramid is inscribed in [-]."""
        return effective_friction(float(mu), self.margin)

    def inner_coefficient(self, mu: float) -> float:
        """mu_in = mu' cos(pi/N): the apothem of the pyramid [-]."""
        return inner_coefficient(float(mu), self.margin, self._cos_half)

    @property
    def cos_half(self) -> float:
        """cos(pi/N) [-]."""
        return self._cos_half

    def facet_normals(self, tangents: FloatArray) -> FloatArray:
        """(N, 3) unit tangential facet directions t_k in {W} for the basis T = [o, t]."""
        return (tangents @ self._cs).T

    def compute(self) -> None:
        """Write ``t_k^T - mu_in n^T``; the right-hand side stays 0."""
        c = self.contact
        assert c is not None
        pyramid_rows(c.normal, c.tangents, c.friction, self.margin, self.headroom,
                     self._cos_half, self._csT, c.ratio_offset, self.out[0])  # fmt: skip

    def margin_to_boundary(
        self, lam: FloatArray, normal: FloatArray, tangents: FloatArray, mu: float
    ) -> float:
        """min_k (mu_in n^T lam - t_k^T lam) [N]: >= 0 inside the pyramid."""
        rows = self.facet_normals(tangents) @ lam
        return float(self.inner_coefficient(mu) * (normal @ lam) - rows.max())

    def clamp_ratio(
        self, ratio: tuple[float, float] | FloatArray, mu: float
    ) -> tuple[tuple[float, float], bool]:
        """Scale a tangential ratio s (in (o, t)) back inside the pyramid.

        A force ``n + T s`` satisfies the facets iff ``max_k c_k^T s <= mu_in``, with c_k the
        facet normals in (o, t); when it does not, ``s`` is scaled by
        ``mu_in / max_k c_k^T s`` (direction kept, on the boundary).

        Returns:
            (s_clamped as a tuple, was_clamped).
        """
        s0, s1, clamped = clamp_ratio(
            float(ratio[0]), float(ratio[1]), self.inner_coefficient(mu), self._csT
        )
        return (s0, s1), clamped

    def project_ratio(
        self, ratio: tuple[float, float] | FloatArray, mu: float
    ) -> tuple[tuple[float, float], bool]:
        """The point of the pyramid's section (the regular N-gon of the ratios s with
        ``max_k c_k^T s <= mu_in``) closest to ``ratio``: ``ratio`` itself when inside.

        Unlike :meth:`clamp_ratio` (a radial rescale), this slides a ratio that is out
        sideways along the facet: the closest feasible force to the one asked for.

        Returns:
            (s_projected as a tuple, was_outside).
        """
        p0, p1, outside = project_ratio(
            float(ratio[0]), float(ratio[1]), self.inner_coefficient(mu),
            self.effective_friction(mu), self._csT,
        )  # fmt: skip
        return (p0, p1), outside

    def _vertices(self, mu: float) -> list[tuple[float, float]]:
        """Vertices of the section, mu' (cos 2k pi/N, sin 2k pi/N) (the first along o)."""
        r = self.effective_friction(mu)
        return [vertex(r, k, self.facets) for k in range(self.facets)]

    def project_correction(
        self,
        base: tuple[float, float],
        correction: tuple[float, float],
        mu: float,
    ) -> tuple[tuple[float, float], bool]:
        """``base + correction`` projected onto the pyramid's section (``base`` first
        rescaled inside if it is not): an outward correction at a vertex keeps the vertex,
        a sideways one slides along the facet.

        Returns:
            (ratio, was_clamped).
        """
        r0, r1, clamped = project_correction(
            float(base[0]), float(base[1]), float(correction[0]), float(correction[1]),
            self.inner_coefficient(mu), self.effective_friction(mu), self._csT,
        )  # fmt: skip
        return (r0, r1), clamped

    def clamp_correction(
        self,
        base: tuple[float, float],
        correction: tuple[float, float],
        mu: float,
    ) -> tuple[tuple[float, float], bool]:
        """``base + a correction`` with the largest a in [0, 1] that stays in the pyramid.

        ``base`` (a feasible ratio, e.g. the feed-forward of a clamped target, which sits on
        a vertex) is kept and only the correction is shortened, so that a correction that
        points out of the cone does not drag the force off the closest feasible direction
        (a radial rescale would). A ``base`` outside the pyramid is rescaled first.

        Returns:
            (ratio, was_clamped) with was_clamped True when the correction was shortened.
        """
        (b0, b1), base_clamped = self.clamp_ratio(base, mu)
        c0, c1 = float(correction[0]), float(correction[1])
        mu_in = self.inner_coefficient(mu)
        alpha = 1.0
        for fc, fs in self._facets_2d:
            rate = fc * c0 + fs * c1
            if rate > 0.0:
                room = mu_in - (fc * b0 + fs * b1)
                alpha = min(alpha, max(room, 0.0) / rate)
        return (b0 + alpha * c0, b1 + alpha * c1), base_clamped or alpha < 1.0

    def closest_feasible_direction(
        self,
        direction: VecLike,
        normal: VecLike,
        mu: float,
        fallback: VecLike,
    ) -> tuple[Vec3, bool]:
        """Closest unit direction to ``direction`` inside the cone of half-angle atan(mu').

        A direction at angle alpha from ``normal`` is kept when alpha <= alpha_max =
        atan(mu'); otherwise it is replaced by the boundary direction in the same plane,
        ``cos(alpha_max) n + sin(alpha_max) w / |w|`` with ``w`` its tangential part (for a
        direction along -n, where that plane is undefined, ``fallback`` gives the tangent);
        :func:`qpfinger.geometry.closest_in_cone`. That boundary direction is a vertex of the
        pyramid once ``o`` is aligned with ``w``.

        Args:
            direction: unit target direction in {W} (3 floats).
            normal: unit contact normal in {W}.
            mu: friction coefficient the controller is told [-].
            fallback: unit tangent used when ``direction`` has no tangential part.

        Returns:
            (feasible unit direction as a tuple, was_clamped).
        """
        return closest_in_cone(
            vec(direction), vec(normal), self.effective_friction(mu), vec(fallback)
        )
