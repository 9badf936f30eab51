"""Simulated devices that speak the real protocols: an Allegro Hand V4 on a python-can bus,
its firmware stepping the MuJoCo world, and a Xela server on 127.0.0.1 streaming the
simulated uSkin in the server's JSON.

They play the devices against the real drivers (:mod:`qpfinger.hardware`), reusing the
drivers' protocol codecs; nothing here is a stand-in for python-can or websockets.

The simulated Allegro's firmware (:class:`SimulatedAllegro`) keeps the world side of the
direct simulation's loop (:func:`~qpfinger.simulation.runner.run_episode`), step for step:

1. at the start of a cycle (every ``period_ms``): the sensor is advanced, a frame that has
   arrived is handed to the Xela server (its ``received`` time has come), the four
   FINGER_POSE frames of the joint positions (rounded to counts) are sent;
2. the motor torques are the last SET_TORQUE counts divided by ``torque_to_pwm`` (zero while
   the motors are off: before SYSTEM_ON, after SYSTEM_OFF);
3. the physics steps one period, the sensor sampling when due.

``mode = "lockstep"``: a cycle starts when the four SET_TORQUE frames of the previous one have
arrived (the simulation waits for the controller, as the direct runner does);
``mode = "realtime"``: a cycle starts every period on the wall clock, with whatever torques
have arrived (a late controller's torques apply one cycle late, as on the hand).

Faults a test injects at the device's edge: :meth:`SimulatedAllegro.inject_unknown` (a frame
of a command the V4 definitions do not have), :meth:`SimulatedAllegro.silence` (no position
frames for a while), :meth:`SimulatedAllegro.pause_xela` (no tactile frames for a while),
:attr:`SimulatedAllegro.joint_temperature_c` (the TEMPERATURE replies);
:meth:`FakeXelaServer.drop_clients` (a disconnect), :meth:`FakeXelaServer.send_raw` (a
malformed message).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from qpfinger.hand.hand_model import HandModel
from qpfinger.hardware import allegro_protocol as ap
from qpfinger.hardware.allegro_can import AllegroSettings
from qpfinger.hardware.xela_mapping import XelaMapping
from qpfinger.hardware.xela_protocol import routine_message, welcome_message
from qpfinger.scenario.schema import Scenario
from qpfinger.simulation.runner import sensor_settings
from qpfinger.simulation.scenario_world import EpisodeSetup, build_episode
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import XelaSensor
from qpfinger.types import FloatArray, TactileFrame

log = logging.getLogger(__name__)

Mode = Literal["lockstep", "realtime"]


class FakeXelaServer:
    """A Xela server on 127.0.0.1 (a free port) that streams what it is given.

    Args:
        mapping: where each fingertip's taxels sit in the server's one sensor.
        version: the server version whose JSON it speaks (1.7.6, 1.7.7, 1.8, or any string:
            a server of another version).
        model: the sensor model it reports.
        host: the address to bind (127.0.0.1).
    """

    def __init__(
        self, mapping: XelaMapping, version: str = "1.7.6", model: str = "XR23AHRCPP",
        host: str = "127.0.0.1", taxels: int | None = None,
    ) -> None:  # fmt: skip
        self.mapping = mapping
        self.version = version
        self.model = model
        self.host = host
        self.taxels = mapping.server_taxels if taxels is None else taxels
        self.last_sent = 0
        self.sent = 0
        self.connections = 0
        self._clients: set[Any] = set()
        self._lock = threading.Lock()
        self._current = self._encode(0, 0.0, {})
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._refuse_until = -math.inf
        self.url = ""

    def _encode(self, number: int, t: float, frames: dict[str, TactileFrame]) -> str:
        raw = np.full((self.taxels, 3), self.mapping.zero)
        for f, fr in frames.items():
            idx = self.mapping.fingers.get(f)
            if idx is not None and self.taxels == self.mapping.server_taxels:
                raw[idx] = fr.counts * self.mapping.axis_sign + self.mapping.zero
        raw = np.clip(np.rint(raw), 0, 0xFFFF)
        sensor = {"sensor": self.mapping.sensor, "model": self.model, "raw": raw,
                  "calibrated": None, "temp": 25.0}  # fmt: skip
        version = self.version if self.version in ("1.7.6", "1.7.7", "1.8") else "1.7.6"
        return routine_message(number, t, [sensor], version)

    def _handler(self, conn: Any) -> None:
        if time.monotonic() < self._refuse_until:  # down: a connection is closed at once
            conn.close()
            return
        try:
            conn.send(welcome_message(self.version))
            with self._lock:
                conn.send(self._current)
                self._clients.add(conn)
                self.connections += 1
            for _ in conn:  # the client sends nothing; this returns when it closes
                pass
        except Exception:  # a client gone mid-send
            pass
        finally:
            with self._lock:
                self._clients.discard(conn)

    def start(self) -> str:
        """Serve on a free port; returns the URL ``ws://127.0.0.1:PORT``."""
        from websockets.sync.server import serve

        self._server = serve(self._handler, self.host, 0, compression=None)
        port = self._server.socket.getsockname()[1]
        self.url = f"ws://{self.host}:{port}"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True,
                                        name="fake-xela-server")  # fmt: skip
        self._thread.start()
        return self.url

    def stop(self) -> None:
        """Close every client and stop serving."""
        if self._server is not None:
            self.drop_clients()
            self._server.shutdown()
            self._server = None
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _broadcast(self, text: str) -> None:
        for c in list(self._clients):
            try:
                c.send(text)
            except Exception:
                self._clients.discard(c)

    def publish(self, frames: dict[str, TactileFrame], server_time: float) -> int:
        """Stream one routine frame of the given fingertips' counts; returns its number."""
        with self._lock:
            self.last_sent += 1
            self._current = self._encode(self.last_sent, server_time, frames)
            self._broadcast(self._current)
            self.sent += 1
            return self.last_sent

    def send_raw(self, text: str) -> None:
        """Send ``text`` as it is to every client (a malformed message)."""
        with self._lock:
            self._broadcast(text)

    def drop_clients(self, refuse_for: float = 0.0) -> None:
        """Close every client's connection; they may reconnect, after ``refuse_for`` [s] of
        wall-clock time during which every new connection is closed at once."""
        self._refuse_until = time.monotonic() + refuse_for
        with self._lock:
            clients = list(self._clients)
            self._clients.clear()
        for c in clients:
            c.close()


