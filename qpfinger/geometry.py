"""Rotations: roll-pitch-yaw, skew, axis-angle, the rotation between two vectors, a contact
frame from its normal, and the closest direction in a cone.

The public functions take and return numpy float arrays; angles in radians. The formulas that
the per-tick code needs (the rotation between two directions, a perpendicular, a contact frame,
the closest direction in a friction cone, and the 3-vector arithmetic under them) are compiled
kernels on 3-tuples of floats (``Vec3``), which the compiled kernels of the controllers and the
estimator call directly; the array functions are thin wrappers over the same kernels, so that
every caller uses ONE implementation of each formula.

The rotation between two vectors follows the paper's appendix (Rodrigues' formula)

    R_theta = I + s_theta S(w) + (1 - c_theta) S(w)^2,

with two corrections: the axis ``w = (f x f_d) / s_theta`` is a unit vector only when ``f`` and
``f_d`` are normalised first, so both are normalised; and the parallel (theta = 0),
anti-parallel (theta = pi) and zero-vector cases are handled explicitly instead of dividing by
``s_theta = 0``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray

_EPS = 1e-12

Vec3 = tuple[float, float, float]
"""A 3-vector as a tuple of floats: what the compiled kernels take and return."""
VecLike = Sequence[float] | FloatArray
"""Anything indexable with three floats: a tuple, a list or a (3,) array."""


def vec(v: VecLike) -> Vec3:
    """The first three entries of ``v`` as a tuple of floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


# -- compiled 3-vector kernels ----------------------------------------------------------------
@kernel
def dot(a: Vec3, b: Vec3) -> float:
    """a . b"""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def cross(a: Vec3, b: Vec3) -> Vec3:
    """a x b"""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@kernel
def axpy(alpha: float, x: Vec3, y: Vec3) -> Vec3:
    """alpha x + y"""
    return (alpha * x[0] + y[0], alpha * x[1] + y[1], alpha * x[2] + y[2])


@kernel
def scale(alpha: float, x: Vec3) -> Vec3:
    """alpha x"""
    return (alpha * x[0], alpha * x[1], alpha * x[2])


@kernel
def norm(a: Vec3) -> float:
    """|a|"""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@kernel
def reject(a: Vec3, n: Vec3) -> Vec3:
    """a - (a . n) n: the part of ``a`` perpendicular to the unit vector ``n``."""
    return axpy(-dot(a, n), n, a)


@kernel
def perpendicular(n: Vec3) -> Vec3:
    """A unit vector perpendicular to the unit vector ``n``: the x axis (the y axis when n is
    within about 26 deg of x) made orthogonal to n."""
    helper = (1.0, 0.0, 0.0) if abs(n[0]) < 0.9 else (0.0, 1.0, 0.0)
    p = reject(helper, n)
    m = norm(p)
    return (p[0] / m, p[1] / m, p[2] / m)


@kernel
def tangent_basis(n: Vec3, hint: Vec3) -> tuple[Vec3, Vec3]:
    """(o, t) completing the unit normal ``n`` into a right-handed frame (o, t, n).

    o = the part of ``hint`` perpendicular to n, normalised (Gram-Schmidt done twice: once
    loses orthogonality by cancellation when the hint is close to n); when that part is
    shorter than 1e-9 max(1, |hint|) (or not finite), o = :func:`perpendicular` (n). t = n x o.
    """
    o = reject(hint, n)
    m = norm(o)
    h = norm(hint)
    if not m > 1e-9 * (h if h > 1.0 else 1.0):  # NaN fails the comparison
        o = perpendicular(n)
    else:
        o = (o[0] / m, o[1] / m, o[2] / m)
        o = reject(o, n)
        m = norm(o)
        o = (o[0] / m, o[1] / m, o[2] / m)
    return o, cross(n, o)


@kernel
def angle_axis_between(f: Vec3, f_d: Vec3, eps: float) -> tuple[int, float, float, float, Vec3]:
    """Angle and axis of the rotation taking the direction of ``f`` onto that of ``f_d``.

    With u = f/|f| and u_d = f_d/|f_d|: c = u . u_d (clamped to [-1, 1]), w = u x u_d,
    s = |w|, theta = atan2(s, c) in [0, pi] and r = w/s, re-orthogonalised against u (near
    theta = pi the cross product is tiny and its rounding, relative to s, would tilt r out of
    the plane normal to u). Parallel and anti-parallel directions (s < 1e-12) take the axis
    :func:`perpendicular` (u); a zero ``f`` (|f| < eps) gives theta = 0 about z.

    Returns:
        (status, theta, c, s, r): status 0 done, 1 ``f`` is zero, 2 ``f_d`` is zero (|f_d| <
        eps; both give theta 0 about z); c = cos(theta) and s = |u x u_d| = sin(theta).
    """
    na = norm(f)
    nb = norm(f_d)
    if nb < eps:
        return 2, 0.0, 1.0, 0.0, (0.0, 0.0, 1.0)
    if na < eps:
        return 1, 0.0, 1.0, 0.0, (0.0, 0.0, 1.0)
    u = (f[0] / na, f[1] / na, f[2] / na)
    ud = (f_d[0] / nb, f_d[1] / nb, f_d[2] / nb)
    c = max(-1.0, min(1.0, dot(u, ud)))
    w = cross(u, ud)
    s = norm(w)
    theta = math.atan2(s, c)
    if s < 1e-12:
        return 0, (0.0 if c > 0.0 else math.pi), c, s, perpendicular(u)
    r = axpy(-dot(w, u), u, w)
    m = norm(r)
    return 0, theta, c, s, (r[0] / m, r[1] / m, r[2] / m)


