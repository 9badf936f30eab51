"""Tests of the tactile stream health monitor (qpfinger.tactile.sensor_monitor)."""

from __future__ import annotations

import math
import statistics
from collections import deque

import numpy as np
import pytest

from qpfinger.hand import HandDescription
from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor
from qpfinger.tactile.sensor_monitor import SensorMonitor, _frame_kernel
from qpfinger.types import TactileFrame

N_TAXELS = 30
PERIOD = 1.0 / 150.0


def frame(k: int, counts: np.ndarray | list[list[float]], age: float = 0.0) -> TactileFrame:
    """The k-th frame of a stream, taken ``age`` before the tick that checks it."""
    t = k * PERIOD
    return TactileFrame(timestamp=t - age, finger="index", counts=counts, received=t)


def reference_noisy(stream: list[np.ndarray], monitor: SensorMonitor) -> list[bool]:
    """The ``noisy`` decision on each frame of a finite, unsaturated stream, recomputed with
    np.linalg.norm, np.median and statistics.median."""
    diffs: deque[float] = deque(maxlen=8)
    out = []
    prev = None
    for c in stream:
        if prev is not None:
            quiet = np.linalg.norm(c, axis=1) < monitor.quiet_counts
            if np.count_nonzero(quiet) >= 5:
                diffs.append(float(np.median(np.abs(c[quiet] - prev[quiet]))))
        out.append(len(diffs) >= 4 and statistics.median(diffs) > monitor.noise_limit)
        prev = c
    return out


def test_noisy_decision_matches_numpy_medians_over_a_long_stream() -> None:
    rng = np.random.default_rng(5)
    monitor = SensorMonitor()
    stream = []
    for k in range(3000):
        # noise that wanders across the limit, integer counts (ties, even and odd counts of
        # quiet entries), a press that takes a varying number of taxels out of the quiet set
        std = 1.0 + 4.0 * (1.0 + math.sin(k / 40.0))
        c = np.round(rng.normal(0.0, std, (N_TAXELS, 3)))
        pressed = int(rng.integers(0, 28))
        c[:pressed, 2] += rng.uniform(40.0, 400.0)
        stream.append(c)
    expected = reference_noisy(stream, monitor)
    got = [monitor.check(frame(k, c), k * PERIOD).fault == "noisy" for k, c in enumerate(stream)]
    assert got == expected
    assert 300 < sum(expected) < 2700  # both decisions are exercised
    assert _frame_kernel.signatures  # the compiled path ran


def test_noisy_decision_on_real_sensor_frames(hand_description: HandDescription) -> None:
    layout = TaxelLayout.load("index", description=hand_description)
    monitor = SensorMonitor()
    stream = []
    for noise_std in (2.0, 12.0):
        sensor = XelaSensor(layout, TactileSensorSettings(seed=3, noise_std=noise_std))
        z, eye = np.zeros(3), np.eye(3)
        stream += [sensor.measure(k * PERIOD, [], z, eye).counts for k in range(300)]
    expected = reference_noisy(stream, monitor)
    got = [monitor.check(frame(k, c), k * PERIOD).fault == "noisy" for k, c in enumerate(stream)]
    assert got == expected
    assert not any(expected[:300]) and all(expected[310:])


@pytest.mark.parametrize("frozen_frames", [2, 4, 7])
def test_frozen_at_exactly_frozen_frames(frozen_frames: int) -> None:
    rng = np.random.default_rng(frozen_frames)
    monitor = SensorMonitor(frozen_frames=frozen_frames)
    for k in range(20):
        assert monitor.check(frame(k, np.round(rng.normal(0, 2, (N_TAXELS, 3)))), k * PERIOD).ok
    stuck = np.round(rng.normal(0, 2, (N_TAXELS, 3)))
    for i in range(2 * frozen_frames):
        k = 20 + i
        # new frames with the same counts (a copy, or the very same array)
        counts = stuck.copy() if i % 2 else stuck
        health = monitor.check(frame(k, counts), k * PERIOD)
        assert health.new_frame
        assert (health.fault == "frozen") == (i + 1 >= frozen_frames), i
    k = 20 + 2 * frozen_frames
    moved = stuck.copy()
    moved[13, 1] += 1.0  # one count of one taxel differs: not a repeat any more
    assert monitor.check(frame(k, moved), k * PERIOD).fault == ""


