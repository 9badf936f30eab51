"""Actuator torque limits as bounds on tau."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp.base import Constraint, ConstraintKind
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

    def __init__(self, layout: VariableLayout, fraction: float = 1.0) -> None:
        if not (math.isfinite(fraction) and 0.0 < fraction <= 1.0):
            raise ConfigError(f"torque_bounds.fraction must be in (0, 1], got {fraction!r}")
        super().__init__(layout, layout.nv, layout.tau)
        self.fraction = float(fraction)
        self._written: tuple[object, object] | None = None  # (limits, target) last written

    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write ``lb = -s tau_max`` into ``M`` and ``ub = s tau_max`` into ``v``.

        The limits rarely change: the write is skipped when the same limits object was
        already written into the same arrays.
        """
        limits = data.limits
        last = self._written
        if last is not None and last[0] is limits and last[1] is v:
            return
        np.multiply(limits.tau_max, self.fraction, out=v)
        np.negative(v, out=M)
        self._written = (limits, v)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {"name": self.name, "kind": self.kind, "fraction": self.fraction}
