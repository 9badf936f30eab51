"""The safety layer in front of the hand's bus: what may reach the motors, and when to stop.

Per tick, on the 16 torques the control loop returns (``tau`` [N m]):

1. NaN / Inf rejected: a torque vector with a non-finite entry (or of another shape) is
   replaced by the fallback (the loop's safe hold) and counted (``nonfinite``);
2. torque limits: clipped to ``tau_max`` (the hand model's limits and the driver's PWM caps,
   whichever is lower) and counted (``clipped``);
3. torque-rate limit: |tau_k - tau_{k-1}| <= ``max_rate`` dt per joint (dt the time since the
   previous tick), counted (``rate_limited``).

Watchdog (:meth:`SafetyLayer.watchdog`): no joint state for ``joint_timeout`` (10 ms) or no
tactile frame for ``tactile_timeout`` (50 ms) puts the loop in HOLD (the controller's safe
hold: gravity plus joint damping at the current position); a HOLD that lasts
``hold_duration`` (0.5 s) turns the torques off (OFF: zero torques and SYSTEM_OFF). When the
stream comes back within that time, control resumes (``resume = True``).

Deadlines (:meth:`SafetyLayer.deadline`): a tick whose latency (complete joint state to
torques sent) exceeds ``deadline`` is logged as missed; ``max_missed_in_row`` (3) in a row
stop the hand (OFF).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FloatArray

log = logging.getLogger(__name__)

State = Literal["run", "hold", "off"]


@dataclass(frozen=True)
class SafetySettings:
    """Limits of the safety layer.

    Attributes:
        tau_max: (16,) torque limits [N m].
        max_rate: torque-rate limit per joint [N m / s]. 100: a joint may go from zero to its
            largest cap (0.56 N m) in about 6 ms (two ticks), faster than any controller of
            this project asks, slower than a bit flip.
        joint_timeout: no complete joint state for this long -> HOLD [s]. 0.010.
        tactile_timeout: no tactile frame for this long -> HOLD [s]. 0.050.
        hold_duration: HOLD for this long -> OFF [s]. 0.5.
        deadline: a tick's allowed latency [s]. 0.003 (one period).
        max_missed_in_row: consecutive missed deadlines that stop the hand [-]. 3.
        enforce_deadlines: False to only count them (a lockstep simulation waits for the
            controller: its wall-clock latency is no deadline).
        resume: resume control when the stream returns during a HOLD.
    """

    tau_max: FloatArray
    max_rate: float = 100.0
    joint_timeout: float = 0.010
    tactile_timeout: float = 0.050
    hold_duration: float = 0.5
    deadline: float = 0.003
    max_missed_in_row: int = 3
    enforce_deadlines: bool = True
    resume: bool = True

    def __post_init__(self) -> None:
        tm = np.asarray(self.tau_max, dtype=float)
        if tm.shape != (16,) or not np.all(np.isfinite(tm)) or np.any(tm < 0):
            raise InputError(f"tau_max must be 16 finite limits >= 0 [N m], got {self.tau_max!r}")
        for name in ("max_rate", "joint_timeout", "tactile_timeout", "hold_duration", "deadline"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and math.isfinite(v)):
                raise InputError(f"safety {name} must be a finite number > 0, got {v!r}")
        if self.max_missed_in_row < 1:
            raise InputError(f"max_missed_in_row must be >= 1, got {self.max_missed_in_row}")
        object.__setattr__(self, "tau_max", tm)


@dataclass
class SafetyLayer:
    """The state of the safety layer over one run (see the module docstring)."""

    settings: SafetySettings
    state: State = "run"
    reason: str = ""
    counts: dict[str, int] = field(default_factory=dict)
    events: list[dict[str, object]] = field(default_factory=list)
    latencies: list[float] = field(default_factory=list)
    _prev: FloatArray | None = None
    _t_prev: float = math.nan
    _hold_since: float = math.nan
    _missed_in_row: int = 0

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """A new run."""
        self.state, self.reason = "run", ""
        self.counts = {"nonfinite": 0, "clipped": 0, "rate_limited": 0, "missed_deadlines": 0,
                       "holds": 0}  # fmt: skip
        self.events = []
        self.latencies = []
        self._prev, self._t_prev = None, math.nan
        self._hold_since = math.nan
        self._missed_in_row = 0

    def event(self, t: float, what: str) -> None:
        self.events.append({"t": float(t), "what": what})
        log.warning("safety at t=%.4f s: %s", t, what)

    # -- torques ------------------------------------------------------------------------------
    def filter(self, tau: object, t: float, fallback: Callable[[], FloatArray]) -> FloatArray:
        """The torques that may be sent [N m] (16): finite, within the limits and the rate;
        ``fallback()`` gives the torques that replace a non-finite command."""
        lim = self.settings.tau_max
        try:
            x = np.asarray(tau, dtype=float)
            ok = x.shape == (16,) and bool(np.all(np.isfinite(x)))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            self.counts["nonfinite"] += 1
            if self.counts["nonfinite"] == 1:
                self.event(t, "nonfinite_torque_rejected")
            try:
                x = np.asarray(fallback(), dtype=float)
            except Exception:  # the fallback itself failed: no torque at all
                x = np.zeros(16)
            if x.shape != (16,) or not np.all(np.isfinite(x)):
                x = np.zeros(16)
        y = np.clip(x, -lim, lim)
        if np.any(y != x):
            self.counts["clipped"] += 1
        if self._prev is not None:
            dt = t - self._t_prev
            dt = dt if math.isfinite(dt) and dt > 0 else self.settings.deadline
            step = self.settings.max_rate * dt
            z = np.clip(y, self._prev - step, self._prev + step)
            if np.any(z != y):
                self.counts["rate_limited"] += 1
            y = z
        self._prev, self._t_prev = y, t
        return y

    def forget_rate(self) -> None:
        """Start the rate limit afresh (after the torques were switched off)."""
        self._prev = None

    # -- watchdog -----------------------------------------------------------------------------
    def watchdog(self, t: float, joint_age: float, tactile_age: float) -> State:
        """Update the state from the ages [s] of the latest joint state and tactile frame."""
        s = self.settings
        if self.state == "off":
            return "off"
        fault = ""
        if joint_age > s.joint_timeout:
            fault = f"no joint state for {joint_age * 1e3:.1f} ms"
        elif tactile_age > s.tactile_timeout:
            fault = f"no tactile frame for {tactile_age * 1e3:.1f} ms"
        if fault:
            if self.state == "run":
                self.state, self._hold_since = "hold", t
                self.counts["holds"] += 1
                self.event(t, f"hold: {fault}")
            elif t - self._hold_since >= s.hold_duration:
                self.stop(t, f"watchdog: {fault}, held {s.hold_duration:g} s")
        elif self.state == "hold" and s.resume:
            self.state = "run"
            self.event(t, "resume: streams back")
        return self.state

    def deadline(self, t: float, latency: float) -> State:
        """Account one tick's latency [s]; OFF after too many missed deadlines in a row."""
        s = self.settings
        self.latencies.append(latency)
        if latency > s.deadline:
            self.counts["missed_deadlines"] += 1
            self._missed_in_row += 1
            self.events.append({"t": float(t), "what": f"missed deadline: {latency * 1e3:.2f} ms"})
            if s.enforce_deadlines and self._missed_in_row >= s.max_missed_in_row:
                self.stop(t, f"deadline: {self._missed_in_row} missed in a row")
        else:
            self._missed_in_row = 0
        return self.state

    def stop(self, t: float, reason: str) -> None:
        """Go OFF (the first reason is kept)."""
        if self.state != "off":
            self.state, self.reason = "off", reason
            self.event(t, f"off: {reason}")
