"""The real-time driver of the shared control loop on the real hand.

Per cycle (333 Hz, paced by the hand's position broadcast):

1. the joint state from CAN (:meth:`~qpfinger.hardware.allegro_can.AllegroCAN.read_state`: the
   four fingers' positions of one cycle, velocities by filtered differences);
2. the latest tactile frame of each controlled fingertip from the Xela client;
3. the watchdog (:class:`~qpfinger.hardware.safety.SafetyLayer`; the tactile stream's age is
   that of its newest sample, so a frame sent again after a reconnect is no fresh one): both
   streams fresh -> the
   shared tick ``loop.tick(t, joint_state, frames)`` (:class:`~qpfinger.loop.ControlLoop`,
   the same tick the simulation runs); a stale stream -> the loop's safe hold; held too long,
   an over-temperature, too many missed deadlines -> OFF;
4. the safety filter (finite, within the limits, rate-limited), then the four SET_TORQUE
   frames (zeros in a dry run);
5. the tick's latency (joint state complete, or the ``before_tick`` hook done, -> torques
   sent) against the deadline.

Every exit path ends with the torques off and SYSTEM_OFF sent: the end of the run, a safety
stop, an exception in the tick, Ctrl-C, SIGTERM (turned into :class:`Terminated` while
:meth:`HardwareLoop.run` runs in the main thread).

The transports stay outside: this class takes any object with the driver's and the client's
few methods, so that a ROS 2 node can drive the same loop with its own transports.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from qpfinger.hardware.safety import SafetyLayer, SafetySettings
from qpfinger.types import FloatArray, JointState, TactileFrame

log = logging.getLogger(__name__)


class Terminated(Exception):
    """SIGTERM arrived while the hardware loop ran."""


class TickLoop(Protocol):
    """The shared control loop as the hardware loop uses it (:class:`~qpfinger.loop.
    ControlLoop`)."""

    @property
    def fingers(self) -> tuple[str, ...]: ...

    def tick(
        self, t: float, joint_state: JointState, frames: Mapping[str, TactileFrame | None]
    ) -> FloatArray: ...

    def safe_hold(self, joint_state: JointState | None = None) -> FloatArray: ...


class HandTransport(Protocol):
    """What the loop needs of the hand's driver (:class:`~qpfinger.hardware.AllegroCAN`)."""

    fault: str

    def read_state(self, timeout: float) -> JointState | None: ...

    def send_torques(self, tau: FloatArray) -> FloatArray: ...

    def stop(self) -> None: ...


class TactileTransport(Protocol):
    """What the loop needs of the tactile client (:class:`~qpfinger.hardware.XelaClient`)."""

    def latest(self) -> dict[str, TactileFrame]: ...


@dataclass
class HardwareRunReport:
    """What a hardware run did.

    Attributes:
        ticks: control ticks (the shared tick called).
        hold_ticks: cycles in the safe hold.
        stop_reason: why it ended (``duration``, ``safety: ...``, ``exception: ...``,
            ``interrupted``, ``SIGTERM``).
        safe_exit: the torques were off and SYSTEM_OFF sent at the end.
        missed_deadlines: ticks whose latency exceeded the deadline.
        latency_ms: median, p99 and worst tick latency [ms].
        safety: the safety layer's counts; events: its events.
        pwm_last: the last PWM counts sent (zeros after a safe exit).
    """

    ticks: int = 0
    hold_ticks: int = 0
    stop_reason: str = ""
    safe_exit: bool = False
    missed_deadlines: int = 0
    latency_ms: dict[str, float] = field(default_factory=dict)
    safety: dict[str, int] = field(default_factory=dict)
    events: list[dict[str, object]] = field(default_factory=list)
    pwm_last: list[int] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks, "hold_ticks": self.hold_ticks, "stop_reason": self.stop_reason,
            "safe_exit": self.safe_exit, "missed_deadlines": self.missed_deadlines,
            "latency_ms": self.latency_ms, "safety": self.safety, "events": self.events[:50],
        }  # fmt: skip


