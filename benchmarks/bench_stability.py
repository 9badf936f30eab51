"""Benchmark of the contact-stability classifier: features + prediction per tick.

Run: ``python benchmarks/bench_stability.py [--repeat N] [--json]``. Prints the median and
the 90th percentile of the time of one :meth:`StabilityClassifier.update` [us]:

* with a NEW frame (push the frame into the window, compute the 13 features, the logistic
  regression): the cost at every tactile sample (150 Hz); target median <= 15 us;
* with the SAME frame as the previous tick (a control tick between two samples: 333 Hz
  control, 150 Hz tactile);
* for comparison, scikit-learn's ``predict_proba`` of the same model on one feature row.

Frames come from the simulated uSkin pressing, sliding and releasing. Not a test: timings
depend on the machine.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from qpfinger.geometry import rpy_to_matrix
from qpfinger.stability import StabilityClassifier
from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor
from qpfinger.types import ContactPoint, TactileFrame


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


def stream(n: int) -> list[TactileFrame]:
    """n frames of the index fingertip: a press that loads, slides across the pad, releases."""
    layout = TaxelLayout.load("index")
    assert layout.surface is not None
    sensor = XelaSensor(layout, TactileSensorSettings(seed=3))
    R_WE = rpy_to_matrix(0.3, -0.6, 1.2)
    p_tip = np.array([0.09, 0.04, 0.05])
    frames = []
    period = 1.0 / 150.0
    for i in range(n):
        phase = (i % 150) / 150.0
        if phase > 0.85:
            cs: list[ContactPoint] = []
        else:
            s = 0.02 + 0.01 * max(0.0, phase - 0.5)  # slides after half of the cycle
            p, nrm = layout.surface.from_chart(np.array([0.1]), np.array([s]))
            f = (0.3 + 1.5 * phase) * nrm[0] + np.array([0.0, 0.1, 0.3]) * phase
            cs = [ContactPoint(p_tip + R_WE @ p[0], R_WE @ nrm[0], R_WE @ f, 0.0)]
        frames.append(sensor.measure(i * period, cs, p_tip, R_WE))
    return frames


def main(argv: list[str] | None = None) -> dict[str, tuple[float, float]]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=20000)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    frames = stream(args.repeat + 400)
    clf = StabilityClassifier.default("index")
    it = iter(frames)
    seen: list[TactileFrame] = []

    def new_frame() -> object:
        fr = next(it)
        seen[:] = [fr]
        return clf.update(fr, fr.received)

    rows: dict[str, tuple[float, float]] = {}
    rows["update, new frame (features + prediction)"] = timeit(new_frame, args.repeat)
    last = seen[0]
    rows["update, same frame (control tick between samples)"] = timeit(
        lambda: clf.update(last, last.received), args.repeat
    )
    rows["features only (window full)"] = timeit(clf._fx.feature_list, args.repeat)
    try:
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        m = clf.model
        pipe = make_pipeline(StandardScaler(), LogisticRegression())
        X = np.vstack([m.mean - m.scale, m.mean + m.scale])
        pipe.fit(X, [0, 1])
        scaler, lr = pipe[0], pipe[-1]
        scaler.mean_, scaler.scale_ = m.mean.copy(), m.scale.copy()
        lr.coef_, lr.intercept_ = m.coef[None, :].copy(), np.array([m.intercept])
        x = clf.features()[None, :]
        rows["scikit-learn predict_proba, one row (reference)"] = timeit(
            lambda: pipe.predict_proba(x), min(args.repeat, 5000)
        )
    except ImportError:  # pragma: no cover - scikit-learn is a dependency
        pass
    if args.json:
        print(json.dumps({k: {"median_us": v[0], "p90_us": v[1]} for k, v in rows.items()}))
    else:
        print(f"{'what':<52} {'median [us]':>12} {'p90 [us]':>10}")
        for k, (med, p90) in rows.items():
            print(f"{k:<52} {med:>12.2f} {p90:>10.2f}")
        print("target: update with a new frame, median <= 15 us")
    return rows


if __name__ == "__main__":
    main()
