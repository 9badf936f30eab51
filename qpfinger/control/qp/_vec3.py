"""3-vector helpers on plain Python floats (tuples), for the controller's per-tick geometry.

For 3 components, plain float arithmetic is several times cheaper than numpy calls, which
matters in a 100 us control tick. Internal module: the public API takes and returns arrays or
tuples, as documented on each function that uses these.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from qpfinger.types import FloatArray

Vec3 = tuple[float, float, float]
VecLike = Sequence[float] | FloatArray
"""Anything indexable with three floats: a tuple, a list or a (3,) array."""


def vec(v: VecLike) -> Vec3:
    """The first three entries of ``v`` as a tuple of floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


def dot(a: Vec3, b: Vec3) -> float:
    """a . b"""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec3, b: Vec3) -> Vec3:
    """a x b"""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def axpy(alpha: float, x: Vec3, y: Vec3) -> Vec3:
    """alpha x + y"""
    return (alpha * x[0] + y[0], alpha * x[1] + y[1], alpha * x[2] + y[2])


def scale(alpha: float, x: Vec3) -> Vec3:
    """alpha x"""
    return (alpha * x[0], alpha * x[1], alpha * x[2])


def norm(a: Vec3) -> float:
    """|a|"""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def unit_or_none(a: Vec3, eps: float = 1e-12) -> Vec3 | None:
    """a/|a| for a finite vector longer than ``eps``, else None."""
    n = norm(a)
    if not (math.isfinite(n) and n > eps):
        return None
    inv = 1.0 / n
    return (a[0] * inv, a[1] * inv, a[2] * inv)


def reject(a: Vec3, n: Vec3) -> Vec3:
    """a - (a . n) n: the part of ``a`` perpendicular to the unit vector ``n``."""
    return axpy(-dot(a, n), n, a)


def perpendicular(n: Vec3) -> Vec3:
    """A unit vector perpendicular to the unit vector ``n``."""
    helper = (1.0, 0.0, 0.0) if abs(n[0]) < 0.9 else (0.0, 1.0, 0.0)
    p = reject(helper, n)
    inv = 1.0 / norm(p)
    return (p[0] * inv, p[1] * inv, p[2] * inv)


def rotation_error(measured: Vec3, target: Vec3) -> tuple[float, Vec3]:
    """(theta, r): axis-angle of the rotation taking unit ``measured`` onto unit ``target``.

    Same convention as :func:`qpfinger.geometry.rotation_between`: theta = atan2(|u x u_d|,
    u . u_d) in [0, pi], r = (u x u_d)/|u x u_d|; parallel and anti-parallel vectors give an
    axis perpendicular to ``measured`` (theta 0 or pi), never NaN.
    """
    w = cross(measured, target)
    s = norm(w)
    c = max(-1.0, min(1.0, dot(measured, target)))
    if s < 1e-12:
        return (0.0 if c > 0.0 else math.pi), perpendicular(measured)
    inv = 1.0 / s
    return math.atan2(s, c), (w[0] * inv, w[1] * inv, w[2] * inv)
