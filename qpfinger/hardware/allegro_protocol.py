"""Allegro Hand V4 CAN protocol: frame identifiers and the codec of every frame type.

The protocol (Wonik Robotics' V4 firmware, as its public drivers define it):

* 1 Mbit/s, standard 11-bit identifiers ``id = (command << 2) | device_id``; the low two bits
  are the hand's device id (0 unless configured with CONFIG), a reply keeps them.
* Commands (data frames the host sends): SYSTEM_ON 0x40 and SYSTEM_OFF 0x41 (no payload),
  SET_TORQUE 0x60 + finger (4 x int16 little-endian PWM counts, joints 0-3 of the finger),
  SET_POSE 0xE0 + finger (4 x int16 position counts), SET_PERIOD 0x81 (3 x uint16
  little-endian periods [ms] of the position, IMU and temperature broadcasts; 0 = off; some
  firmware takes a fourth, the status broadcast), CONFIG 0x68 (6 bytes: device id with bit 7
  set, or the RS-485 baud rate with bit 31 set).
* Requests (remote frames, no payload) and their replies (data frames with the same id):
  HAND_INFO 0x80 (7 bytes: hardware version uint16, firmware version uint16, hand type
  0 right / 1 left, palm temperature [degC], status bits), SERIAL 0x88 (8 ASCII characters),
  FINGER_POSE 0x20 + finger (4 x int16 position counts), IMU 0x30 (roll, pitch, yaw as
  big-endian int16 raw counts), TEMPERATURE 0x38 + finger (4 x uint8 joint temperatures
  [degC]).
* Fingers 0-3 are index, middle, ring, thumb (the project's order, :data:`~qpfinger.types.
  FINGERS`); joints 0-3 of each finger as in the project's joint order.
* Position counts: ``q [deg] = counts * 333.3 / 65536``, i.e. one count is 8.88e-5 rad.

Encoding is strict (a value outside its field raises :class:`~qpfinger.exceptions.InputError`);
decoding never raises: an identifier this codec does not know, or a payload of another length
(a firmware variant), decodes to :class:`UnknownFrame` with the reason, for the driver to count
and log. The codec knows no transport: :class:`CanFrame` is three plain fields, so a ROS 2 node
or any CAN library can carry it.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FloatArray

POSITION_COUNT_RAD = 333.3 / 65536.0 * math.pi / 180.0
"""Joint position of one count [rad] (``counts * 333.3 / 65536`` degrees)."""

N_FINGERS = 4
BITRATE = 1_000_000
"""The hand's CAN bit rate [bit/s]."""


class Cmd(IntEnum):
    """Command codes (the identifier is ``code << 2 | device_id``; per-finger codes add the
    finger index 0-3)."""

    SYSTEM_ON = 0x40
    SYSTEM_OFF = 0x41
    SET_TORQUE = 0x60
    SET_POSE = 0xE0
    SET_PERIOD = 0x81
    CONFIG = 0x68
    HAND_INFO = 0x80
    SERIAL = 0x88
    FINGER_POSE = 0x20
    IMU = 0x30
    TEMPERATURE = 0x38


_PER_FINGER = (Cmd.SET_TORQUE, Cmd.SET_POSE, Cmd.FINGER_POSE, Cmd.TEMPERATURE)


@dataclass(frozen=True)
class CanFrame:
    """One classic CAN frame: 11-bit ``arbitration_id``, up to 8 ``data`` bytes, ``remote``
    (RTR, a request without payload)."""

    arbitration_id: int
    data: bytes = b""
    remote: bool = False


# -- decoded messages -------------------------------------------------------------------------
@dataclass(frozen=True)
class SystemOn:
    """SYSTEM_ON: motors enabled."""


@dataclass(frozen=True)
class SystemOff:
    """SYSTEM_OFF: motors disabled (no torque)."""


@dataclass(frozen=True)
class SetPeriod:
    """SET_PERIOD: broadcast periods [ms] of positions, IMU, temperatures (and status, on
    firmware that takes four fields; None otherwise); 0 switches a broadcast off."""

    position_ms: int
    imu_ms: int
    temperature_ms: int
    status_ms: int | None = None


@dataclass(frozen=True)
class SetTorque:
    """SET_TORQUE of one finger: 4 PWM counts (int16)."""

    finger: int
    pwm: tuple[int, int, int, int]