@kernel
def closest_in_cone(u: Vec3, n: Vec3, mu: float, fallback: Vec3) -> tuple[Vec3, bool]:
    """Closest unit direction to the unit ``u`` in the cone of half-angle atan(mu) about the
    unit ``n``: (direction, was_clamped).

    A direction at angle alpha from n is kept when tan(alpha) <= mu, i.e. |u - (u.n) n| <=
    mu (u.n); otherwise it becomes the boundary direction in the same plane,
    cos(alpha_max) n + sin(alpha_max) w/|w| with alpha_max = atan(mu) and w the tangential
    part of u (``fallback``, a unit tangent, when u has none: u along -n).
    """
    c = dot(u, n)
    w = axpy(-c, n, u)
    s = norm(w)
    if s <= mu * c:
        return u, False
    alpha_max = math.atan(mu)
    tangent = (w[0] / s, w[1] / s, w[2] / s) if s > 1e-9 else fallback
    return axpy(math.sin(alpha_max), tangent, scale(math.cos(alpha_max), n)), True


def norm3(a: FloatArray) -> float:
    """Euclidean norm of a 3-vector (faster than ``np.linalg.norm`` on small arrays)."""
    return math.sqrt(
        float(a[0]) * float(a[0]) + float(a[1]) * float(a[1]) + float(a[2]) * float(a[2])
    )


def skew(w: FloatArray) -> FloatArray:
    """Return S(w), the 3x3 matrix with S(w) x = w x x."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rotation R = Rz(yaw) Ry(pitch) Rx(roll) (URDF's fixed-axis roll-pitch-yaw)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(R: FloatArray) -> FloatArray:
    """Inverse of :func:`rpy_to_matrix`: (roll, pitch, yaw), pitch in [-pi/2, pi/2]."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def axis_angle_to_matrix(axis: FloatArray, angle: float) -> FloatArray:
    """Rodrigues: R = I + sin(a) S(r) + (1 - cos(a)) S(r)^2 for the unit axis r = axis/|axis|.

    A zero axis gives the identity.
    """
    a = np.asarray(axis, dtype=float)
    n = float(norm3(a))
    if n < _EPS or abs(angle) < _EPS:
        return np.eye(3)
    S = skew(a / n)
    return np.eye(3) + math.sin(angle) * S + (1.0 - math.cos(angle)) * (S @ S)


def matrix_to_axis_angle(R: FloatArray) -> tuple[FloatArray, float]:
    """Axis-angle of a rotation matrix: (unit axis r, angle theta in [0, pi]).

    With w = vee(R - R^T) = 2 sin(theta) r and c = (tr R - 1)/2 = cos(theta), the angle is
    theta = atan2(|w|/2, c), accurate over the whole range (acos loses half the digits near 0
    and pi). For theta = 0 the axis is arbitrary and (0, 0, 1) is returned. Near theta = pi,
    where w ~ 0, the axis is taken from the symmetric part, sym(R) = c I + (1 - c) r r^T, and
    its sign from w (both r and -r are the same rotation only at exactly theta = pi).
    """
    Rm = np.asarray(R, dtype=float)
    w = np.array([Rm[2, 1] - Rm[1, 2], Rm[0, 2] - Rm[2, 0], Rm[1, 0] - Rm[0, 1]])
    s = 0.5 * float(norm3(w))
    c = max(-1.0, min(1.0, 0.5 * (float(np.trace(Rm)) - 1.0)))
    theta = math.atan2(s, c)
    if c > 0.0 and s < 1e-15:
        return np.array([0.0, 0.0, 1.0]), 0.0
    if c < 0.0 and s < 1e-4:
        B = (0.5 * (Rm + Rm.T) - c * np.eye(3)) / (1.0 - c)  # = r r^T
        k = int(np.argmax(np.diag(B)))
        r = B[:, k] / math.sqrt(max(B[k, k], _EPS))
        r = r / norm3(r)
        if float(r @ w) < 0.0:
            r = -r
        return r, theta
    return w / (2.0 * s), theta


def any_perpendicular(v: FloatArray) -> FloatArray:
    """A unit vector perpendicular to ``v`` (v need not be normalised; zero gives x); see
    :func:`perpendicular`."""
    a = np.asarray(v, dtype=float)
    n = float(norm3(a))
    if n < _EPS:
        return np.array([1.0, 0.0, 0.0])
    return np.array(perpendicular((float(a[0]) / n, float(a[1]) / n, float(a[2]) / n)))


