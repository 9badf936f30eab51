"""The Allegro V4 driver on a python-can virtual bus: joint states from the position
broadcast, the velocity estimate, PWM counts, unknown frames and temperatures."""

from __future__ import annotations

import itertools

import can
import numpy as np
import pytest

from qpfinger.exceptions import HardwareError, InputError
from qpfinger.hardware import AllegroCAN, AllegroSettings, open_bus, torques_to_pwm
from qpfinger.hardware import allegro_protocol as ap

_ch = itertools.count()


@pytest.fixture
def pair(request):
    """(driver, the hand's side of the same virtual bus, the driver's clock)."""
    channel = f"driver-test-{next(_ch)}"
    clock = [0.0]
    settings = AllegroSettings(velocity_points=getattr(request, "param", 2))
    drv = AllegroCAN(open_bus("virtual", channel), settings, clock=lambda: clock[0])
    hand = can.Bus(interface="virtual", channel=channel)
    yield drv, hand, clock
    drv.close()
    hand.shutdown()


def _send(bus: can.BusABC, frame: ap.CanFrame) -> None:
    bus.send(can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                         is_extended_id=False))  # fmt: skip


def _positions(bus: can.BusABC, counts: np.ndarray) -> None:
    for f in range(4):
        _send(bus, ap.finger_pose(f, counts[4 * f : 4 * f + 4].astype(np.int64)))


@pytest.mark.parametrize("pair", [2, 3], indirect=True)
def test_velocity_is_the_backward_difference(pair):
    drv, hand, clock = pair
    points = drv.settings.velocity_points
    h = 0.003
    for k in range(6):
        clock[0] = k * h
        c = np.full(16, 2 * k * k + 3 * k)  # counts along a parabola
        _positions(hand, c)
        st = drv.read_state(1.0)
        assert st is not None and st.t == k * h
        np.testing.assert_array_equal(st.q, c * ap.POSITION_COUNT_RAD)
        two_point = (4 * k + 1) * ap.POSITION_COUNT_RAD / h  # (c_k - c_{k-1}) / h
        exact = (4 * k + 3) * ap.POSITION_COUNT_RAD / h
        if k == 0:
            np.testing.assert_array_equal(st.v, 0.0)
        elif k == 1 or points == 2:
            np.testing.assert_allclose(st.v, two_point, rtol=1e-12)
        else:  # exact on a parabola
            np.testing.assert_allclose(st.v, exact, rtol=1e-12)


def test_a_cycle_needs_all_four_fingers_and_other_frames_are_accounted(pair):
    drv, hand, _ = pair
    _send(hand, ap.finger_pose(0, [1, 2, 3, 4]))
    _send(hand, ap.CanFrame(242 << 2, bytes(8)))  # "unknown command 242, len 8"
    _send(hand, ap.CanFrame(ap.can_id(ap.Cmd.FINGER_POSE + 1), bytes(4)))  # a variant
    _send(hand, ap.temperature(2, [40, 41, 42, 43]))
    assert drv.read_state(0.05) is None  # three fingers missing
    assert drv.counts["unknown_frames"] == 2
    assert set(drv.unknown) == {"unknown command 0xf2", "FINGER_POSE with 4 bytes (expected 8)"}
    np.testing.assert_array_equal(drv.temperatures_c[8:12], [40, 41, 42, 43])
    assert not drv.fault
    _positions(hand, np.arange(16))
    st = drv.read_state(1.0)
    assert st is not None
    np.testing.assert_array_equal(st.q[4:], np.arange(4, 16) * ap.POSITION_COUNT_RAD)


def test_over_temperature_sets_the_fault(pair):
    drv, hand, _ = pair
    _send(hand, ap.temperature(3, [40, 71, 42, 43]))
    drv.poll(0.05)
    assert drv.fault.startswith("over_temperature: finger 3 joints at [40, 71, 42, 43]")


def test_torques_become_rounded_capped_pwm_frames(pair):
    drv, hand, _ = pair
    s = AllegroSettings()
    tau = np.zeros(16)
    tau[0], tau[1], tau[12] = 0.1004, -10.0, 0.0004  # 120.48 -> 120, capped, 0.48 -> 0
    pwm = drv.send_torques(tau)
    assert pwm[0] == 120 and pwm[1] == -675 and pwm[12] == 0
    got = [ap.decode(ap.CanFrame(m.arbitration_id, bytes(m.data))) for m in
           (hand.recv(1.0) for _ in range(4))]  # fmt: skip
    assert got[0] == ap.SetTorque(0, (120, -675, 0, 0))
    np.testing.assert_array_equal(torques_to_pwm(np.asarray(s.tau_max) * 2, s), s.pwm_max)
    drv.stop()  # never started: SYSTEM_OFF and SET_PERIOD 0, no torque frame
    kinds = [type(ap.decode(ap.CanFrame(m.arbitration_id, bytes(m.data)))) for m in
             iter(lambda: hand.recv(0.05), None)]  # fmt: skip
    assert kinds == [ap.SystemOff, ap.SetPeriod]


def test_settings_and_a_silent_bus_are_named():
    with pytest.raises(InputError, match=r"velocity_filter must be in \[0, 1\)"):
        AllegroSettings(velocity_filter=1.0)
    with pytest.raises(InputError, match="pwm_max must be 16 caps"):
        AllegroSettings(pwm_max=(1, 2))
    drv = AllegroCAN(open_bus("virtual", "nobody-listens"))
    try:
        with pytest.raises(HardwareError, match="no Allegro hand answered HAND_INFO"):
            drv.probe(timeout=0.05)
    finally:
        drv.close()