@dataclass(frozen=True)
class SetPose:
    """SET_POSE of one finger: 4 position counts (int16)."""

    finger: int
    counts: tuple[int, int, int, int]


@dataclass(frozen=True)
class Config:
    """CONFIG: a new device id (0-3), or an RS-485 baud rate [bit/s]; the other is None."""

    device_id: int | None = None
    rs485_baudrate: int | None = None


@dataclass(frozen=True)
class Request:
    """A remote frame asking for ``cmd`` (HAND_INFO, SERIAL, FINGER_POSE, IMU, TEMPERATURE);
    ``index`` is the finger of per-finger requests, 0 otherwise."""

    cmd: Cmd
    index: int = 0


@dataclass(frozen=True)
class FingerPose:
    """FINGER_POSE reply: the finger's 4 joint positions in counts (int16)."""

    finger: int
    counts: tuple[int, int, int, int]

    @property
    def radians(self) -> FloatArray:
        """The 4 joint positions [rad]."""
        return np.asarray(self.counts, dtype=float) * POSITION_COUNT_RAD


@dataclass(frozen=True)
class HandInfo:
    """HAND_INFO reply: hardware and firmware versions (e.g. 0x0402: major 4), hand type,
    palm temperature [degC] and status bits (bit 0 servo on, bit 1 temperature fault; the
    other bits differ between firmware versions and are kept raw)."""

    hardware_version: int
    firmware_version: int
    left: bool
    temperature_c: int
    status: int

    @property
    def major_version(self) -> int:
        """The hand's major version (4 for a V4 hand): the high byte of the hardware version."""
        return self.hardware_version >> 8

    @property
    def servo_on(self) -> bool:
        return bool(self.status & 0x01)

    @property
    def temperature_fault(self) -> bool:
        return bool(self.status & 0x02)


@dataclass(frozen=True)
class Serial:
    """SERIAL reply: the hand's serial number (8 ASCII characters, NULs stripped)."""

    serial: str


@dataclass(frozen=True)
class Temperature:
    """TEMPERATURE reply: the 4 joint temperatures of one finger [degC]."""

    finger: int
    celsius: tuple[int, int, int, int]


@dataclass(frozen=True)
class Imu:
    """IMU reply: roll, pitch, yaw in the firmware's raw counts (the scale is not published)."""

    roll: int
    pitch: int
    yaw: int


@dataclass(frozen=True)
class UnknownFrame:
    """A frame this codec does not know or whose payload differs from the V4 definitions."""

    arbitration_id: int
    data: bytes
    remote: bool
    reason: str


Message = (
    SystemOn | SystemOff | SetPeriod | SetTorque | SetPose | Config | Request | FingerPose
    | HandInfo | Serial | Temperature | Imu | UnknownFrame
)  # fmt: skip


