"""The model comparison behind the calibration's choice (``docs/calibration.md``).

``python -m qpfinger.experiments.calibration_models [--seed S] [--contacts N] [--json]``
calibrates one sensor per finger on the rig (the data of :mod:`qpfinger.experiments.
calibration_evaluation`) with each candidate model and reads the same held-out contacts:

* ``per_taxel_linear``: f_k = A_k r_k + b_k per taxel (3 x 3 + offset), ridge;
* ``per_taxel_quadratic`` (the default) and ``per_taxel_cubic``: the polynomial features of
  degree 2 and 3 of each taxel's reading, ridge;
* ``whole_array_linear``: the force in {E} as a linear function of all 90 counts (ridge, alpha
  by cross-validation, ``sklearn.linear_model.RidgeCV``);
* ``whole_array_mlp``: the same with a small neural network (``sklearn.neural_network.
  MLPRegressor``, 2 x 64 ReLU units, inputs standardised, early stopping).

All per-taxel models are fitted by :func:`qpfinger.calibration.fit_force_map` (same prior, loss
and robust reweighting); the whole-array models on the same usable samples. Errors as in the
evaluation (direction [deg], relative magnitude, absolute magnitude below 0.6 N), and the fit
time and the cost of one frame.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from typing import Any

import numpy as np

from qpfinger.calibration import FitSettings, fit_force_map
from qpfinger.calibration.fit import usable
from qpfinger.experiments.calibration_evaluation import force_errors
from qpfinger.hand.hand_model import HandModel
from qpfinger.simulation.calibration_rig import (
    HeldoutSettings,
    record_heldout,
    replay,
    replay_frames,
)
from qpfinger.simulation.sensor_calibration import rig_recording
from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import FINGERS, FloatArray, TactileFrame

MODELS = (
    "per_taxel_linear",
    "per_taxel_quadratic",
    "per_taxel_cubic",
    "whole_array_linear",
    "whole_array_mlp",
)


def _whole_array(name: str, X: FloatArray, y: FloatArray) -> Any:
    from sklearn.linear_model import RidgeCV
    from sklearn.neural_network import MLPRegressor
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if name == "whole_array_linear":
        model = make_pipeline(StandardScaler(), RidgeCV(alphas=np.logspace(-4, 3, 15)))
    else:
        model = make_pipeline(
            StandardScaler(),
            MLPRegressor(
                hidden_layer_sizes=(64, 64),
                alpha=1e-3,
                max_iter=3000,
                early_stopping=True,
                random_state=0,
            ),
        )
    return model.fit(X, y)


def compare(
    seed: int = 0, contacts: int = 80, fingers: tuple[str, ...] = FINGERS
) -> dict[str, dict[str, float]]:
    """Each model's held-out errors over ``fingers`` (see the module docstring)."""
    hand = HandModel()
    errs: dict[str, list[dict[str, FloatArray]]] = {m: [] for m in MODELS}
    fit_s: dict[str, float] = dict.fromkeys(MODELS, 0.0)
    frame_us: dict[str, list[float]] = {m: [] for m in MODELS}
    for finger in fingers:
        layout = TaxelLayout.load(finger, description=hand.description)
        sensor = XelaSensor(layout, TactileSensorSettings(seed=seed))
        rec = rig_recording(finger, hand=hand)
        data = replay(rec, sensor)
        ho = record_heldout(finger, HeldoutSettings(n_contacts=contacts), hand)
        fr = replay_frames(ho, sensor, time_offset=float(rec.t[-1]) + 60.0)
        R = ho.R_WE[ho.sample_state]
        truth = ho.true_force_W
        raw_valid = fr.contact_valid
        use = usable(data, data.force_E, FitSettings())
        for name in MODELS:
            t0 = time.perf_counter()
            if name.startswith("per_taxel"):
                degree = {"linear": 1, "quadratic": 2, "cubic": 3}[name.split("_")[-1]]
                fmap = fit_force_map(
                    data, data.force_E, layout, replace(FitSettings(), degree=degree)
                ).force_map
                fit_s[name] += time.perf_counter() - t0
                est = ContactEstimator(layout, force_map=fmap)
                frames = [TactileFrame(0.0, finger, fr.counts[j]) for j in range(ho.n_samples)]
                out = [est.estimate(f, R[j]) for j, f in enumerate(frames)]
                forces = np.array([e.force_W for e in out])
                valid = np.array([e.valid for e in out])
                t1 = time.perf_counter()
                for _ in range(20):
                    for j, f in enumerate(frames):
                        est.estimate(f, R[j])
                frame_us[name].append((time.perf_counter() - t1) / (20 * len(frames)) * 1e6)
            else:
                model = _whole_array(
                    name, data.counts[use].reshape(int(use.sum()), -1), data.force_E[use]
                )
                fit_s[name] += time.perf_counter() - t0
                X = fr.counts.reshape(ho.n_samples, -1)
                forces_E = model.predict(X)
                forces = np.einsum("nij,nj->ni", R, forces_E)
                valid = raw_valid
                t1 = time.perf_counter()
                for j in range(min(50, ho.n_samples)):
                    model.predict(X[j : j + 1])
                frame_us[name].append((time.perf_counter() - t1) / min(50, ho.n_samples) * 1e6)
            errs[name].append(force_errors(forces, truth, valid))
    table: dict[str, dict[str, float]] = {}
    for name in MODELS:
        e = {k: np.concatenate([x[k] for x in errs[name]]) for k in errs[name][0]}
        low = e["magnitude_true_n"] < 0.6
        table[name] = {
            "direction_deg_median": round(float(np.median(e["direction_deg"])), 2),
            "direction_deg_p95": round(float(np.percentile(e["direction_deg"], 95)), 2),
            "magnitude_rel_median": round(float(np.median(e["magnitude_rel"])), 4),
            "magnitude_abs_below_0_6_n_median": round(
                float(np.median(e["magnitude_abs_n"][low])), 4
            ),
            "fit_s": round(fit_s[name], 2),
            "us_per_frame": round(float(np.median(frame_us[name])), 1),
        }
    return table


def main(argv: list[str] | None = None) -> int:
    """Print the comparison (a table, or JSON with ``--json``)."""
    parser = argparse.ArgumentParser(prog="python -m qpfinger.experiments.calibration_models")
    parser.add_argument("--seed", type=int, default=0, help="sensor seed")
    parser.add_argument("--contacts", type=int, default=80, help="held-out contacts per finger")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    table = compare(args.seed, args.contacts)
    if args.json:
        print(json.dumps(table, indent=1))
        return 0
    cols = list(next(iter(table.values())))
    print(f"{'model':<22}" + "".join(f"{c:>34}" for c in cols))
    for name, row in table.items():
        print(f"{name:<22}" + "".join(f"{row[c]:>34}" for c in cols))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
