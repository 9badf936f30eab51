"""Allegro V4 CAN codec against hand-written frames.

The byte strings are those of the public V4 drivers' definitions (Wonik Robotics'
allegro_hand_ros_v4 candef.h / pcan.cpp / AllegroHandDrv.cpp) and of a candump of a V4 hand
published with a public python-can driver: ids ``cmd << 2``, little-endian int16 payloads.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpfinger.exceptions import InputError
from qpfinger.hardware import allegro_protocol as ap


def frame(hex_id: str, hex_data: str = "", remote: bool = False) -> ap.CanFrame:
    return ap.CanFrame(int(hex_id, 16), bytes.fromhex(hex_data), remote)


def test_identifiers_are_command_shifted_by_two_plus_device_id():
    assert ap.can_id(ap.Cmd.SET_TORQUE) == 0x180
    assert ap.can_id(ap.Cmd.FINGER_POSE + 3, device_id=2) == 0x08E
    assert ap.split_id(0x08E) == (0x23, 2)
    with pytest.raises(InputError, match=r"0-3"):
        ap.can_id(ap.Cmd.SYSTEM_ON, device_id=4)


def test_system_on_off():
    assert ap.system_on() == frame("100")
    assert ap.system_off() == frame("104")
    assert isinstance(ap.decode(frame("100")), ap.SystemOn)
    assert isinstance(ap.decode(frame("104")), ap.SystemOff)


def test_set_period_three_ms_and_off():
    assert ap.set_period(3, 0, 0) == frame("204", "030000000000")
    assert ap.set_period(0) == frame("204", "000000000000")
    assert ap.decode(frame("204", "030000000000")) == ap.SetPeriod(3, 0, 0)
    # a firmware variant with the fourth (status) field
    assert ap.decode(frame("204", "0300000000000A00")) == ap.SetPeriod(3, 0, 0, 10)
    with pytest.raises(InputError, match=r"0\.\.65535"):
        ap.set_period(-1)


def test_set_torque_matches_the_hand_dump():
    # candump: 180 [8] 02 00 CB 00 42 00 25 00 / 18C [8] 58 02 05 00 8D FF FA FF
    assert ap.set_torque(0, [2, 203, 66, 37]) == frame("180", "0200CB0042002500")
    assert ap.set_torque(3, [600, 5, -115, -6]) == frame("18C", "580205008DFFFAFF")
    assert ap.decode(frame("18C", "580205008DFFFAFF")) == ap.SetTorque(3, (600, 5, -115, -6))
    with pytest.raises(InputError, match="int16"):
        ap.set_torque(1, [40000, 0, 0, 0])
    with pytest.raises(InputError, match="4 integers"):
        ap.set_torque(1, [0.5, 0, 0, 0])
    with pytest.raises(InputError, match="finger index"):
        ap.set_torque(4, [0, 0, 0, 0])


def test_set_pose():
    assert ap.set_pose(1, [1, -1, 256, 0]) == frame("384", "0100FFFF00010000")
    assert ap.decode(frame("384", "0100FFFF00010000")) == ap.SetPose(1, (1, -1, 256, 0))


def test_finger_pose_request_and_reply_match_the_hand_dump():
    assert ap.request(ap.Cmd.FINGER_POSE, 0) == frame("080", remote=True)
    assert ap.request(ap.Cmd.FINGER_POSE, 3) == frame("08C", remote=True)
    assert ap.decode(frame("084", remote=True)) == ap.Request(ap.Cmd.FINGER_POSE, 1)
    # candump: 080 [8] CA FD BD FE 90 FF CE FF / 08C [8] 34 0A EF FF AF 00 FC FF
    m = ap.decode(frame("080", "CAFDBDFE90FFCEFF"))
    assert m == ap.FingerPose(0, (-566, -323, -112, -50))
    assert ap.decode(frame("08C", "340AEFFFAF00FCFF")) == ap.FingerPose(3, (2612, -17, 175, -4))
    assert ap.finger_pose(3, [2612, -17, 175, -4]) == frame("08C", "340AEFFFAF00FCFF")
    # counts * 333.3 / 65536 degrees
    assert isinstance(m, ap.FingerPose)
    np.testing.assert_allclose(m.radians[0], -566 * 333.3 / 65536 * math.pi / 180, rtol=1e-15)


def test_hand_info_matches_the_hand_dump():
    assert ap.request(ap.Cmd.HAND_INFO) == frame("200", remote=True)
    # candump: 200 [7] 02 04 06 04 00 3C 05
    m = ap.decode(frame("200", "02040604003C05"))
    assert m == ap.HandInfo(0x0402, 0x0406, False, 60, 0x05)
    assert isinstance(m, ap.HandInfo)
    assert m.major_version == 4 and m.servo_on and not m.temperature_fault
    assert ap.hand_info(m) == frame("200", "02040604003C05")


def test_serial():
    assert ap.request(ap.Cmd.SERIAL) == frame("220", remote=True)
    assert ap.serial("A1234567") == frame("220", "4131323334353637")
    assert ap.decode(frame("220", "4131320000000000")) == ap.Serial("A12")
    with pytest.raises(InputError, match="8 ASCII"):
        ap.serial("123456789")


def test_temperature_matches_the_hand_dump():
    assert ap.request(ap.Cmd.TEMPERATURE, 0) == frame("0E0", remote=True)
    # candump: 0E0 [4] 2B 2A 29 25 / 0EC [4] 30 26 24 F6
    assert ap.decode(frame("0E0", "2B2A2925")) == ap.Temperature(0, (43, 42, 41, 37))
    assert ap.decode(frame("0EC", "302624F6")) == ap.Temperature(3, (48, 38, 36, 246))
    assert ap.temperature(0, [43, 42, 41, 37]) == frame("0E0", "2B2A2925")


def test_imu():
    assert ap.request(ap.Cmd.IMU) == frame("0C0", remote=True)
    # the V4 driver prints data[0] as the high byte of roll
    assert ap.imu(1, -2, 300) == frame("0C0", "0001FFFE012C")
    assert ap.decode(frame("0C0", "0001FFFE012C")) == ap.Imu(1, -2, 300)


def test_config():
    # command_set_device_id: data[0] = did | 0x80, 6 bytes
    assert ap.config_device_id(2) == frame("1A0", "820000000000")
    assert ap.decode(frame("1A0", "820000000000")) == ap.Config(device_id=2)
    # command_set_rs485_baudrate: data[1..4] little-endian, bit 31 set
    assert ap.config_rs485_baudrate(1_000_000) == frame("1A0", "0040420F8000")
    assert ap.decode(frame("1A0", "0040420F8000")) == ap.Config(rs485_baudrate=1_000_000)


def test_unknown_frames_and_variants_decode_without_raising():
    # "unknown command 242, len 8" of a newer firmware
    m = ap.decode(frame(f"{242 << 2:03X}", "0102030405060708"))
    assert isinstance(m, ap.UnknownFrame) and "0xf2" in m.reason and "len 8" in m.reason
    short = ap.decode(frame("080", "CAFDBDFE"))
    assert isinstance(short, ap.UnknownFrame) and "FINGER_POSE with 4 bytes" in short.reason
    assert isinstance(ap.decode(frame("180", remote=True)), ap.UnknownFrame)


def test_every_encoder_round_trips_through_the_decoder():
    frames = [
        ap.system_on(1), ap.system_off(1), ap.set_period(3, 10, 100, 1),
        ap.set_torque(2, [-32768, 32767, 0, 1], 1), ap.set_pose(0, [5, 6, 7, 8], 1),
        ap.config_device_id(3, 1), ap.config_rs485_baudrate(9600, 1),
        ap.finger_pose(1, [1, 2, 3, 4], 1), ap.hand_info(ap.HandInfo(0x0402, 1, True, 30, 3), 1),
        ap.serial("X", 1), ap.temperature(2, [1, 2, 3, 4], 1), ap.imu(-1, 0, 1, 1),
        *(ap.request(c, 2, 1) for c in (ap.Cmd.FINGER_POSE, ap.Cmd.TEMPERATURE)),
        ap.request(ap.Cmd.HAND_INFO, device_id=1),
    ]  # fmt: skip
    for f in frames:
        assert not isinstance(ap.decode(f), ap.UnknownFrame), f
        assert ap.split_id(f.arbitration_id)[1] == 1
