"""Force-direction task, closed on the MEASURED tactile direction.

The task asks the force on the object to be parallel to ``n + T s*``:

    residual = T^T lam - s* (n^T lam)          (2 rows, [N]),

with T = [o, t] the contact tangents and s* the target tangential-to-normal ratio. This is
linear in lam and independent of the force magnitude (the normal-force task sets that), and
``lam = f_n (n + T s*)`` makes it zero for every f_n.

The target ratio is the feed-forward of the (feasible) desired direction u_d plus a PI
correction on the error between desired and MEASURED ratios:

    s_d = T^T u_d / (n^T u_d),      s_m = T^T u_m / (n^T u_m),      e = s_d - s_m,
    s*  = P(s_d + Kp e + Ki integral(e dt)),   P the projection onto the pyramid,

so that model errors (inertia, friction, sensor) are corrected by what the tactile sensor
sees. At the pyramid's boundary the ratio is PROJECTED onto it (the closest feasible ratio):
an outward correction at a clamped target (a vertex of the pyramid) keeps the vertex, a
sideways one slides along a facet instead of being cancelled. The integral advances only
when a NEW tactile sample arrives, is stored in {W} so that a change of tangent basis does
not scramble it, and its own share of the correction (Ki integral) is projected the same way
and kept within ``max_correction`` at every new sample (anti-windup): it never winds up
beyond the boundary, and it is never frozen there either (an integral that stops whenever
the correction is clamped stays stuck at a vertex when the error has a sideways part).
"""

from __future__ import annotations

import math
from typing import ClassVar

from qpfinger.control.qp import kernels
from qpfinger.control.qp._vec3 import Vec3, VecLike, axpy, dot, vec
from qpfinger.control.qp.base import Task, compiled_fill
from qpfinger.control.qp.friction_pyramid import FrictionPyramid
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.types import FloatArray

_MIN_NORMAL_COMPONENT = 0.2
"""A measured direction with n^T u_m below this (beyond ~78 deg from n) gives no usable ratio."""


class ForceDirectionTask(Task):
    """Tangential force along the target direction (residual ``T^T lam - s* n^T lam``).

    Args:
        layout: the variable layout.
        weight: weight [cost]/[N]^2.
        kp: proportional gain on the measured ratio error [-].
        ki: integral gain on the measured ratio error [1/s].
        max_correction: bound on the norm of the correction Kp e + Ki int(e) [-].
    """

    name: ClassVar[str] = "force_direction"
    kernel_code: ClassVar[int | None] = kernels.FORCE_DIRECTION

    def __init__(
        self,
        layout: VariableLayout,
        weight: float,
        kp: float = 0.0,
        ki: float = 0.0,
        max_correction: float = 0.5,
    ) -> None:
        super().__init__(layout, weight, 2)
        self.kp = float(kp)
        self.ki = float(ki)
        self.max_correction = float(max_correction)
        self._integral_W: Vec3 = (0.0, 0.0, 0.0)
        self.last_error = (0.0, 0.0)
        self.last_correction = (0.0, 0.0)

    def reset(self) -> None:
        """Forget the integral (new episode or new contact)."""
        self._integral_W = (0.0, 0.0, 0.0)
        self.last_error = (0.0, 0.0)
        self.last_correction = (0.0, 0.0)

    @staticmethod
    def ratio(direction: VecLike, normal: VecLike, o: VecLike,
              t: VecLike) -> tuple[float, float]:  # fmt: skip
        """Tangential-to-normal ratio ``(o^T u, t^T u) / (n^T u)`` of a direction (n^T u > 0)."""
        u = vec(direction)
        c = dot(u, vec(normal))
        return dot(u, vec(o)) / c, dot(u, vec(t)) / c

    def update_target(
        self,
        data: QPData,
        target: VecLike,
        measured: VecLike | None,
        dt: float,
        pyramid: FrictionPyramid,
        basis: tuple[Vec3, Vec3, Vec3] | None = None,
    ) -> bool:
        """Compute ``data.direction_ratio`` = s* from the feasible target and the measurement.

        Args:
            data: the tick's data; ``normal``, ``tangents`` and ``friction`` must be set.
            target: unit feasible target direction in {W} (inside the cone).
            measured: unit measured direction in {W}, or None when there is none.
            dt: time since the previous tactile sample [s]; 0 when no new sample arrived
                (the integral then does not advance).
            pyramid: the friction pyramid (clamps s* inside it).
            basis: (n, o, t) as tuples when the caller has them (saves reading ``data``).

        Returns:
            True when s* had to be clamped into the pyramid.
        """
        if basis is None:
            T = data.tangents
            n, o, t = vec(data.normal), vec(T[:, 0]), vec(T[:, 1])
        else:
            n, o, t = basis
        u = vec(target)
        c_d = dot(u, n)
        s_d = (dot(u, o) / c_d, dot(u, t) / c_d) if c_d > 1e-9 else (0.0, 0.0)
        e0 = e1 = 0.0
        integral = self._integral_W
        candidate = integral
        if measured is not None and (self.kp != 0.0 or self.ki != 0.0):
            m = vec(measured)
            c_m = dot(m, n)
            if c_m > _MIN_NORMAL_COMPONENT:
                e0 = s_d[0] - dot(m, o) / c_m
                e1 = s_d[1] - dot(m, t) / c_m
                if dt > 0.0 and self.ki != 0.0:
                    # integral of the error, stored in {W}: T e dt
                    candidate = axpy(e1 * dt, t, axpy(e0 * dt, o, integral))
        i0, i1 = dot(candidate, o), dot(candidate, t)
        if candidate is not integral:
            # anti-windup: the integral's own share of the correction, ki * i, is kept
            # within max_correction and inside the pyramid (projected onto it), so it never
            # winds up beyond the boundary and is never frozen there either
            g0, g1 = self.ki * i0, self.ki * i1
            size = math.hypot(g0, g1)
            k = self.max_correction / size if size > self.max_correction else 1.0
            g0, g1 = g0 * k, g1 * k
            (r0, r1), shortened = pyramid.project_correction(s_d, (g0, g1), data.friction)
            if shortened or k < 1.0:
                (b0, b1), _ = pyramid.clamp_ratio(s_d, data.friction)
                i0, i1 = (r0 - b0) / self.ki, (r1 - b1) / self.ki
            # keep only the in-plane part, so the integral does not grow along n
            self._integral_W = (
                o[0] * i0 + t[0] * i1, o[1] * i0 + t[1] * i1, o[2] * i0 + t[2] * i1,
            )  # fmt: skip
        c0 = self.kp * e0 + self.ki * i0
        c1 = self.kp * e1 + self.ki * i1
        size = math.hypot(c0, c1)
        if size > self.max_correction:
            k = self.max_correction / size
            c0, c1 = c0 * k, c1 * k
        ratio, clamped = pyramid.project_correction(s_d, (c0, c1), data.friction)
        data.direction_ratio[:] = ratio
        self.last_error = (e0, e1)
        self.last_correction = (c0, c1)
        return clamped

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write ``T^T - s* n^T`` on the lam columns; the right-hand side stays 0."""
        compiled_fill(self, data, A, b)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "weight": self.weight,
            "kp": self.kp,
            "ki": self.ki,
            "max_correction": self.max_correction,
        }