class HardwareLoop:
    """Drive a shared control loop with the real hand's transports (see the module docstring).

    Args:
        loop: the shared control loop.
        hand: the Allegro driver (started: broadcasting positions, motors on).
        tactile: the Xela client (started), or None (no tactile watchdog, no frames).
        safety: the safety layer's limits.
        clock: the controller's clock [s] (the driver's).
        dry_run: read and estimate, send zero torques.
        before_tick: called before each tick (a lockstep simulation synchronises its tactile
            stream there).
        read_timeout: how long one read waits for the joint state, in wall-clock seconds
            (default: the watchdog's ``joint_timeout``; a lockstep simulation, whose clock is
            not the wall clock, waits longer).
    """

    def __init__(
        self, loop: TickLoop, hand: HandTransport, tactile: TactileTransport | None,
        safety: SafetySettings, clock: Callable[[], float] = time.monotonic,
        dry_run: bool = False, before_tick: Callable[[], None] | None = None,
        read_timeout: float | None = None,
    ) -> None:  # fmt: skip
        self.loop = loop
        self.hand = hand
        self.tactile = tactile
        self.safety = SafetyLayer(safety)
        self.clock = clock
        self.dry_run = dry_run
        self.before_tick = before_tick
        self.read_timeout = safety.joint_timeout if read_timeout is None else read_timeout
        self.report = HardwareRunReport()
        self.stop_requested = threading.Event()

    def _frames(self) -> dict[str, TactileFrame | None]:
        latest = self.tactile.latest() if self.tactile is not None else {}
        return {f: latest.get(f) for f in self.loop.fingers}

    def _cycle(self, t_end: float, t_start: float, last: list[Any]) -> bool:
        """One cycle; False when the run is over."""
        s = self.safety
        state = self.hand.read_state(self.read_timeout)
        now = float(self.clock())
        t_arrival = time.perf_counter()
        if state is not None:
            last[0], last[1] = state, state.t
        joint_age = now - last[1] if state is None else 0.0
        if self.hand.fault:
            s.stop(now, self.hand.fault)
        t = state.t if state is not None else now
        if t >= t_end - 1e-9 or self.stop_requested.is_set():
            return False
        frames = self._frames()
        if self.tactile is not None:  # the age of the newest sample (a replayed one is old)
            stamps = [f.timestamp for f in frames.values() if f is not None]
            tactile_age = t - max([t_start, *stamps])
        else:
            tactile_age = 0.0
        mode = s.watchdog(t, joint_age, tactile_age)
        if mode == "off":
            return False
        if state is not None and self.before_tick is not None:
            self.before_tick()
            t_arrival = time.perf_counter()  # a lockstep wait is no part of the tick
        if mode == "run" and state is not None:
            tau = self.loop.tick(t, state, self._frames() if self.before_tick else frames)
            self.report.ticks += 1
        else:
            tau = self.loop.safe_hold(last[0])
            self.report.hold_ticks += 1
        safe = s.filter(tau, t, lambda: self.loop.safe_hold(last[0]))
        self.hand.send_torques(np.zeros(16) if self.dry_run else safe)
        if state is not None:
            s.deadline(t, time.perf_counter() - t_arrival)
        return s.state != "off"

    def run(self, duration: float | None = None) -> HardwareRunReport:
        """Run until ``duration`` [s] of the controller's clock has passed (None: until a stop)
        and stop the hand; the report says why it ended. An exception in the tick stops the
        hand and is raised again."""
        self.safety.reset()
        self.report = HardwareRunReport()
        main = threading.current_thread() is threading.main_thread()
        old = None
        if main:

            def on_term(signum: int, frame: Any) -> None:
                raise Terminated()

            old = signal.signal(signal.SIGTERM, on_term)
        t_start = float(self.clock())
        t_end = t_start + (math.inf if duration is None else duration)
        last: list[Any] = [None, t_start]
        reason = "duration"
        try:
            while self._cycle(t_end, t_start, last):
                pass
            if self.safety.state == "off":
                reason = f"safety: {self.safety.reason}"
            elif self.stop_requested.is_set():
                reason = "stop requested"
        except Terminated:
            reason = "SIGTERM"
        except KeyboardInterrupt:
            reason = "interrupted"
            raise
        except BaseException as exc:
            reason = f"exception: {type(exc).__name__}: {exc}"
            raise
        finally:
            self._finish(reason)
            if main and old is not None:
                signal.signal(signal.SIGTERM, old)
        return self.report

    def _finish(self, reason: str) -> None:
        """Torques off and SYSTEM_OFF (whatever happened), then the report."""
        try:
            self.hand.stop()
            off = True
        except Exception as exc:  # pragma: no cover - a dead bus
            log.error("hardware loop: stopping the hand failed: %s", exc)
            off = False
        s, r = self.safety, self.report
        r.stop_reason = reason
        counts = getattr(self.hand, "counts", {})
        pwm = np.asarray(getattr(self.hand, "pwm_sent", np.zeros(16)))
        r.safe_exit = off and int(counts.get("system_off_sent", 1)) > 0 and not np.any(pwm)
        r.pwm_last = [int(x) for x in pwm]
        r.missed_deadlines = s.counts["missed_deadlines"]
        r.safety = dict(s.counts)
        r.events = list(s.events)
        lat = np.asarray(s.latencies) * 1e3
        if lat.size:
            r.latency_ms = {"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99)),
                            "worst": float(lat.max())}  # fmt: skip
        log.info("hardware loop ended: %s (safe exit: %s)", reason, r.safe_exit)
