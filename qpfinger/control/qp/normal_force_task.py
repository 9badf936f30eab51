"""Normal force: track f_n* (task) and keep it inside [f_min, f_max] (inequalities)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpfinger.control.qp import kernels
from qpfinger.control.qp.base import Constraint, ConstraintKind, Task, compiled_fill
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.types import FloatArray


class NormalForceTask(Task):
    """Normal-force tracking: residual ``n^T lam - f_n*`` (1 row, [N]).

    ``n`` is the outward contact normal (``data.normal``) and ``f_n*`` the target
    ``data.normal_force``; ``lam`` is the force on the object, so pressing is positive.

    Args:
        layout: the variable layout.
        weight: weight [cost]/[N]^2.
    """

    name: ClassVar[str] = "normal_force"
    kernel_code: ClassVar[int | None] = kernels.NORMAL_FORCE

    def __init__(self, layout: VariableLayout, weight: float) -> None:
        super().__init__(layout, weight, 1)
        self._lam = layout.lam

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write ``[0, n^T, 0]`` and ``f_n*``."""
        compiled_fill(self, data, A, b)


class NormalForceBounds(Constraint):
    """Bounds on the normal force, relative to the target (2 inequality rows, [N]):

        f_min <= n^T lam <= f_max,   f_min = max(min_fraction f_n*, min_force),
                                     f_max = max(max_fraction f_n*, f_min),

    written as ``[0, n^T, 0] x <= f_max`` and ``[0, -n^T, 0] x <= -f_min``.

    Args:
        layout: the variable layout.
        min_fraction: f_min as a fraction of the target [-].
        max_fraction: f_max as a fraction of the target [-].
        min_force: absolute floor of f_min [N] (keeps the contact even for a tiny target).
    """

    name: ClassVar[str] = "normal_force_bounds"
    kind: ClassVar[ConstraintKind] = "inequality"
    kernel_code: ClassVar[int | None] = kernels.NORMAL_FORCE_BOUNDS

    def __init__(
        self,
        layout: VariableLayout,
        min_fraction: float,
        max_fraction: float,
        min_force: float = 0.0,
    ) -> None:
        super().__init__(layout, 2)
        self.min_fraction = float(min_fraction)
        self.max_fraction = float(max_fraction)
        self.min_force = float(min_force)
        self._lam = layout.lam

    def bounds(self, normal_force: float) -> tuple[float, float]:
        """(f_min, f_max) [N] for the target ``normal_force`` [N]."""
        f_min = max(self.min_fraction * normal_force, self.min_force)
        return f_min, max(self.max_fraction * normal_force, f_min)

    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write the two rows ``+-n^T`` on lam and ``f_max``, ``-f_min``."""
        compiled_fill(self, data, M, v)

    def kernel_params(self) -> FloatArray:
        """(min_fraction, max_fraction, min_force)."""
        return np.array([self.min_fraction, self.max_fraction, self.min_force])

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "kind": self.kind,
            "min_fraction": self.min_fraction,
            "max_fraction": self.max_fraction,
            "min_force": self.min_force,
        }