def rotation_between(
    f: FloatArray, f_d: FloatArray, eps: float = 1e-9
) -> tuple[FloatArray, float, FloatArray]:
    """Rotation that maps the direction of ``f`` onto the direction of ``f_d`` (paper, appendix).

    With u = f/|f| and u_d = f_d/|f_d|: c_theta = u . u_d, s_theta = |u x u_d|,
    theta = atan2(s_theta, c_theta) in [0, pi], r = (u x u_d)/s_theta, and
    R = I + s_theta S(r) + (1 - c_theta) S(r)^2, so that R u = u_d.

    The axis is re-orthogonalised against u: near theta = pi the cross product is tiny and its
    rounding error, relative to s_theta, would otherwise tilt r out of the plane normal to u
    and spoil R u = u_d.

    Special cases (never NaN):
        * |f| < eps: the measured force has no direction: (I, 0, z axis).
        * parallel: (I, 0, any axis perpendicular to u).
        * anti-parallel: theta = pi about any axis perpendicular to u.

    Args:
        f: the (measured) vector, any length; zero is allowed.
        f_d: the desired direction, any non-zero length.
        eps: norms below this count as zero.

    Returns:
        (R, theta, r) with R orthonormal, det R = 1, r a unit vector.

    Raises:
        InputError: ``f`` or ``f_d`` is not a finite 3-vector, or ``f_d`` is zero (a desired
            direction must be defined).
    """
    fa = np.asarray(f, dtype=float)
    fb = np.asarray(f_d, dtype=float)
    if fa.shape != (3,) or fb.shape != (3,):
        raise InputError(f"f and f_d must be 3-vectors, got shapes {fa.shape} and {fb.shape}")
    if not (np.all(np.isfinite(fa)) and np.all(np.isfinite(fb))):
        raise InputError(f"f and f_d must be finite, got f={fa.tolist()} and f_d={fb.tolist()}")
    status, theta, c, s, r3 = angle_axis_between(vec(fa), vec(fb), eps)
    if status == 2:
        raise InputError(
            f"the desired direction f_d must be a non-zero vector (|f_d| >= {eps}), "
            f"got {fb.tolist()}"
        )
    r = np.array(r3)
    if status == 1 or theta == 0.0:
        return np.eye(3), 0.0, r
    if s < 1e-12:  # anti-parallel
        return axis_angle_to_matrix(r, math.pi), math.pi, r
    S = skew(r)
    R = np.eye(3) + s * S + (1.0 - c) * (S @ S)
    return R, theta, r


def angle_between(a: FloatArray, b: FloatArray) -> float:
    """Angle in [0, pi] between two 3-vectors; NaN when either is (near) zero or non-finite.

    Norms and cross product on plain floats (the closed loop logs four angles per tick, and
    numpy's per-call cost would dominate), the dot product by numpy.
    """
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else (float(x) for x in a)
    b0, b1, b2 = b.tolist() if isinstance(b, np.ndarray) else (float(x) for x in b)
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if not (math.isfinite(na) and math.isfinite(nb)) or na < 1e-12 or nb < 1e-12:
        return math.nan
    c0 = a1 * b2 - a2 * b1
    c1 = a2 * b0 - a0 * b2
    c2 = a0 * b1 - a1 * b0
    return math.atan2(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2), float(np.dot(a, b)))


def unit(v: FloatArray, name: str = "vector") -> FloatArray:
    """Return v/|v|; raise InputError for a zero or non-finite vector."""
    a = np.asarray(v, dtype=float)
    n = float(norm3(a))
    if not math.isfinite(n) or n < _EPS:
        raise InputError(f"{name} must be a finite non-zero vector, got {a.tolist()}")
    return a / n


def frame_from_normal(n: FloatArray, hint: FloatArray | None = None) -> FloatArray:
    """Right-handed rotation with columns (o, t, n): z axis along ``n``.

    ``o`` is the projection of ``hint`` (default: :func:`perpendicular` of n) on the plane
    normal to n; see :func:`tangent_basis`.
    """
    nz = unit(n, "normal")
    n3 = vec(nz)
    h = perpendicular(n3) if hint is None else vec(np.asarray(hint, dtype=float))
    o, t = tangent_basis(n3, h)
    return np.column_stack([o, t, n3])


def closest_direction_in_cone(
    direction: FloatArray, normal: FloatArray, mu: float
) -> tuple[FloatArray, bool]:
    """The direction if it lies in the cone of half-angle atan(mu) about ``normal``; else the
    closest direction on the cone's boundary, in the plane of the normal and the direction
    (see :func:`closest_in_cone`; a direction along -normal takes :func:`perpendicular`).

    Returns:
        (unit direction, inside) with ``inside`` True when the direction was kept.

    Raises:
        InputError: a zero or non-finite direction or normal, or a negative ``mu``.
    """
    if not mu >= 0.0:
        raise InputError(f"the cone's friction coefficient must be >= 0, got {mu}")
    n = vec(unit(normal, "normal"))
    d = vec(unit(direction, "direction"))
    out, clamped = closest_in_cone(d, n, float(mu), perpendicular(n))
    return np.array(out), not clamped
