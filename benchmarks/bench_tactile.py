"""Benchmark of the tactile pipeline: the sensor model per sample, the estimator per frame.

Run: ``python benchmarks/bench_tactile.py [--repeat N]``. Prints the median and the 90th
percentile of the time per call (targets: estimation <= 20 us, sensor <= 100 us per fingertip
and sample). Not a test: timings depend on the machine.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from qpfinger.geometry import rpy_to_matrix
from qpfinger.tactile import ContactEstimator, TactileSensorSettings, TaxelLayout, XelaSensor
from qpfinger.types import ContactPoint


def timeit(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """(median, p90) of the time of one call [us], after a warm-up."""
    for _ in range(min(200, repeat)):
        fn()
    t = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter_ns()
        fn()
        t[i] = time.perf_counter_ns() - t0
    return float(np.median(t)) / 1e3, float(np.percentile(t, 90)) / 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=20000)
    args = parser.parse_args(argv)
    layout = TaxelLayout.load("index")
    assert layout.surface is not None
    R_WE = rpy_to_matrix(0.3, -0.6, 1.2)
    p_tip = np.array([0.09, 0.04, 0.05])

    def contact(phi: float, s: float, f_n: float) -> ContactPoint:
        assert layout.surface is not None
        p, n = layout.surface.from_chart(np.array([phi]), np.array([s]))
        f = f_n * n[0] + np.array([0.0, 0.1, 0.2])
        return ContactPoint(p_tip + R_WE @ p[0], R_WE @ n[0], R_WE @ f, 0.0)

    one = [contact(0.2, 0.025, 1.0)]
    two = [contact(0.2, 0.025, 0.6), contact(0.25, 0.027, 0.5)]
    sensor = XelaSensor(layout, TactileSensorSettings())
    rows = []
    clock = [0.0]

    def measure(cs: list[ContactPoint]) -> Callable[[], object]:
        def run() -> object:
            clock[0] += 1.0 / 150.0
            return sensor.measure(clock[0], cs, p_tip, R_WE)

        return run

    rows.append(("sensor sample, no contact", *timeit(measure([]), args.repeat)))
    rows.append(("sensor sample, 1 contact", *timeit(measure(one), args.repeat)))
    rows.append(("sensor sample, 2 contacts", *timeit(measure(two), args.repeat)))

    sensor.reset()
    tick = [0.0]

    def update_1khz() -> object:
        tick[0] += 1e-3
        return sensor.update(tick[0], one, p_tip, R_WE)

    rows.append(
        ("sensor update at 1 kHz, per call (1 in 7 samples)", *timeit(update_1khz, args.repeat))
    )

    frame = sensor.measure(clock[0] + 1.0, one, p_tip, R_WE)
    est_raw = ContactEstimator.from_sensor(sensor, calibrated=False)
    est_cal = ContactEstimator.from_sensor(sensor, calibrated=True)
    cal_sensor = XelaSensor(layout, TactileSensorSettings(calibrated=True))
    est_unit = ContactEstimator.from_sensor(cal_sensor)
    frame_unit = cal_sensor.measure(0.0, one, p_tip, R_WE)
    assert est_raw.estimate(frame, R_WE).valid
    rows.append(
        ("estimate, raw counts", *timeit(lambda: est_raw.estimate(frame, R_WE), args.repeat))
    )
    rows.append(
        (
            "estimate, scalar gain (calibrated)",
            *timeit(lambda: est_unit.estimate(frame_unit, R_WE), args.repeat),
        )
    )
    rows.append(
        ("estimate, gain matrices", *timeit(lambda: est_cal.estimate(frame, R_WE), args.repeat))
    )
    zero = frame.__class__(0.0, "index", np.zeros((30, 3)))
    rows.append(
        (
            "estimate, empty frame (invalid)",
            *timeit(lambda: est_raw.estimate(zero, R_WE), args.repeat),
        )
    )
    width = max(len(r[0]) for r in rows)
    print(f"{'':<{width}}  median [us]  p90 [us]")
    for name, med, p90 in rows:
        print(f"{name:<{width}}  {med:>11.1f}  {p90:>8.1f}")


if __name__ == "__main__":
    main()