@dataclass(frozen=True)
class HandIdentity:
    """What the simulated hand answers to HAND_INFO and SERIAL."""

    hardware_version: int = 0x0402
    firmware_version: int = 0x0406
    serial: str = "SIM00001"
    palm_temperature_c: int = 30


@dataclass
class _Cycle:
    pwm: dict[int, tuple[int, int, int, int]] = field(default_factory=dict)


class SimulatedAllegro:
    """An Allegro Hand V4 on a python-can bus, its firmware stepping the MuJoCo world of a
    scenario (see the module docstring).

    Args:
        scenario: the scenario whose world it steps (object, start, sensor).
        hand: the hand model (geometry of the scenario's world).
        channel: the CAN channel the device listens on (the driver opens another bus on the
            same channel).
        xela: the Xela server that streams the fingertip's frames (None: no tactile stream).
        mode: ``"lockstep"`` or ``"realtime"``.
        settings: the driver settings it mirrors (torque_to_pwm).
        identity: HAND_INFO / SERIAL answers.
        interface: the python-can interface (``virtual``: in this process; ``udp_multicast``:
            across processes).
    """

    def __init__(
        self, scenario: Scenario, hand: HandModel, channel: str,
        xela: FakeXelaServer | None = None,
        mode: Mode = "lockstep", settings: AllegroSettings | None = None,
        identity: HandIdentity | None = None, interface: str = "virtual",
    ) -> None:  # fmt: skip
        import can

        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown device mode {mode!r}; valid: lockstep, realtime")
        self.scenario = scenario
        self.bus = can.Bus(interface=interface, channel=channel)
        self.xela = xela
        self.mode = mode
        self.settings = settings or AllegroSettings()
        self.identity = identity or HandIdentity()
        self.setup: EpisodeSetup = build_episode(scenario, hand)
        self.world = self.setup.world
        layout = TaxelLayout.load(scenario.finger, description=hand.description)
        self.sensor = XelaSensor(layout, sensor_settings(scenario))
        self.world.reset(self.setup.q_start)
        dt = self.world.timestep
        self.steps_per_tick = max(1, round(1.0 / (scenario.control.control_hz * dt)))
        self.period_ms = 0
        self.motors_on = False
        self.joint_temperature_c = np.full(16, 35, dtype=int)
        self.counts: dict[str, int] = {"cycles": 0, "torque_sets": 0, "system_off": 0,
                                       "system_on": 0, "unknown_received": 0}  # fmt: skip
        self.pwm_log: list[tuple[float, np.ndarray]] = []
        self.system_off_times: list[float] = []
        self._tau = np.zeros(16)
        self._cycle = _Cycle()
        self._latest: TactileFrame | None = None
        self._p_tip, self._R_tip = self.world.tip_pose(scenario.finger)
        self._silent_until = -1.0
        self._xela_silent_until = -1.0
        self._unknown_pending = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._wall0 = 0.0

    # -- fault injection ----------------------------------------------------------------------
    def inject_unknown(self, n: int = 1) -> None:
        """Send ``n`` frames of command 0xF2 (8 bytes), unknown to the V4 definitions, with
        the next cycle's positions."""
        self._unknown_pending += n

    def pause_xela(self, duration: float) -> None:
        """Stream no tactile frame for ``duration`` [s] of simulated time from now."""
        self._xela_silent_until = self.world.time + duration

    def silence(self, duration: float) -> None:
        """Send no position frames for ``duration`` [s] of simulated time from now."""
        self._silent_until = self.world.time + duration

    @property
    def time(self) -> float:
        """The simulated time [s]."""
        return float(self.world.time)

    # -- firmware -----------------------------------------------------------------------------
    def _send(self, frame: ap.CanFrame) -> None:
        import can

        self.bus.send(can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                                  is_extended_id=False))  # fmt: skip

    def _sensor_step(self, t: float, is_tick: bool) -> None:
        """The direct runner's sensor call at physics step time ``t``."""
        s = self.sensor
        due = t >= s.next_sample_time - 1e-9
        if not (due or is_tick):
            return
        if due:
            cs = self.world.contacts(self.scenario.finger)
            self._p_tip, self._R_tip = self.world.tip_pose(self.scenario.finger)
            latest = s.update(t, cs, self._p_tip, self._R_tip)
        else:
            latest = s.update(t, [], self._p_tip, self._R_tip)
        if latest is not None and latest is not self._latest:
            self._latest = latest
            if self.xela is not None and t >= self._xela_silent_until - 1e-12:
                stamp = latest.timestamp
                if self.mode == "realtime":  # a real server stamps its Unix time
                    stamp = time.time() - (t - latest.timestamp)
                self.xela.publish({self.scenario.finger: latest}, stamp)

    def _begin_cycle(self) -> None:
        """Start of a cycle: the sensor at the tick, then the positions on the bus."""
        t = self.world.time
        self._sensor_step(t, True)
        if self._unknown_pending:
            for _ in range(self._unknown_pending):
                self._send(ap.CanFrame(0xF2 << 2, bytes(range(1, 9))))
            self._unknown_pending = 0
        if t < self._silent_until - 1e-12:
            return
        q = self.world.joint_state().q
        counts = np.clip(ap.position_counts(q), -32768, 32767).astype(np.int64)
        for f in range(4):
            self._send(ap.finger_pose(f, counts[4 * f : 4 * f + 4]))

    def _step_period(self) -> None:
        """Apply the motor torques and step one period (sensor sampling when due)."""
        self.world.set_torques(self._tau if self.motors_on else np.zeros(16))
        for k in range(self.steps_per_tick):
            if k:
                self._sensor_step(self.world.time, False)
            self.world.step_physics()
        self.counts["cycles"] += 1

    def _handle(self, frame: ap.CanFrame) -> bool:
        """Act on one host frame; True when a cycle's four SET_TORQUE frames are complete."""
        m = ap.decode(frame)
        did = self.settings.device_id
        if isinstance(m, ap.SetTorque):
            self._cycle.pwm[m.finger] = m.pwm
            if len(self._cycle.pwm) == 4:
                pwm = np.concatenate([self._cycle.pwm[f] for f in range(4)]).astype(np.int64)
                self._cycle = _Cycle()
                self._tau = pwm / self.settings.torque_to_pwm
                self.pwm_log.append((self.world.time, pwm))
                self.counts["torque_sets"] += 1
                return True
        elif isinstance(m, ap.SystemOn):
            self.motors_on = True
            self.counts["system_on"] += 1
        elif isinstance(m, ap.SystemOff):
            self.motors_on = False
            self._tau = np.zeros(16)
            self.counts["system_off"] += 1
            self.system_off_times.append(self.world.time)
            self.world.set_torques(np.zeros(16))
        elif isinstance(m, ap.SetPeriod):
            first = self.period_ms == 0 and m.position_ms > 0
            self.period_ms = m.position_ms
            if first and self.mode == "lockstep":
                self._begin_cycle()
        elif isinstance(m, ap.Request):
            if m.cmd is ap.Cmd.HAND_INFO:
                i = self.identity
                status = int(self.motors_on) | (0x02 if i.palm_temperature_c > 100 else 0)
                self._send(
                    ap.hand_info(
                        ap.HandInfo(
                            i.hardware_version,
                            i.firmware_version,
                            False,
                            i.palm_temperature_c,
                            status,
                        ),
                        did,
                    )
                )
            elif m.cmd is ap.Cmd.SERIAL:
                self._send(ap.serial(self.identity.serial, did))
            elif m.cmd is ap.Cmd.TEMPERATURE:
                c = self.joint_temperature_c[4 * m.index : 4 * m.index + 4]
                self._send(ap.temperature(m.index, np.clip(c, 0, 255), did))
            elif m.cmd is ap.Cmd.IMU:
                self._send(ap.imu(0, 0, 0, did))
        elif isinstance(m, ap.UnknownFrame):
            self.counts["unknown_received"] += 1
        return False

    def _recv(self, timeout: float) -> ap.CanFrame | None:
        msg = self.bus.recv(timeout)
        if msg is None or msg.is_error_frame:
            return None
        return ap.CanFrame(int(msg.arbitration_id), bytes(msg.data), bool(msg.is_remote_frame))

    def _run_lockstep(self) -> None:
        while not self._stop.is_set():
            f = self._recv(0.05)
            if f is None:
                continue
            with self._lock:
                if self._handle(f) and self.period_ms > 0:
                    self._step_period()
                    self._begin_cycle()

    def _run_realtime(self) -> None:
        period = self.steps_per_tick * self.world.timestep
        next_cycle = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if self.period_ms == 0:  # no broadcast yet: answer requests
                next_cycle = now + period
                f = self._recv(0.002)
                if f is not None:
                    with self._lock:
                        self._handle(f)
                continue
            if now >= next_cycle:
                with self._lock:
                    self._step_period()
                    self._begin_cycle()
                next_cycle += period
                if next_cycle < now - period:  # fell far behind: the next slot from now
                    next_cycle = now + period
                continue
            f = self._recv(max(0.0, min(next_cycle - time.monotonic(), 0.002)))
            if f is not None:
                with self._lock:
                    self._handle(f)

    def start(self) -> None:
        """Run the firmware in a background thread."""
        target = self._run_lockstep if self.mode == "lockstep" else self._run_realtime
        self._wall0 = time.monotonic()
        self._thread = threading.Thread(target=target, daemon=True, name="simulated-allegro")
        self._thread.start()

    def stop(self) -> None:
        """Stop the firmware (the frames already on the bus are still read: a SYSTEM_OFF
        sent just before counts) and shut its bus down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            while (f := self._recv(0.0)) is not None:
                self._handle(f)
        self.bus.shutdown()

    def joint_positions(self) -> FloatArray:
        """The world's joint positions now [rad] (16)."""
        with self._lock:
            return self.world.joint_state().q
