"""Joint position and velocity limits turned into bounds on the joint accelerations."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp import kernels
from qpfinger.control.qp.base import Constraint, ConstraintKind, compiled_fill
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.exceptions import ConfigError, InputError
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
    kernel_code: ClassVar[int | None] = kernels.JOINT_LIMITS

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

    def kernel_params(self) -> FloatArray:
        """(horizon, max_acceleration)."""
        return np.array([self.horizon, self.max_acceleration])

    def acceleration_bounds(
        self, q: FloatArray, v: FloatArray, limits: FingerLimits
    ) -> tuple[list[float], list[float]]:
        """(lower, upper) acceleration bounds [rad/s^2] at (q [rad], v [rad/s])."""
        q = np.ascontiguousarray(q, dtype=float)
        arrays = (v, limits.q_min, limits.q_max, limits.v_max)
        v, q_min, q_max, v_max = (np.ascontiguousarray(a, dtype=float) for a in arrays)
        if not (q.ndim == 1 and v.shape == q_min.shape == q_max.shape == v_max.shape == q.shape):
            raise InputError(
                f"q, v and the limits must have one entry per joint, got shapes {q.shape}, "
                f"{v.shape}, {q_min.shape}, {q_max.shape}, {v_max.shape}"
            )
        lower, upper = np.zeros(len(q)), np.zeros(len(q))
        kernels.joint_acceleration_bounds(q, v, q_min, q_max, v_max, self.horizon,
                                          self.max_acceleration, lower, upper, 0)  # fmt: skip
        return lower.tolist(), upper.tolist()

    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write the lower bounds into ``M`` and the upper bounds into ``v``."""
        compiled_fill(self, data, M, v)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "kind": self.kind,
            "horizon": self.horizon,
            "max_acceleration": self.max_acceleration,
        }
