"""Allegro Hand V4 driver on python-can: joint state in, PWM torques out.

The driver follows the public V4 drivers' cycle: the hand broadcasts the 4 fingers' positions
every ``period_ms`` (SET_PERIOD {3, 0, 0}: 333 Hz); :meth:`AllegroCAN.read_state` collects the
four FINGER_POSE frames of one cycle and returns the joint state; the host then sends the four
SET_TORQUE frames (:meth:`AllegroCAN.send_torques`).

Torque to PWM: ``pwm_j = round(clip(tau_j * torque_to_pwm, -pwm_max_j, pwm_max_j))``. The
scale in N m per count is not published: ``torque_to_pwm`` is configuration, default 1200
counts per N m (the public V4 driver's value for the 12 V hand; 800 for V3), and ``pwm_max``
the public driver's per-joint caps (fingers 375 / 675 / 450 / 285, thumb 525 / 405 / 270 / 270).

Velocity by filtered differences, as the public drivers do: with the times
t_{k-2} < t_{k-1} < t_k of the last complete position sets, h1 = t_{k-1} - t_{k-2} and
h2 = t_k - t_{k-1}, the backward difference of ``velocity_points`` points

    2 points: d_k = (q_k - q_{k-1}) / h2
    3 points: d_k = q_k (2 h2 + h1) / (h2 (h1 + h2)) - q_{k-1} (h1 + h2) / (h1 h2)
                    + q_{k-2} h2 / (h1 (h1 + h2))     (= (3 q_k - 4 q_{k-1} + q_{k-2}) / (2 h))

(the three-point one is exact for a constant acceleration; it starts with the two-point one),
then the first-order low-pass v_k = a v_{k-1} + (1 - a) d_k, a = ``velocity_filter`` in
[0, 1), v_0 = 0. The public drivers low-pass the position (pole 0.6) before a two-point
difference: it lags, which a torque controller pays for. Measured in the simulator's lockstep
check (docs/hardware.md, "The selftest", 4 s episodes): the default (2 points, a = 0) brings
the QP's final direction error to 0.0082 rad against the direct simulation's 0.0099 (index)
and 0.0219 against 0.0017 (thumb); 3 points to 0.0049 and 0.0093, but its gain at high
frequency (4 / h against 2 / h) makes the held fingers' joint damping (0.05 N m s / rad on the
distal joints' 5e-5 kg m^2) chatter at every tick, cut by the safety layer's rate limit; a
low-pass at a = 0.3 moved the QP's error 0.013 rad from the direct simulation's. One position
count per period is 0.03 rad/s of velocity.

What the public drivers stop on, this one counts: an identifier it does not know, a payload of
another length (a firmware variant), an error frame, a remote frame from another host are
counted per kind in :attr:`AllegroCAN.counts`, logged once per kind, and skipped. Temperatures
(TEMPERATURE replies, requested every ``temperature_every`` cycles) above
``temperature_limit_c`` set :attr:`AllegroCAN.fault`, which the hardware loop's safety layer
turns into a stop.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpfinger.exceptions import HardwareError, InputError
from qpfinger.hardware import allegro_protocol as ap
from qpfinger.types import FloatArray, JointState

log = logging.getLogger(__name__)

PWM_MAX_V4: tuple[int, ...] = (375, 675, 450, 285) * 3 + (525, 405, 270, 270)
"""The public V4 driver's PWM caps per joint (fingers ff/mf/rf joints 0-3, then the thumb)."""


@dataclass(frozen=True)
class AllegroSettings:
    """Configuration of the Allegro V4 driver.

    Attributes:
        torque_to_pwm: PWM counts per N m [1/(N m)]. 1200: the public V4 driver (12 V hand).
        pwm_max: per-joint PWM caps (16) [counts]; see :data:`PWM_MAX_V4`.
        period_ms: position broadcast period [ms]. 3 (333 Hz).
        velocity_filter: pole ``a`` of the velocity's low-pass [-], 0 <= a < 1. 0 (see the
            module docstring; the public driver's 0.6 lags).
        velocity_points: points of the backward difference, 2 or 3 [-]. 2.
        temperature_limit_c: a joint or palm temperature above it stops the hand [degC]. 70.
        temperature_every: request the temperatures every this many cycles [-]. 333 (1 s).
        device_id: the hand's CAN device id (0-3). 0.
    """

    torque_to_pwm: float = 1200.0
    pwm_max: tuple[int, ...] = PWM_MAX_V4
    period_ms: int = 3
    velocity_filter: float = 0.0
    velocity_points: int = 2
    temperature_limit_c: float = 70.0
    temperature_every: int = 333
    device_id: int = 0

    def __post_init__(self) -> None:
        if not self.torque_to_pwm > 0:
            raise InputError(f"torque_to_pwm must be > 0 counts per N m, got {self.torque_to_pwm}")
        if len(self.pwm_max) != 16 or min(self.pwm_max) < 0 or max(self.pwm_max) > 32767:
            raise InputError(f"pwm_max must be 16 caps in 0..32767, got {self.pwm_max}")
        if not 0.0 <= self.velocity_filter < 1.0:
            raise InputError(f"velocity_filter must be in [0, 1), got {self.velocity_filter}")
        if self.velocity_points not in (2, 3):
            raise InputError(f"velocity_points must be 2 or 3, got {self.velocity_points}")
        if not 1 <= self.period_ms <= 100:
            raise InputError(f"period_ms must be 1..100 ms, got {self.period_ms}")
        if not 0 <= self.device_id <= 3:
            raise InputError(f"device_id must be 0-3, got {self.device_id}")

    @property
    def tau_max(self) -> FloatArray:
        """The torque caps the PWM caps imply [N m] (16)."""
        return np.asarray(self.pwm_max, dtype=float) / self.torque_to_pwm


