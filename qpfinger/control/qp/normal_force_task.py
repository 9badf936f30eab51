"""Normal force: track f_n* (task) and keep it inside [f_min, f_max] (inequalities)."""

from __future__ import annotations

from typing import Any, ClassVar

from qpfinger.control.qp.base import Constraint, Kind, Scope, Task
from qpfinger.control.qp.chain import ContactLike
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def normal_force_row(n: FloatArray, f_n: float, J: FloatArray, r: FloatArray) -> None:
    """J = n^T (1, 3) on the contact force, r = f_n* [N]."""
    for k in range(3):
        J[0, k] = n[k]
    r[0] = f_n


@kernel
def force_bounds(f_n: float, min_fraction: float, max_fraction: float,
                 min_force: float) -> tuple[float, float]:  # fmt: skip
    """(f_min, f_max) [N]: f_min = max(min_fraction f_n*, min_force),
    f_max = max(max_fraction f_n*, f_min)."""
    f_min = max(min_fraction * f_n, min_force)
    return f_min, max(max_fraction * f_n, f_min)


@kernel
def normal_force_bound_rows(
    n: FloatArray, f_n: float, min_fraction: float, max_fraction: float, min_force: float,
    J: FloatArray, r: FloatArray,
) -> None:  # fmt: skip
    """Rows [n^T] <= f_max and [-n^T] <= -f_min on the contact force [N]."""
    f_min, f_max = force_bounds(f_n, min_fraction, max_fraction, min_force)
    for k in range(3):
        J[0, k] = n[k]
        J[1, k] = -n[k]
    r[0] = f_max
    r[1] = -f_min


class NormalForceTask(Task):
    """Normal-force tracking: residual ``n^T f - f_n*`` (1 row, [N]).

    ``n`` is the contact's outward normal and ``f_n*`` its ``normal_force`` target; ``f`` is
    the force on the object, so pressing is positive.

    Args:
        contact: the contact.
        weight: weight [cost]/[N]^2.
    """

    name: ClassVar[str] = "normal_force"
    scope: ClassVar[Scope] = "contact"

    def __init__(self, contact: ContactLike, weight: float) -> None:
        super().__init__(1, weight)
        self.contact = contact

    def variables(self) -> tuple[str, ...]:
        """The contact's force."""
        return (self.contact.force,)

    def compute(self) -> None:
        """Write ``n^T`` and ``f_n*``."""
        c = self.contact
        J, r = self.out
        normal_force_row(c.normal, c.normal_force, J, r)


class NormalForceBounds(Constraint):
    """Bounds on the normal force, relative to the target (2 inequality rows, [N]):

        f_min <= n^T f <= f_max,   f_min = max(min_fraction f_n*, min_force),
                                   f_max = max(max_fraction f_n*, f_min),

    written as ``[n^T] f <= f_max`` and ``[-n^T] f <= -f_min``.

    Args:
        contact: the contact.
        min_fraction: f_min as a fraction of the target [-].
        max_fraction: f_max as a fraction of the target [-].
        min_force: absolute floor of f_min [N] (keeps the contact even for a tiny target).
    """

    name: ClassVar[str] = "normal_force_bounds"
    kind: ClassVar[Kind] = "inequality"
    scope: ClassVar[Scope] = "contact"

    def __init__(
        self,
        contact: ContactLike,
        min_fraction: float = 0.5,
        max_fraction: float = 2.0,
        min_force: float = 0.05,
    ) -> None:
        super().__init__(2)
        self.contact = contact
        self.min_fraction = float(min_fraction)
        self.max_fraction = float(max_fraction)
        self.min_force = float(min_force)

    def variables(self) -> tuple[str, ...]:
        """The contact's force."""
        return (self.contact.force,)

    def bounds(self, normal_force: float) -> tuple[float, float]:
        """(f_min, f_max) [N] for the target ``normal_force`` [N]."""
        return force_bounds(float(normal_force), self.min_fraction, self.max_fraction,
                            self.min_force)  # fmt: skip

    def compute(self) -> None:
        """Write the two rows ``+-n^T`` and ``f_max``, ``-f_min``."""
        c = self.contact
        J, r = self.out
        normal_force_bound_rows(c.normal, c.normal_force, self.min_fraction, self.max_fraction,
                                self.min_force, J, r)  # fmt: skip

    def describe(self) -> dict[str, Any]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "kind": self.kind,
            "min_fraction": self.min_fraction,
            "max_fraction": self.max_fraction,
            "min_force": self.min_force,
        }
