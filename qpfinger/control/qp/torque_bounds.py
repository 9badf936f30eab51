"""Actuator torque limits as bounds on tau."""

from __future__ import annotations

import math
from typing import ClassVar

from qpfinger.control.qp.base import Constraint, Kind, Refresh, Scope
from qpfinger.control.qp.chain import Chain
from qpfinger.exceptions import ConfigError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def torque_bounds(tau_max: FloatArray, fraction: float, lo: FloatArray, hi: FloatArray) -> None:
    """lo = -s tau_max, hi = s tau_max [N m]."""
    for i in range(tau_max.shape[0]):
        u = tau_max[i] * fraction
        hi[i] = u
        lo[i] = -u


class TorqueBounds(Constraint):
    """``-s tau_max <= tau <= s tau_max`` with ``tau_max`` from the chain's limits [N m].

    Args:
        chain: the chain.
        fraction: s in (0, 1], the share of the actuator limit the QP may use [-].
    """

    name: ClassVar[str] = "torque_bounds"
    kind: ClassVar[Kind] = "bounds"
    scope: ClassVar[Scope] = "chain"
    refresh: ClassVar[Refresh] = "limits"

    def __init__(self, chain: Chain, fraction: float = 1.0) -> None:
        if not (math.isfinite(fraction) and 0.0 < fraction <= 1.0):
            raise ConfigError(f"torque_bounds.fraction must be in (0, 1], got {fraction!r}")
        super().__init__(chain.nv)
        self.chain = chain
        self.fraction = float(fraction)

    def variables(self) -> tuple[str, ...]:
        """The chain's torques."""
        return (self.chain.tau,)

    def compute(self) -> None:
        """Write ``-s tau_max`` and ``s tau_max``."""
        limits = self.chain.limits
        assert limits is not None
        lo, hi = self.out
        torque_bounds(limits.tau_max, self.fraction, lo, hi)