# -- identifiers ------------------------------------------------------------------------------
def can_id(code: int, device_id: int = 0) -> int:
    """The 11-bit identifier ``(code << 2) | device_id``."""
    if not 0 <= device_id <= 3:
        raise InputError(f"Allegro device id must be 0-3, got {device_id}")
    if not 0 <= code <= 0x1FF:
        raise InputError(f"Allegro command code must be 0x000-0x1FF, got {code:#x}")
    return (code << 2) | device_id


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(command code, device id) of an identifier."""
    return arbitration_id >> 2, arbitration_id & 0x3


def _finger(finger: int) -> int:
    if not 0 <= finger < N_FINGERS:
        raise InputError(
            f"Allegro finger index must be 0-3 (index, middle, ring, thumb), got {finger}"
        )
    return finger


def _int16x4(name: str, values: object) -> tuple[int, int, int, int]:
    arr = np.asarray(values)
    if arr.shape != (4,) or not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{name} must be 4 integers, got {values!r}")
    if arr.min() < -32768 or arr.max() > 32767:
        raise InputError(f"{name} must fit int16 (-32768..32767), got {arr.tolist()}")
    return tuple(int(x) for x in arr)  # type: ignore[return-value]


# -- encoders: host -> hand -------------------------------------------------------------------
def system_on(device_id: int = 0) -> CanFrame:
    """SYSTEM_ON (motors enabled)."""
    return CanFrame(can_id(Cmd.SYSTEM_ON, device_id))


def system_off(device_id: int = 0) -> CanFrame:
    """SYSTEM_OFF (motors disabled)."""
    return CanFrame(can_id(Cmd.SYSTEM_OFF, device_id))


def set_period(
    position_ms: int, imu_ms: int = 0, temperature_ms: int = 0, device_id: int = 0
) -> CanFrame:
    """SET_PERIOD: broadcast periods [ms] (uint16 each; 0 = off), 6 bytes as the V4 driver
    sends them. ``set_period(3)`` starts the 333 Hz position broadcast, ``set_period(0)``
    stops every broadcast."""
    vals = (position_ms, imu_ms, temperature_ms)
    if any(not isinstance(v, int) or not 0 <= v <= 0xFFFF for v in vals):
        raise InputError(f"SET_PERIOD periods must be integers 0..65535 ms, got {vals}")
    return CanFrame(can_id(Cmd.SET_PERIOD, device_id), struct.pack("<3H", *vals))


def set_torque(finger: int, pwm: object, device_id: int = 0) -> CanFrame:
    """SET_TORQUE of ``finger``: 4 int16 PWM counts, little-endian."""
    vals = _int16x4("SET_TORQUE pwm", pwm)
    return CanFrame(can_id(Cmd.SET_TORQUE + _finger(finger), device_id), struct.pack("<4h", *vals))


def set_pose(finger: int, counts: object, device_id: int = 0) -> CanFrame:
    """SET_POSE of ``finger``: 4 int16 position counts, little-endian."""
    vals = _int16x4("SET_POSE counts", counts)
    return CanFrame(can_id(Cmd.SET_POSE + _finger(finger), device_id), struct.pack("<4h", *vals))


def config_device_id(new_id: int, device_id: int = 0) -> CanFrame:
    """CONFIG: give the hand the device id ``new_id`` (0-3)."""
    if not 0 <= new_id <= 3:
        raise InputError(f"new Allegro device id must be 0-3, got {new_id}")
    return CanFrame(can_id(Cmd.CONFIG, device_id), bytes([new_id | 0x80, 0, 0, 0, 0, 0]))


def config_rs485_baudrate(baudrate: int, device_id: int = 0) -> CanFrame:
    """CONFIG: set the hand's internal RS-485 baud rate [bit/s] (bit 31 marks the field)."""
    if not 0 < baudrate < 1 << 31:
        raise InputError(f"RS-485 baud rate must be 1..2^31-1 bit/s, got {baudrate}")
    body = struct.pack("<I", baudrate | 0x8000_0000)
    return CanFrame(can_id(Cmd.CONFIG, device_id), b"\x00" + body + b"\x00")


def request(cmd: Cmd, index: int = 0, device_id: int = 0) -> CanFrame:
    """The remote frame asking for ``cmd`` (of finger ``index`` for FINGER_POSE and
    TEMPERATURE)."""
    if cmd not in (Cmd.HAND_INFO, Cmd.SERIAL, Cmd.FINGER_POSE, Cmd.IMU, Cmd.TEMPERATURE):
        raise InputError(
            f"cannot request {cmd.name}; valid: HAND_INFO, SERIAL, FINGER_POSE, IMU, TEMPERATURE"
        )
    code = int(cmd) + (_finger(index) if cmd in _PER_FINGER else 0)
    return CanFrame(can_id(code, device_id), b"", remote=True)


# -- encoders: hand -> host (the replies; a simulated hand plays them) -----------------------
def finger_pose(finger: int, counts: object, device_id: int = 0) -> CanFrame:
    """FINGER_POSE reply of ``finger``: 4 int16 position counts, little-endian."""
    vals = _int16x4("FINGER_POSE counts", counts)
    return CanFrame(can_id(Cmd.FINGER_POSE + _finger(finger), device_id), struct.pack("<4h", *vals))


def position_counts(q: FloatArray) -> FloatArray:
    """Joint positions [rad] to the nearest position counts (as floats)."""
    return np.rint(np.asarray(q, dtype=float) / POSITION_COUNT_RAD)


def hand_info(info: HandInfo, device_id: int = 0) -> CanFrame:
    """HAND_INFO reply (7 bytes)."""
    data = struct.pack(
        "<HHBBB", info.hardware_version, info.firmware_version, int(info.left),
        info.temperature_c, info.status,
    )  # fmt: skip
    return CanFrame(can_id(Cmd.HAND_INFO, device_id), data)


def serial(text: str, device_id: int = 0) -> CanFrame:
    """SERIAL reply: ``text`` as 8 ASCII bytes (NUL-padded)."""
    raw = text.encode("ascii")
    if len(raw) > 8:
        raise InputError(f"an Allegro serial has at most 8 ASCII characters, got {text!r}")
    return CanFrame(can_id(Cmd.SERIAL, device_id), raw.ljust(8, b"\x00"))


