"""Actuator torque limits as bounds on tau."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp import kernels
from qpfinger.control.qp.base import Constraint, ConstraintKind, compiled_fill
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.exceptions import ConfigError
from qpfinger.types import FloatArray


class TorqueBounds(Constraint):
    """``-s tau_max <= tau <= s tau_max`` with ``tau_max`` from the finger's limits [N m].

    Args:
        layout: the variable layout.
        fraction: s in (0, 1], the share of the actuator limit the QP may use [-].
    """

    name: ClassVar[str] = "torque_bounds"
    kind: ClassVar[ConstraintKind] = "bounds"
    kernel_code: ClassVar[int | None] = kernels.TORQUE_BOUNDS

    def __init__(self, layout: VariableLayout, fraction: float = 1.0) -> None:
        if not (math.isfinite(fraction) and 0.0 < fraction <= 1.0):
            raise ConfigError(f"torque_bounds.fraction must be in (0, 1], got {fraction!r}")
        super().__init__(layout, layout.nv, layout.tau)
        self.fraction = float(fraction)

    def kernel_params(self) -> FloatArray:
        """(fraction,)."""
        return np.array([self.fraction])

    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write ``lb = -s tau_max`` into ``M`` and ``ub = s tau_max`` into ``v``."""
        compiled_fill(self, data, M, v)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {"name": self.name, "kind": self.kind, "fraction": self.fraction}
