"""3-vector helpers on tuples of floats, compiled: the controller's per-tick geometry.

They are called from the compiled kernels of the target clamping, the direction PI and the
direction phase's geometry (:mod:`~qpfinger.control.qp.friction_pyramid`,
:mod:`~qpfinger.control.qp.force_direction_task`, :mod:`~qpfinger.control.qp.qp_controller`).
Internal module: the public API takes and returns arrays or tuples, as documented on each
function that uses these.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from qpfinger.jit import kernel
from qpfinger.types import FloatArray

Vec3 = tuple[float, float, float]
VecLike = Sequence[float] | FloatArray
"""Anything indexable with three floats: a tuple, a list or a (3,) array."""


def vec(v: VecLike) -> Vec3:
    """The first three entries of ``v`` as a tuple of floats (Python: converts anything)."""
    return (float(v[0]), float(v[1]), float(v[2]))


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
def unit(a: Vec3, eps: float) -> tuple[Vec3, bool]:
    """(a/|a|, True) for a finite vector longer than ``eps``, else (a, False)."""
    n = norm(a)
    if not (math.isfinite(n) and n > eps):
        return a, False
    inv = 1.0 / n
    return (a[0] * inv, a[1] * inv, a[2] * inv), True


@kernel
def reject(a: Vec3, n: Vec3) -> Vec3:
    """a - (a . n) n: the part of ``a`` perpendicular to the unit vector ``n``."""
    return axpy(-dot(a, n), n, a)


@kernel
def perpendicular(n: Vec3) -> Vec3:
    """A unit vector perpendicular to the unit vector ``n``."""
    helper = (1.0, 0.0, 0.0) if abs(n[0]) < 0.9 else (0.0, 1.0, 0.0)
    p = reject(helper, n)
    inv = 1.0 / norm(p)
    return (p[0] * inv, p[1] * inv, p[2] * inv)


@kernel
def rotation_error(measured: Vec3, target: Vec3) -> tuple[float, Vec3]:
    """(theta, r): axis-angle of the rotation taking unit ``measured`` onto unit ``target``.

    Same convention as :func:`qpfinger.geometry.rotation_between`: theta = atan2(|u x u_d|,
    u . u_d) in [0, pi], r = (u x u_d)/|u x u_d|; parallel and anti-parallel vectors give an
    axis perpendicular to ``measured`` (theta 0 or pi), never NaN.
    """
    w = cross(measured, target)
    s = norm(w)
    d = dot(measured, target)
    c = 1.0 if not d < 1.0 else (-1.0 if not d > -1.0 else d)  # Python's max(-1, min(1, d))
    if s < 1e-12:
        return (0.0 if c > 0.0 else math.pi), perpendicular(measured)
    inv = 1.0 / s
    return math.atan2(s, c), (w[0] * inv, w[1] * inv, w[2] * inv)
