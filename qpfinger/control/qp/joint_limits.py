"""Joint position and velocity limits turned into bounds on the joint accelerations."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp.base import Constraint, ConstraintKind
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.exceptions import ConfigError
from qpfinger.types import FingerLimits, FloatArray


class JointLimits(Constraint):
    """Acceleration bounds that keep q and v inside their limits over a horizon ``dt``.

    With a constant acceleration over ``dt``:

        position:  q + v dt + qdd dt^2 / 2 in [q_min, q_max]
                   => qdd in [2 (q_min - q - v dt) / dt^2, 2 (q_max - q - v dt) / dt^2],
        velocity:  v + qdd dt in [-v_max, v_max]
                   => qdd in [(-v_max - v) / dt, (v_max - v) / dt].

    The bounds are intersected and clipped to ``[-max_acceleration, max_acceleration]``.
    Where the two intervals are disjoint (a joint so fast that stopping before its position
    limit needs more than the velocity interval allows), the position interval wins.

    Args:
        layout: the variable layout.
        horizon: dt [s] (a few control periods: shorter reacts later and harder).
        max_acceleration: finite cap on |qdd| bounds [rad/s^2].
    """

    name: ClassVar[str] = "joint_limits"
    kind: ClassVar[ConstraintKind] = "bounds"

    def __init__(
        self, layout: VariableLayout, horizon: float = 0.02, max_acceleration: float = 1.0e4
    ) -> None:
        if not (math.isfinite(horizon) and horizon > 0.0):
            raise ConfigError(f"joint_limits.horizon must be > 0 [s], got {horizon!r}")
        if not (math.isfinite(max_acceleration) and max_acceleration > 0.0):
            raise ConfigError(
                f"joint_limits.max_acceleration must be > 0 [rad/s^2], got {max_acceleration!r}"
            )
        super().__init__(layout, layout.nv, layout.qdd)
        self.horizon = float(horizon)
        self.max_acceleration = float(max_acceleration)
        self._limits: FingerLimits | None = None
        self._kq_min: list[float] = []
        self._kq_max: list[float] = []
        self._v_lo: list[float] = []
        self._v_hi: list[float] = []

    def _prepare(self, limits: FingerLimits) -> None:
        """Cache the limit-dependent constants (once per limits object)."""
        dt = self.horizon
        k = 2.0 / (dt * dt)
        self._kq_min = (k * np.asarray(limits.q_min, dtype=float)).tolist()
        self._kq_max = (k * np.asarray(limits.q_max, dtype=float)).tolist()
        v_max = np.asarray(limits.v_max, dtype=float)
        self._v_lo = (-v_max / dt).tolist()
        self._v_hi = (v_max / dt).tolist()
        self._limits = limits

    def acceleration_bounds(
        self, q: FloatArray, v: FloatArray, limits: FingerLimits
    ) -> tuple[list[float], list[float]]:
        """(lower, upper) acceleration bounds [rad/s^2] at (q [rad], v [rad/s])."""
        if self._limits is not limits:
            self._prepare(limits)
        dt = self.horizon
        k = 2.0 / (dt * dt)
        k_dt = k * dt
        inv_dt = 1.0 / dt
        a = self.max_acceleration
        kq_min, kq_max, v_lo, v_hi = self._kq_min, self._kq_max, self._v_lo, self._v_hi
        lower: list[float] = []
        upper: list[float] = []
        # plain floats: for 4 joints this is several times faster than numpy calls
        for i, (qi, vi) in enumerate(zip(q.tolist(), v.tolist(), strict=True)):
            pred = k * qi + k_dt * vi
            pos_lo = kq_min[i] - pred
            pos_hi = kq_max[i] - pred
            lo = max(pos_lo, v_lo[i] - vi * inv_dt)
            hi = min(pos_hi, v_hi[i] - vi * inv_dt)
            if lo > hi:  # disjoint position and velocity intervals: keep the position one
                lo, hi = pos_lo, pos_hi
            lower.append(a if lo > a else (-a if lo < -a else lo))
            upper.append(a if hi > a else (-a if hi < -a else hi))
        return lower, upper

    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write the lower bounds into ``M`` and the upper bounds into ``v``."""
        kin = data.kinematics
        M[:], v[:] = self.acceleration_bounds(kin.q, kin.v, data.limits)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "kind": self.kind,
            "horizon": self.horizon,
            "max_acceleration": self.max_acceleration,
        }