def temperature(finger: int, celsius: object, device_id: int = 0) -> CanFrame:
    """TEMPERATURE reply of ``finger``: 4 joint temperatures [degC] as uint8."""
    vals = [int(c) for c in np.asarray(celsius).reshape(-1)]
    if len(vals) != 4 or min(vals) < 0 or max(vals) > 255:
        raise InputError(f"TEMPERATURE needs 4 integers 0..255 degC, got {vals}")
    return CanFrame(can_id(Cmd.TEMPERATURE + _finger(finger), device_id), bytes(vals))


def imu(roll: int, pitch: int, yaw: int, device_id: int = 0) -> CanFrame:
    """IMU reply: roll, pitch, yaw raw counts as big-endian int16."""
    return CanFrame(can_id(Cmd.IMU, device_id), struct.pack(">3h", roll, pitch, yaw))


# -- decoder ----------------------------------------------------------------------------------
def decode(frame: CanFrame) -> Message:
    """The message a frame carries (either direction); :class:`UnknownFrame` for an
    identifier or payload the V4 definitions do not have. Never raises."""
    fid, data, remote = frame.arbitration_id, bytes(frame.data), frame.remote
    code, _ = split_id(fid)

    def unknown(reason: str) -> UnknownFrame:
        return UnknownFrame(fid, data, remote, reason)

    base, idx = code, 0
    for c in _PER_FINGER:
        if c <= code < c + N_FINGERS:
            base, idx = int(c), code - int(c)
            break
    try:
        cmd = Cmd(base)
    except ValueError:
        return unknown(f"unknown command {code:#04x}, len {len(data)}")
    if remote:
        if cmd in (Cmd.HAND_INFO, Cmd.SERIAL, Cmd.FINGER_POSE, Cmd.IMU, Cmd.TEMPERATURE):
            return Request(cmd, idx)
        return unknown(f"remote frame of command {cmd.name}")
    n = len(data)

    def need(*lengths: int) -> UnknownFrame | None:
        if n in lengths:
            return None
        return unknown(f"{cmd.name} with {n} bytes (expected {' or '.join(map(str, lengths))})")

    bad = {
        Cmd.SYSTEM_ON: need(0), Cmd.SYSTEM_OFF: need(0), Cmd.SET_PERIOD: need(6, 8),
        Cmd.SET_TORQUE: need(8), Cmd.SET_POSE: need(8), Cmd.CONFIG: need(6),
        Cmd.HAND_INFO: need(7), Cmd.SERIAL: need(8), Cmd.FINGER_POSE: need(8),
        Cmd.IMU: need(6), Cmd.TEMPERATURE: need(4),
    }[cmd]  # fmt: skip
    if bad is not None:
        return bad
    if cmd is Cmd.SYSTEM_ON:
        return SystemOn()
    if cmd is Cmd.SYSTEM_OFF:
        return SystemOff()
    if cmd is Cmd.SET_PERIOD:
        if n == 8:
            return SetPeriod(*struct.unpack("<4H", data))
        return SetPeriod(*struct.unpack("<3H", data))
    if cmd is Cmd.SET_TORQUE:
        return SetTorque(idx, struct.unpack("<4h", data))
    if cmd is Cmd.SET_POSE:
        return SetPose(idx, struct.unpack("<4h", data))
    if cmd is Cmd.CONFIG:
        if data[0] & 0x80:
            return Config(device_id=data[0] & 0x03)
        (word,) = struct.unpack("<I", data[1:5])
        if word & 0x8000_0000:
            return Config(rs485_baudrate=word & 0x7FFF_FFFF)
        return unknown("CONFIG with neither the device-id nor the baud-rate flag")
    if cmd is Cmd.HAND_INFO:
        hw, fw, left, temp, status = struct.unpack("<HHBBB", data)
        return HandInfo(hw, fw, bool(left), temp, status)
    if cmd is Cmd.SERIAL:
        return Serial(data.rstrip(b"\x00").decode("ascii", errors="replace"))
    if cmd is Cmd.FINGER_POSE:
        return FingerPose(idx, struct.unpack("<4h", data))
    if cmd is Cmd.IMU:
        return Imu(*struct.unpack(">3h", data))
    return Temperature(idx, tuple(data))  # type: ignore[arg-type]