def test_one_differing_entry_is_not_a_repeat() -> None:
    rng = np.random.default_rng(4)
    monitor = SensorMonitor(frozen_frames=2)
    base = np.round(rng.normal(0, 2, (N_TAXELS, 3)))
    k = 0
    for i in range(N_TAXELS):
        for j in range(3):
            moved = base.copy()
            moved[i, j] += 1.0
            assert monitor.check(frame(k, moved), k * PERIOD).fault == "", (i, j)
            assert monitor.check(frame(k + 1, base.copy()), (k + 1) * PERIOD).fault == ""
            assert monitor.check(frame(k + 2, base.copy()), (k + 2) * PERIOD).fault == "frozen"
            k += 3


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_single_entry(bad: float) -> None:
    monitor = SensorMonitor()
    c = np.zeros((N_TAXELS, 3))
    assert monitor.check(frame(0, c), 0.0).fault == ""
    c2 = c.copy()
    c2[29, 2] = bad
    health = monitor.check(frame(1, c2), PERIOD)
    assert health.fault == "non_finite" and not health.ok
    # the next finite frame is not compared with the non-finite one
    assert monitor.check(frame(2, c.copy()), 2 * PERIOD).fault == ""


def test_finite_overflowing_frame_is_saturated_not_non_finite() -> None:
    monitor = SensorMonitor()
    c = np.zeros((N_TAXELS, 3))
    c[0, 0] = c[1, 0] = 1e308  # the sum overflows to Inf, every count is finite
    with np.errstate(over="ignore"):
        assert not math.isfinite(float(c.sum()))
    assert monitor.check(frame(0, c), 0.0).fault == "saturated"


@pytest.mark.parametrize("value, fault", [(5000.0, "saturated"), (-5000.0, "saturated"),
                                          (4999.5, ""), (-4999.5, "")])  # fmt: skip
def test_saturation_at_full_scale(value: float, fault: str) -> None:
    monitor = SensorMonitor(full_scale=5000.0)
    c = np.zeros((N_TAXELS, 3))
    c[17, 1] = value
    assert monitor.check(frame(0, c), 0.0).fault == fault


def test_late_stale_and_repeated_delivery() -> None:
    monitor = SensorMonitor(max_age_s=0.015)
    rng = np.random.default_rng(2)
    f0 = frame(0, np.round(rng.normal(0, 2, (N_TAXELS, 3))), age=0.02)
    assert monitor.check(f0, 0.0).fault == "late"
    assert monitor.check(f0, 0.001) == monitor.check(f0, 0.002)  # not new: the same result
    assert not monitor.check(f0, 0.002).new_frame
    assert monitor.check(f0, 4.5 * PERIOD).fault == "stale"


def test_other_counts_types_give_the_same_decisions() -> None:
    """Lists, float32 and Fortran-ordered counts (the numpy path) decide as float64 arrays."""
    rng = np.random.default_rng(9)
    stream = []
    for k in range(400):
        c = np.round(rng.normal(0.0, 1.0 + 6.0 * (k // 50 % 2), (N_TAXELS, 3)))
        if k % 37 == 0:
            c[4, 0] = math.nan
        if k % 53 == 0:
            c[8, 2] = 6000.0
        if k % 61 in (1, 2, 3, 4):
            c = stream[-1].copy()
        stream.append(c)
    convert = [
        lambda c: c,
        lambda c: c.tolist(),
        lambda c: c.astype(np.float32),
        np.asfortranarray,
    ]
    ref = SensorMonitor()
    mixed = SensorMonitor()
    for k, c in enumerate(stream):
        t = k * PERIOD
        expected = ref.check(frame(k, c), t)
        assert mixed.check(frame(k, convert[k % 4](c)), t) == expected, k
