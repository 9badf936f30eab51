"""Joint position and velocity limits turned into bounds on the joint accelerations."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp.base import Constraint, ConstraintKind
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.exceptions import ConfigError
from qpfinger.types import FloatArray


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
        self._limits_id: int | None = None
        self._k_limits = np.zeros((2, layout.nv))
        self._v_limits = np.zeros((2, layout.nv))

    def _prepare(
        self, limits: object, q_min: FloatArray, q_max: FloatArray, v_max: FloatArray
    ) -> None:
        """Cache the limit-dependent constants (once per limits object)."""
        dt = self.horizon
        k = 2.0 / (dt * dt)
        self._k_limits = np.vstack([k * q_min, k * q_max])  # (2, nv) [rad/s^2]
        self._v_limits = np.vstack([-v_max / dt, v_max / dt])  # (2, nv) [rad/s^2]
        self._limits_id = id(limits)

    def acceleration_bounds(
        self, q: FloatArray, v: FloatArray, data: QPData
    ) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) acceleration bounds [rad/s^2] at (q, v) (fresh arrays)."""
        lo = np.empty(self.dim)
        hi = np.empty(self.dim)
        self._bounds(q, v, data, lo, hi)
        return lo, hi

    def _bounds(
        self, q: FloatArray, v: FloatArray, data: QPData, lo: FloatArray, hi: FloatArray
    ) -> None:
        lim = data.limits
        if self._limits_id != id(lim):
            self._prepare(lim, lim.q_min, lim.q_max, lim.v_max)
        dt = self.horizon
        k = 2.0 / (dt * dt)
        # position: k (q_lim - q - v dt); velocity: (+-v_max - v) / dt
        pos = self._k_limits - (k * q + (k * dt) * v)
        vel = self._v_limits - v * (1.0 / dt)
        np.maximum(pos[0], vel[0], out=lo)
        np.minimum(pos[1], vel[1], out=hi)
        if (lo > hi).any():  # disjoint position and velocity intervals: keep the position one
            crossed = lo > hi
            lo[crossed] = pos[0][crossed]
            hi[crossed] = pos[1][crossed]
        a = self.max_acceleration
        np.minimum(lo, a, out=lo)
        np.maximum(lo, -a, out=lo)
        np.minimum(hi, a, out=hi)
        np.maximum(hi, -a, out=hi)

    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write the lower bounds into ``M`` and the upper bounds into ``v``."""
        kin = data.kinematics
        self._bounds(kin.q, kin.v, data, M, v)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "kind": self.kind,
            "horizon": self.horizon,
            "max_acceleration": self.max_acceleration,
        }
