"""The regression suite: both controllers on ``sim/suites/regression.toml``, against
committed golden metrics (``golden_metrics.json``) with the tolerances stated below.

Regenerate the golden file after an intended change of behaviour with
``python tests/regression/make_golden.py`` and explain the change in the CHANGELOG.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qpfinger.control.factory import default_formulations
from qpfinger.experiments.compare import make_jobs, run_jobs
from qpfinger.experiments.metrics import SLIP_DISTANCE_MM
from qpfinger.scenario import load_suite

GOLDEN = Path(__file__).with_name("golden_metrics.json")
FORMULATIONS = ("paper_proportional", "qp_direction")

# How far a metric may move from the golden run: a share of its golden value plus a floor,
# always well below the value it guards (the QP's smallest golden angle is 0.0045 rad: it may
# move 0.0003 rad). Measured: starting every episode 1e-9 rad away moves the angles, forces
# and friction ratios by at most 1e-8 of their values and the distance slid by 3e-6 of it
# (the loop does not amplify a perturbation into a different episode; a CPU whose fused
# multiply-adds round differently perturbs it by far less), so these hold on any CPU and fail
# on any change of behaviour larger than a few per cent.
ANGLE_TOLERANCE = (0.05, 1e-4)  # (relative, absolute [rad]) final angles
FORCE_TOLERANCE = (0.05, 1e-3)  # (relative, absolute [-]) normal-force relative error
SLIP_TOLERANCE = (0.10, 1e-3)  # (relative, absolute [mm]) distance slid
SLIP_FRACTION_TOLERANCE = (0.0, 0.01)  # share of the direction phase sliding [-]
FRICTION_TOLERANCE = (0.05, 1e-3)  # (relative, absolute [-]) max |f_t| / (mu f_n)
QP_THETA_BAR = 0.05  # [rad] the QP controller's bar on theta_meas_final (issue targets)
QP_FORCE_BAR = 0.20  # [-] normal force within +-20 % of its target


@pytest.fixture(scope="module")
def episodes() -> dict[tuple[str, str], dict]:
    forms = [p for p in default_formulations() if p.stem in FORMULATIONS]
    jobs = make_jobs([load_suite("regression.toml")], forms)
    results = run_jobs(jobs, out_dir=None, n_jobs=2)
    return {(e["scenario"], e["formulation"]): e for e in results}


@pytest.mark.regression
def test_no_episode_crashed(episodes: dict) -> None:
    assert len(episodes) == 6
    errors = {k: e["error"] for k, e in episodes.items() if e.get("error")}
    assert not errors


@pytest.mark.regression
def test_safety_holds_everywhere(episodes: dict) -> None:
    for key, e in episodes.items():
        assert e["nonfinite_commands"] == 0, key
        assert e["max_torque_ratio"] <= 1.0 + 1e-12, key
        assert e["mujoco_warnings"] == 0, key


@pytest.mark.regression
def test_no_solver_failures(episodes: dict) -> None:
    # every tick's QP is solved: none falls back on a problem the solver gave up on
    for key, e in episodes.items():
        assert e["solver_failures"] == 0, (key, e["solver_failures"])


@pytest.mark.regression
def test_qp_holds_the_contact_without_slip(episodes: dict) -> None:
    for (scenario, form), e in episodes.items():
        if form != "qp_direction":
            continue
        assert e["contact_losses"] == 0, scenario
        assert e["slip_distance_mm"] <= SLIP_DISTANCE_MM, scenario
        assert e["normal_force_rel_error"] <= QP_FORCE_BAR, scenario
        # the TRUE force (MuJoCo's) inside the true friction cone, in the Euclidean norm
        # (MuJoCo's pyramidal cone alone would let it reach sqrt(2) on a diagonal)
        assert e["friction_ratio_max"] <= 1.0, (scenario, e["friction_ratio_max"])


@pytest.mark.regression
def test_qp_meets_its_angle_bars(episodes: dict) -> None:
    for (scenario, form), e in episodes.items():
        if form != "qp_direction":
            continue
        assert e["theta_meas_final_rad"] <= QP_THETA_BAR, (scenario, e["theta_meas_final_rad"])
        if e["calibrated"]:
            assert e["theta_true_final_rad"] <= QP_THETA_BAR, scenario


@pytest.mark.regression
def test_qp_beats_the_baseline(episodes: dict) -> None:
    import numpy as np

    def med(form: str) -> float:
        return float(
            np.median([e["theta_meas_final_rad"] for (s, f), e in episodes.items() if f == form])
        )

    assert med("qp_direction") < med("paper_proportional")
    losses = {
        f: sum(e["contact_losses"] for (s, ff), e in episodes.items() if ff == f)
        for f in FORMULATIONS
    }
    assert losses["qp_direction"] <= losses["paper_proportional"]


GOLDEN_TOLERANCES = {
    "theta_meas_final_rad": ANGLE_TOLERANCE,
    "theta_true_final_rad": ANGLE_TOLERANCE,
    "normal_force_rel_error": FORCE_TOLERANCE,
    "slip_distance_mm": SLIP_TOLERANCE,
    "slip_fraction": SLIP_FRACTION_TOLERANCE,
    "friction_ratio_max": FRICTION_TOLERANCE,
}
GOLDEN_EXACT = ("success", "contact_losses", "solver_failures")


def test_the_golden_tolerances_are_tighter_than_the_values_they_guard() -> None:
    """Every tolerance of a positive golden value is below that value (a tolerance as large as
    the value would let it double, or vanish, unnoticed)."""
    golden = json.loads(GOLDEN.read_text())
    for g in golden["episodes"]:
        for name, (rel, floor) in GOLDEN_TOLERANCES.items():
            if g[name] and g[name] > 10 * floor:
                assert rel * g[name] + floor < 0.5 * g[name], (g["scenario"], name)


@pytest.mark.regression
def test_matches_the_golden_metrics(episodes: dict) -> None:
    golden = json.loads(GOLDEN.read_text())
    assert {(g["scenario"], g["formulation"]) for g in golden["episodes"]} == set(episodes)
    for g in golden["episodes"]:
        key = (g["scenario"], g["formulation"])
        e = episodes[key]
        for name in GOLDEN_EXACT:
            assert e[name] == g[name], (key, name, e[name], g[name])
        for name, (rel, floor) in GOLDEN_TOLERANCES.items():
            bound = rel * abs(g[name]) + floor
            assert abs(e[name] - g[name]) <= bound, (key, name, e[name], g[name], bound)
