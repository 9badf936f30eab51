"""Rotations: roll-pitch-yaw, skew, axis-angle, and the rotation between two vectors.

All functions take and return numpy float arrays; angles in radians.

The rotation between two vectors follows the paper's appendix (Rodrigues' formula)

    R_theta = I + s_theta S(w) + (1 - c_theta) S(w)^2,

with two corrections: the axis ``w = (f x f_d) / s_theta`` is a unit vector only when ``f`` and
``f_d`` are normalised first, so both are normalised; and the parallel (theta = 0),
anti-parallel (theta = pi) and zero-vector cases are handled explicitly instead of dividing by
``s_theta = 0``.
"""

from __future__ import annotations

import math

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FloatArray

_EPS = 1e-12


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b for 3-vectors (``np.cross`` costs about 10 us on arrays this small)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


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
    """A unit vector perpendicular to ``v`` (v need not be normalised; zero gives x)."""
    a = np.asarray(v, dtype=float)
    n = float(norm3(a))
    if n < _EPS:
        return np.array([1.0, 0.0, 0.0])
    a = a / n
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    p = cross3(a, helper)
    return p / norm3(p)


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
    na = float(norm3(fa))
    nb = float(norm3(fb))
    if nb < eps:
        raise InputError(
            f"the desired direction f_d must be a non-zero vector (|f_d| >= {eps}), "
            f"got {fb.tolist()}"
        )
    if na < eps:
        return np.eye(3), 0.0, np.array([0.0, 0.0, 1.0])
    u = fa / na
    ud = fb / nb
    c = max(-1.0, min(1.0, float(u @ ud)))
    w = cross3(u, ud)
    s = float(norm3(w))
    theta = math.atan2(s, c)
    if s < 1e-12:
        r = any_perpendicular(u)
        if c > 0.0:
            return np.eye(3), 0.0, r
        return axis_angle_to_matrix(r, math.pi), math.pi, r
    r = w - float(w @ u) * u
    r = r / norm3(r)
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

    ``o`` is the projection of ``hint`` (default: a fixed perpendicular) on the plane normal to n.
    A hint (nearly) parallel to n gives a fixed perpendicular instead. The projection is done
    twice (Gram-Schmidt re-orthogonalisation): once loses orthogonality by cancellation when the
    hint is close to n.
    """
    nz = unit(n, "normal")
    h = any_perpendicular(nz) if hint is None else np.asarray(hint, dtype=float)
    o = h - (h @ nz) * nz
    if not norm3(o) > 1e-9 * max(1.0, norm3(h)):
        o = any_perpendicular(nz)
    o = o / norm3(o)
    o = o - (o @ nz) * nz
    o = o / norm3(o)
    t = cross3(nz, o)
    return np.column_stack([o, t, nz])
