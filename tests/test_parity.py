"""Parity of pinocchio and MuJoCo built from the same URDF, and against the upstream URDF."""

from __future__ import annotations

import json
import subprocess
import sys

from qpfinger.simulation.parity import (
    BOUNDS,
    UPSTREAM_FK_BOUND,
    check_parity,
    scene_warnings,
    upstream_fk_difference,
    upstream_urdf,
)


def test_pinocchio_and_mujoco_agree_at_random_states() -> None:
    report = check_parity(configurations=100, seed=7, upstream_configurations=1)
    assert report.configurations == 100
    for key, bound in BOUNDS.items():
        assert report.max_abs_diff[key] <= bound, (key, report.max_abs_diff[key])


def test_fingertip_fk_equals_the_upstream_allegro_description(hand_model) -> None:
    assert upstream_urdf() is not None, "example-robot-data (a test dependency) is missing"
    diff = upstream_fk_difference(hand_model, configurations=200, seed=11)
    assert diff is not None and diff <= UPSTREAM_FK_BOUND


def test_every_scene_steps_one_second_without_warnings() -> None:
    warnings = scene_warnings(duration=1.0)
    assert len(warnings) >= 2
    assert all(w == {} for w in warnings.values()), warnings


def test_check_model_cli_prints_the_json() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "check-model", "--json", "--configurations", "20"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"configurations", "max_abs_diff", "upstream_fk_max_abs_diff", "scenes_ok"}
    assert set(data["max_abs_diff"]) == {"M", "g", "h", "fk", "jacobian"}
    assert data["scenes_ok"] is True