def torques_to_pwm(tau: FloatArray, settings: AllegroSettings) -> FloatArray:
    """PWM counts (int64, 16) of joint torques [N m]: scaled, clipped at the caps, rounded to
    the nearest count (the public driver's ``(short)`` cast truncates toward zero: a bias of
    half a count toward zero on average that rounding does not have)."""
    cap = np.asarray(settings.pwm_max, dtype=float)
    return np.trunc(
        np.clip(np.asarray(tau, dtype=float) * settings.torque_to_pwm, -cap, cap)
    ).astype(np.int64)


def open_bus(interface: str, channel: str, **kwargs: Any) -> Any:
    """A python-can bus at the hand's 1 Mbit/s, or a :class:`HardwareError` naming the interface,
    the channel and the interfaces python-can knows."""
    import can

    valid = sorted(can.interfaces.VALID_INTERFACES)
    if interface not in valid:
        raise HardwareError(f"unknown CAN interface {interface!r}; valid: {', '.join(valid)}")
    try:
        return can.Bus(interface=interface, channel=channel, bitrate=ap.BITRATE, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise HardwareError(
            f"CAN interface {interface!r} channel {channel!r} cannot be opened ({msg}); "
            "check the channel name and that it is up (ip link set can0 up type can bitrate "
            "1000000)"
        ) from exc


@dataclass
class _Cycle:
    counts: dict[int, tuple[int, int, int, int]] = field(default_factory=dict)


class AllegroCAN:
    """The Allegro Hand V4 on a python-can bus (socketcan, pcan, virtual, ...).

    Args:
        bus: an open ``can.BusABC`` (see :func:`open_bus`); the driver shuts it down in
            :meth:`close`.
        settings: the driver's configuration.
        clock: the controller's clock [s] (default ``time.monotonic``), stamped on joint states.
    """

    def __init__(
        self, bus: Any, settings: AllegroSettings | None = None, clock: Any = time.monotonic
    ) -> None:
        self.bus = bus
        self.settings = settings or AllegroSettings()
        self.clock = clock
        self.info: ap.HandInfo | None = None
        self.serial: str | None = None
        self.temperatures_c = np.full(16, np.nan)
        self.fault = ""
        self.counts: dict[str, int] = {
            "position_sets": 0, "torque_frames": 0, "system_off_sent": 0,
            "unknown_frames": 0, "error_frames": 0, "foreign_frames": 0,
        }  # fmt: skip
        self.unknown: dict[str, int] = {}
        self.pwm_sent = np.zeros(16, dtype=np.int64)
        self._cycle = _Cycle()
        self._q_prev: FloatArray | None = None
        self._t_prev = 0.0
        self._q_prev2: FloatArray | None = None
        self._t_prev2 = 0.0
        self._v = np.zeros(16)
        self._cycles_since_temp = 0
        self._pending: JointState | None = None
        self._started = False
        self._closed = False

    # -- low level ------------------------------------------------------------------------
    def send(self, frame: ap.CanFrame) -> None:
        """Send one protocol frame."""
        import can

        msg = can.Message(
            arbitration_id=frame.arbitration_id, data=frame.data, is_remote_frame=frame.remote,
            is_extended_id=False, dlc=0 if frame.remote else len(frame.data),
        )  # fmt: skip
        try:
            self.bus.send(msg, timeout=0.01)
        except can.CanError as exc:
            raise HardwareError(
                f"CAN send failed ({exc}); is the hand powered and the bus up?"
            ) from exc

    def _count_unknown(self, reason: str) -> None:
        self.counts["unknown_frames"] += 1
        key = reason.split(",")[0]
        if key not in self.unknown:
            log.warning("Allegro: %s (counted, skipped)", reason)
        self.unknown[key] = self.unknown.get(key, 0) + 1

    def handle(self, frame: ap.CanFrame) -> ap.Message:
        """Decode and account one received frame (state, info, temperature, unknown)."""
        m = ap.decode(frame)
        if isinstance(m, ap.FingerPose):
            self._cycle.counts[m.finger] = m.counts
        elif isinstance(m, ap.HandInfo):
            self.info = m
            if m.temperature_c > self.settings.temperature_limit_c:
                self._over_temperature(f"palm {m.temperature_c} degC")
        elif isinstance(m, ap.Serial):
            self.serial = m.serial
        elif isinstance(m, ap.Temperature):
            self.temperatures_c[4 * m.finger : 4 * m.finger + 4] = m.celsius
            hot = [c for c in m.celsius if c > self.settings.temperature_limit_c]
            if hot:
                self._over_temperature(f"finger {m.finger} joints at {list(m.celsius)} degC")
        elif isinstance(m, ap.UnknownFrame):
            self._count_unknown(m.reason)
        elif isinstance(m, ap.Request | ap.SetTorque | ap.SetPose | ap.SetPeriod | ap.SystemOn
                        | ap.SystemOff | ap.Config):  # fmt: skip
            # another host on the bus (or our own frames echoed by the interface)
            self.counts["foreign_frames"] += 1
        return m

    def _over_temperature(self, what: str) -> None:
        if not self.fault:
            self.fault = (
                f"over_temperature: {what} above the limit "
                f"{self.settings.temperature_limit_c:g} degC"
            )
            log.error("Allegro: %s", self.fault)

    def _recv(self, timeout: float) -> ap.CanFrame | None:
        msg = self.bus.recv(timeout)
        if msg is None:
            return None
        if msg.is_error_frame:
            self.counts["error_frames"] += 1
            if self.counts["error_frames"] == 1:
                log.warning("Allegro: CAN error frame (counted, skipped)")
            return ap.CanFrame(-1)
        return ap.CanFrame(int(msg.arbitration_id), bytes(msg.data), bool(msg.is_remote_frame))

    def poll(self, duration: float) -> None:
        """Read and account every frame for ``duration`` [s]."""
        end = time.monotonic() + duration
        while (left := end - time.monotonic()) > 0:
            f = self._recv(left)
            if f is not None and f.arbitration_id >= 0:
                self.handle(f)

    # -- the hand's session ----------------------------------------------------------------
    def probe(self, timeout: float = 0.5) -> ap.HandInfo:
        """Ask the hand for its info, serial and temperatures (motors stay off).

        Raises:
            HardwareError: no HAND_INFO reply within ``timeout`` [s].
        """
        did = self.settings.device_id
        self.send(ap.request(ap.Cmd.HAND_INFO, device_id=did))
        self.send(ap.request(ap.Cmd.SERIAL, device_id=did))
        for f in range(4):
            self.send(ap.request(ap.Cmd.TEMPERATURE, f, device_id=did))
        end = time.monotonic() + timeout
        while time.monotonic() < end and (
            self.info is None or self.serial is None or np.isnan(self.temperatures_c).any()
        ):
            frame = self._recv(max(1e-4, end - time.monotonic()))
            if frame is not None and frame.arbitration_id >= 0:
                self.handle(frame)
        if self.info is None:
            raise HardwareError(
                f"no Allegro hand answered HAND_INFO within {timeout:g} s on device id {did} "
                "(is the hand on, the bus at 1 Mbit/s, the device id right?)"
            )
        return self.info

    def start(self, timeout: float = 0.5) -> ap.HandInfo:
        """Start a session as the public driver does: SYSTEM_OFF, HAND_INFO and SERIAL, then
        SET_PERIOD {period_ms, 0, 0} and SYSTEM_ON. Returns the hand's info."""
        did = self.settings.device_id
        self.send(ap.system_off(did))
        info = self.probe(timeout)
        if info.major_version not in (4,):
            log.warning("Allegro: hardware version %#06x is not a V4 hand; driving it as V4",
                        info.hardware_version)  # fmt: skip
        self._q_prev = self._q_prev2 = None
        self._v = np.zeros(16)
        self._started = True
        self.send(ap.set_period(self.settings.period_ms, 0, 0, did))
        self.send(ap.system_on(did))
        return info

    def first_state(self, timeout: float = 1.0) -> JointState:
        """Wait for the first complete cycle after :meth:`start` (kept for the next
        :meth:`read_state`).

        Raises:
            HardwareError: no complete position set within ``timeout`` [s].
        """
        st = self.read_state(timeout)
        if st is None:
            raise HardwareError(
                f"the Allegro hand sent no joint positions within {timeout:g} s after "
                f"SET_PERIOD {{{self.settings.period_ms}, 0, 0}} (firmware without the "
                "position broadcast?)"
            )
        self._pending = st
        return st

    def read_state(self, timeout: float) -> JointState | None:
        """The joint state of the next complete cycle (all four FINGER_POSE frames), or None
        when it has not arrived within ``timeout`` [s]. Other frames are accounted on the way
        (:meth:`handle`)."""
        if self._pending is not None:
            st, self._pending = self._pending, None
            return st
        end = time.monotonic() + timeout
        while len(self._cycle.counts) < 4:
            left = end - time.monotonic()
            if left <= 0:
                return None
            frame = self._recv(left)
            if frame is not None and frame.arbitration_id >= 0:
                self.handle(frame)
        counts = np.concatenate([self._cycle.counts[f] for f in range(4)]).astype(float)
        self._cycle = _Cycle()
        q = counts * ap.POSITION_COUNT_RAD
        t = float(self.clock())
        a = self.settings.velocity_filter
        if self._q_prev is not None:
            self._v = a * self._v + (1.0 - a) * self._difference(q, t)
        self._q_prev2, self._t_prev2 = self._q_prev, self._t_prev
        self._q_prev, self._t_prev = q, t
        self.counts["position_sets"] += 1
        self._cycles_since_temp += 1
        if self._cycles_since_temp >= self.settings.temperature_every:
            self._cycles_since_temp = 0
            for f in range(4):
                self.send(ap.request(ap.Cmd.TEMPERATURE, f, device_id=self.settings.device_id))
        return JointState(q=q, v=self._v.copy(), t=t)

    def _difference(self, q: FloatArray, t: float) -> FloatArray:
        """The backward difference of the positions at ``t`` (module docstring) [rad/s]."""
        period = self.settings.period_ms * 1e-3
        h2 = t - self._t_prev
        h2 = h2 if h2 > 0 else period  # a clock that did not advance: one period
        q1 = self._q_prev
        assert q1 is not None
        if self._q_prev2 is None or self.settings.velocity_points == 2:
            return (q - q1) / h2
        h1 = self._t_prev - self._t_prev2
        h1 = h1 if h1 > 0 else period
        q0 = self._q_prev2
        return (
            q * ((2.0 * h2 + h1) / (h2 * (h1 + h2)))
            - q1 * ((h1 + h2) / (h1 * h2))
            + q0 * (h2 / (h1 * (h1 + h2)))
        )

    def send_pwm(self, pwm: FloatArray) -> None:
        """Send 16 PWM counts (clipped to the caps) as the four SET_TORQUE frames."""
        cap = np.asarray(self.settings.pwm_max, dtype=np.int64)
        p = np.clip(np.asarray(pwm, dtype=np.int64), -cap, cap)
        did = self.settings.device_id
        for f in range(4):
            self.send(ap.set_torque(f, p[4 * f : 4 * f + 4], did))
        self.counts["torque_frames"] += 4
        self.pwm_sent = p

    def send_torques(self, tau: FloatArray) -> FloatArray:
        """Send joint torques [N m] (16) as PWM counts; returns the counts sent."""
        pwm = torques_to_pwm(tau, self.settings)
        self.send_pwm(pwm)
        return pwm

    def stop(self) -> None:
        """Zero torques (once :meth:`start` has run), SYSTEM_OFF and the broadcasts off
        (SET_PERIOD 0). Safe to call many times; every call sends SYSTEM_OFF (a send error is
        logged, never raised). A session that never started sends no torque frame."""
        did = self.settings.device_id
        zeros = [ap.set_torque(f, [0, 0, 0, 0], did) for f in range(4)] if self._started else []
        for frame in (
            *zeros,
            ap.system_off(did),
            ap.set_period(0, 0, 0, did),
        ):
            try:
                self.send(frame)
            except HardwareError as exc:  # pragma: no cover - a dead bus at exit
                log.error("Allegro: %s while stopping", exc)
                continue
            if frame.arbitration_id == ap.can_id(ap.Cmd.SYSTEM_OFF, did):
                self.counts["system_off_sent"] += 1
        self.pwm_sent = np.zeros(16, dtype=np.int64)

    def close(self) -> None:
        """:meth:`stop`, then shut the bus down."""
        if self._closed:
            return
        try:
            self.stop()
        finally:
            self._closed = True
            self.bus.shutdown()
