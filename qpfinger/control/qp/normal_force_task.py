"""Normal force: track f_n* (task) and keep it inside [f_min, f_max] (inequalities)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

from qpfinger.control.qp.base import Constraint, Kind, Scope, Task
from qpfinger.control.qp.chain import ContactLike
from qpfinger.control.qp.contact_tick import ContactTick
from qpfinger.exceptions import ConfigError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def normal_force_command(
    target: float, measured: float, has_measured: bool, dt: float, kp: float, ki: float,
    max_fraction: float, integral: float,
) -> tuple[float, float]:  # fmt: skip
    """The normal force the QP asks of its model, closed on the MEASURED normal force [N]:

        e = f_n* - f_n,meas,   command = max(f_n* + c, 0),   c = clip(kp e + ki I, +-c_max),

    c_max = max_fraction f_n*, I the integral of e over the new samples (``dt`` > 0), kept so
    that |ki I| <= c_max (anti-windup). Without a measurement (none, or one the controller
    does not trust) the integral's share is held: c = clip(ki I, +-c_max), the correction the
    loop had learnt (model errors persist while the sensor cannot see them).

    Returns:
        (command [N], new integral [N s]).
    """
    if kp == 0.0 and ki == 0.0:
        return target, integral
    c_max = max_fraction * target
    bound = c_max / ki if ki != 0.0 else 0.0
    if integral > bound:  # a lower target shrinks the bound
        integral = bound
    elif integral < -bound:
        integral = -bound
    c = ki * integral
    if has_measured:
        e = target - measured
        if dt > 0.0 and ki != 0.0:
            integral += e * dt
            if integral > bound:
                integral = bound
            elif integral < -bound:
                integral = -bound
        c = kp * e + ki * integral
    if c > c_max:
        c = c_max
    elif c < -c_max:
        c = -c_max
    return max(target + c, 0.0), integral


@kernel
def normal_force_row(n: FloatArray, f_n: float, J: FloatArray, r: FloatArray) -> None:
    """J = n^T (1, 3) on the contact force, r = f_n* [N]."""
    for k in range(3):
        J[0, k] = n[k]
    r[0] = f_n


@kernel
def force_bounds(target: float, command: float, min_fraction: float, max_fraction: float,
                 min_force: float) -> tuple[float, float]:  # fmt: skip
    """(f_min, f_max) [N] about the target f_n* and the command f_n,cmd the normal-force PI
    makes of it:

        f_min = max(min_fraction min(f_n*, f_n,cmd), min_force),
        f_max = max(max_fraction max(f_n*, f_n,cmd), f_min).

    The bounds bracket both, so the PI's command is never cut by them, and a PI that pushes
    the command above the target (the measured force reads low: the hand cannot press as hard
    as its model thinks, e.g. at its torque limits) never raises f_min with it. (Raising it
    with the command made the QP infeasible for whole episodes: on the thumb at 2.3-2.9 N,
    6 of 200 episodes of a random sweep spent 250-1100 ticks in the fallback.)"""
    low = min(target, command)
    high = max(target, command)
    f_min = max(min_fraction * low, min_force)
    return f_min, max(max_fraction * high, f_min)


@kernel
def normal_force_bound_rows(
    n: FloatArray, target: float, command: float, min_fraction: float, max_fraction: float,
    min_force: float, J: FloatArray, r: FloatArray,
) -> None:  # fmt: skip
    """Rows [n^T] <= f_max and [-n^T] <= -f_min on the contact force [N]
    (:func:`force_bounds`)."""
    f_min, f_max = force_bounds(target, command, min_fraction, max_fraction, min_force)
    for k in range(3):
        J[0, k] = n[k]
        J[1, k] = -n[k]
    r[0] = f_max
    r[1] = -f_min


class NormalForceTask(Task):
    """Normal-force tracking: residual ``n^T f - f_n,cmd`` (1 row, [N]).

    ``n`` is the contact's outward normal; ``f`` the force on the object, so pressing is
    positive. ``f_n,cmd`` is the contact's ``normal_force``: the target f_n*, or, when the
    sensor measures the force in newtons and the task has gains, the target corrected by a PI
    on the MEASURED normal force (:func:`normal_force_command`, the task's :meth:`advance` once per
    tick), so that model errors (masses, joint friction, torque offsets) do not leave the real
    force off the target. The normal-force bounds bracket the target and the command
    (:func:`force_bounds`).

    The measurement is trusted only while the contact lies on the taxel array: when more
    than ``max_edge_share`` of the signal is read by the array's boundary taxels
    (:attr:`~qpfinger.types.ContactEstimate.edge_share`) part of the load falls beside the
    array and the magnitude reads low (at an edge share of 0.95 about 20 % low, beyond the
    edge far more): the reading is then only a lower bound of the force, used when it
    exceeds the target (the force is surely too high); otherwise the PI holds its integral
    instead of pushing harder.

    Args:
        contact: the contact.
        weight: weight [cost]/[N]^2.
        kp: proportional gain on the measured normal-force error [-].
        ki: integral gain on it [1/s].
        max_fraction: bound on |kp e + ki int(e)| as a fraction of the target [-].
        max_edge_share: the largest edge share at which the measurement is used [-].
    """

    name: ClassVar[str] = "normal_force"
    scope: ClassVar[Scope] = "contact"

    def __init__(
        self,
        contact: ContactLike,
        weight: float,
        kp: float = 0.0,
        ki: float = 0.0,
        max_fraction: float = 0.5,
        max_edge_share: float = 0.9,
    ) -> None:
        super().__init__(1, weight)
        for name, value in (("kp", kp), ("ki", ki), ("max_fraction", max_fraction)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"normal_force.{name} must be finite and >= 0, got {value!r}")
        if not 0.0 <= max_edge_share <= 1.0:
            raise ConfigError(
                f"normal_force.max_edge_share must be in [0, 1], got {max_edge_share!r}"
            )
        self.contact = contact
        self.kp = float(kp)
        self.ki = float(ki)
        self.max_fraction = float(max_fraction)
        self.max_edge_share = float(max_edge_share)
        self.integral = 0.0

    @property
    def closed_loop(self) -> bool:
        """True when the task has gains on the measured normal force."""
        return self.kp != 0.0 or self.ki != 0.0

    def trusts(self, edge_share: float) -> bool:
        """Whether a measurement with this edge share may close the loop."""
        return edge_share <= self.max_edge_share

    def command(self, target: float, measured: float | None, dt: float) -> float:
        """The normal force to ask of the model this tick [N] (advances the integral; None:
        no trusted measurement, the integral's share is held)."""
        value, self.integral = normal_force_command(
            float(target), 0.0 if measured is None else float(measured), measured is not None,
            float(dt), self.kp, self.ki, self.max_fraction, self.integral,
        )  # fmt: skip
        return value

    def measurement(self, measured: float | None, edge_share: float, target: float) -> float | None:
        """The trust rule: the measured normal force [N] the PI may use, else None. Trusted
        while the edge share is at most ``max_edge_share``; beyond, the reading is only a
        LOWER bound of the force and is used when it exceeds the target (the force is then
        surely too high). A non-finite edge share is not trusted."""
        if measured is None:
            return None
        if self.trusts(edge_share) or measured > target:
            return measured
        return None

    def advance(self, tick: ContactTick) -> dict[str, Any] | None:
        """The PI's tick: the contact's ``normal_force`` (what the QP asks of its model)
        from its target and the trusted measurement (:meth:`measurement`); the integral
        advances on new samples only. Without gains the command is the target."""
        if not self.closed_loop:
            return None
        c = self.contact
        target = c.normal_force_target
        used = self.measurement(tick.measured_normal_force, tick.edge_share, target)
        c.normal_force = self.command(target, used, tick.sample_dt)
        if used is None:
            return None
        return {"normal_force_measured": used, "normal_force_command": c.normal_force}

    def reset(self) -> None:
        """Forget the integral (new episode or new contact)."""
        self.integral = 0.0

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

    def bounds(self, target: float, command: float | None = None) -> tuple[float, float]:
        """(f_min, f_max) [N] for the target f_n* and the command f_n,cmd [N] (the target
        when None) (:func:`force_bounds`)."""
        t = float(target)
        return force_bounds(t, t if command is None else float(command), self.min_fraction,
                            self.max_fraction, self.min_force)  # fmt: skip

    def compute(self) -> None:
        """Write the two rows ``+-n^T`` and ``f_max``, ``-f_min``."""
        c = self.contact
        J, r = self.out
        normal_force_bound_rows(c.normal, c.normal_force_target, c.normal_force,
                                self.min_fraction, self.max_fraction, self.min_force, J,
                                r)  # fmt: skip
