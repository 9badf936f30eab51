"""The regression suite's episode of the paper's law at its best
(``formulations/paper_proportional_tuned.toml``) against its golden metrics
(``golden_paper_tuned.json``).

The tolerances are each smaller than the value they guard, and far wider than what the closed
loop's arithmetic moves them: rerun with the start's flexion moved by 1e-9 rad (a different
rounding of the same episode, as another CPU's floating-point path gives), the metrics moved
by less than 1e-8 over five reruns, and y switched as often (``spread`` and
``reruns_y_switch_rate_hz`` in the golden file; the test checks that each tolerance is at
least three times that spread).

Regenerate after an intended change of behaviour with
``python tests/regression/test_regression_paper_tuned.py`` and explain it in the CHANGELOG.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

GOLDEN = Path(__file__).with_name("golden_paper_tuned.json")
SCENARIO = "reg_index_flat_pad"
RECIPE = "paper_proportional_tuned"

TOLERANCES = {  # metric: absolute tolerance (each below the golden value it guards)
    "theta_meas_final_rad": 0.02,
    "theta_true_final_rad": 0.02,
    "theta_meas_swing_rad": 0.005,
    "normal_force_rel_error": 0.03,
    "slip_distance_mm": 0.01,
    "friction_ratio_max": 0.05,
}
EXACT = ("success", "reached_direction_phase", "contact_losses", "solver_failures")


def _episode(perturb: float = 0.0) -> dict[str, Any]:
    from qpfinger.control.factory import build_controller
    from qpfinger.experiments.metrics import episode_metrics
    from qpfinger.scenario import load_suite
    from qpfinger.simulation.runner import run_episode

    sc = load_suite("regression.toml").get(SCENARIO)
    if perturb:  # the start is q_contact less `open` in flexion: move it by `perturb` rad
        approach = sc.approach.model_copy(update={"open": sc.approach.open + perturb})
        sc = sc.model_copy(update={"approach": approach})
    log = run_episode(sc, build_controller(RECIPE))
    return episode_metrics(log, RECIPE).to_json()


@pytest.mark.regression
def test_the_tuned_paper_law_matches_its_golden_metrics() -> None:
    golden = json.loads(GOLDEN.read_text())
    e = _episode()
    g = golden["metrics"]
    for name in EXACT:
        assert e[name] == g[name], (name, e[name], g[name])
    for name, tol in TOLERANCES.items():
        assert tol < abs(g[name]), (name, "tolerance >= value")
        assert abs(e[name] - g[name]) <= tol, (name, e[name], g[name], tol)
        assert golden["spread"][name] * 3.0 <= tol, (name, "tolerance within the spread")
    # the behaviour the golden values stand for (docs/controllers.md): on this flat pad the
    # tuned law reaches its target with y switching about 8 times in the phase (one switch
    # more or less: 0.37 Hz)
    assert abs(e["y_switch_rate_hz"] - g["y_switch_rate_hz"]) <= 0.5, e["y_switch_rate_hz"]
    assert g["y_switch_rate_hz"] > 0.5


def main() -> None:
    """Write the golden file: the episode, and the spread of five perturbed reruns."""
    base = _episode()
    runs = [_episode(k * 1e-9) for k in (1, 2, 3, -1, -2)]
    spread = {name: float(max(abs(r[name] - base[name]) for r in runs)) for name in TOLERANCES}
    for name in EXACT:
        if any(r[name] != base[name] for r in runs):
            raise SystemExit(f"{name} differs between reruns: not a golden value")
    keys = (*EXACT, *TOLERANCES, "y_switch_rate_hz", "theta_meas_swing_rad")
    out = {
        "scenario": SCENARIO,
        "formulation": RECIPE,
        "metrics": {k: base[k] for k in dict.fromkeys(keys)},
        "spread": spread,
        "reruns_y_switch_rate_hz": [r["y_switch_rate_hz"] for r in runs],
    }
    GOLDEN.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    print("median spread", float(np.median(list(spread.values()))), file=sys.stderr)


if __name__ == "__main__":
    main()
