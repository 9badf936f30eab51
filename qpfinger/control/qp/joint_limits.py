"""Joint position and velocity limits turned into bounds on the joint accelerations."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp.base import Constraint, Kind, Scope
from qpfinger.control.qp.chain import Chain
from qpfinger.exceptions import ConfigError, InputError
from qpfinger.jit import kernel
from qpfinger.types import FingerLimits, FloatArray


@kernel
def joint_acceleration_bounds(
    q: FloatArray, v: FloatArray, q_min: FloatArray, q_max: FloatArray, v_max: FloatArray,
    dt: float, a: float, lo: FloatArray, hi: FloatArray,
) -> None:  # fmt: skip
    """The bounds of :class:`JointLimits` into ``lo``, ``hi`` [rad/s^2]: over the horizon
    ``dt`` [s], qdd in [2 (q_min - q - v dt) / dt^2, 2 (q_max - q - v dt) / dt^2] and in
    [(-v_max - v) / dt, (v_max - v) / dt], intersected (the position interval when they are
    disjoint) and clipped to [-a, a]."""
    k = 2.0 / (dt * dt)
    k_dt = k * dt
    inv_dt = 1.0 / dt
    for i in range(q.shape[0]):
        pred = k * q[i] + k_dt * v[i]
        pos_lo = k * q_min[i] - pred
        pos_hi = k * q_max[i] - pred
        vel_lo = -v_max[i] / dt - v[i] * inv_dt
        vel_hi = v_max[i] / dt - v[i] * inv_dt
        lower = vel_lo if vel_lo > pos_lo else pos_lo
        upper = vel_hi if vel_hi < pos_hi else pos_hi
        if lower > upper:  # disjoint position and velocity intervals: the position one
            lower, upper = pos_lo, pos_hi
        lo[i] = a if lower > a else (-a if lower < -a else lower)
        hi[i] = a if upper > a else (-a if upper < -a else upper)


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
        chain: the chain.
        horizon: dt [s] (a few control periods: shorter reacts later and harder).
        max_acceleration: finite cap on |qdd| bounds [rad/s^2].
    """

    name: ClassVar[str] = "joint_limits"
    kind: ClassVar[Kind] = "bounds"
    scope: ClassVar[Scope] = "chain"

    def __init__(
        self, chain: Chain | None, horizon: float = 0.02, max_acceleration: float = 1.0e4
    ) -> None:
        if not (math.isfinite(horizon) and horizon > 0.0):
            raise ConfigError(f"joint_limits.horizon must be > 0 [s], got {horizon!r}")
        if not (math.isfinite(max_acceleration) and max_acceleration > 0.0):
            raise ConfigError(
                f"joint_limits.max_acceleration must be > 0 [rad/s^2], got {max_acceleration!r}"
            )
        super().__init__(chain.nv if chain is not None else 0)
        self.chain = chain
        self.horizon = float(horizon)
        self.max_acceleration = float(max_acceleration)

    def variables(self) -> tuple[str, ...]:
        """The chain's joint accelerations."""
        assert self.chain is not None, "joint limits without a chain have no bounds"
        return (self.chain.qdd,)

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
        joint_acceleration_bounds(q, v, q_min, q_max, v_max, self.horizon,
                                  self.max_acceleration, lower, upper)  # fmt: skip
        return lower.tolist(), upper.tolist()

    def compute(self) -> None:
        """Write the lower and upper acceleration bounds."""
        chain = self.chain
        assert chain is not None
        k, lim = chain.kinematics, chain.limits
        assert k is not None and lim is not None
        lo, hi = self.out
        joint_acceleration_bounds(k.q, k.v, lim.q_min, lim.q_max, lim.v_max, self.horizon,
                                  self.max_acceleration, lo, hi)  # fmt: skip
