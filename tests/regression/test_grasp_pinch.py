"""One closed-loop pinch of the grasp suite (thumb and index hold a free sphere in the air,
the whole-hand QP) against committed golden metrics (``golden_grasp.json``) with the
tolerances below, and the issue's bars on the grasp.

Regenerate the golden file after an intended change of behaviour with
``python tests/regression/test_grasp_pinch.py`` and explain the change in the CHANGELOG.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qpfinger.control.factory import build_grasp_controller
from qpfinger.experiments.grasp_metrics import MAX_SLIP_MM, THETA_TOL, grasp_metrics
from qpfinger.scenario import load_grasp_suite
from qpfinger.simulation.grasp_runner import run_grasp_episode

GOLDEN = Path(__file__).with_name("golden_grasp.json")
SCENARIO = "pinch_thumb_index_sphere"
DURATION = 1.5  # [s]
ANGLE_TOLERANCE = 0.01  # [rad] final angles may move this much from the golden run
DRIFT_TOLERANCE_MM = 0.5  # [mm]
FORCE_TOLERANCE = 0.05  # [N] normal-force errors may move this much


def run() -> dict[str, Any]:
    sc = load_grasp_suite("grasp").get(SCENARIO).model_copy(update={"duration": DURATION})
    log = run_grasp_episode(sc, build_grasp_controller("qp_grasp.toml", sc.fingers))
    tau = log.series["tau"]
    out = grasp_metrics(log).as_dict()
    out["tau_abs_max"] = float(np.abs(tau).max())
    out["mujoco_warnings"] = log.meta["mujoco_warnings"]
    return out


@pytest.fixture(scope="module")
def episode() -> dict[str, Any]:
    return run()


def test_the_pinch_holds_the_sphere_and_steers_both_contacts(episode: dict[str, Any]) -> None:
    """The issue's bars: held (no drop, drift <= 5 mm and 0.1 rad), no contact sliding beyond
    2 mm, every feasible contact within 0.05 rad of its (balanced) target, measured and true;
    no NaN, no fallback, no MuJoCo warning."""
    assert episode["success"] and not episode["object_dropped"]
    assert episode["object_position_drift_mm"] <= 1.0
    assert episode["object_rotation_drift_rad"] <= 0.02
    for c in episode["contacts"]:
        assert c["slip_distance_mm"] <= MAX_SLIP_MM
        assert c["feasible"] is True
        assert c["theta_meas_final"] <= THETA_TOL and c["theta_true_final"] <= THETA_TOL
    assert episode["nonfinite_commands"] == 0 and episode["fallbacks"] == 0
    assert episode["mujoco_warnings"] == {}


def test_the_pinch_matches_its_golden_metrics(episode: dict[str, Any]) -> None:
    golden = json.loads(GOLDEN.read_text())
    assert episode["success"] == golden["success"]
    assert abs(episode["object_position_drift_mm"] - golden["object_position_drift_mm"]) <= (
        DRIFT_TOLERANCE_MM
    )
    for c, g in zip(episode["contacts"], golden["contacts"], strict=True):
        assert c["finger"] == g["finger"] and c["balanceable"] == g["balanceable"]
        for key in ("theta_meas_final", "theta_true_final"):
            assert math.isclose(c[key], g[key], rel_tol=0.0, abs_tol=ANGLE_TOLERANCE), key
        assert abs(c["normal_force_error"] - g["normal_force_error"]) <= FORCE_TOLERANCE


if __name__ == "__main__":
    data = run()
    GOLDEN.write_text(json.dumps(data, indent=1, default=str) + "\n")
    print(json.dumps(data, indent=1, default=str))
