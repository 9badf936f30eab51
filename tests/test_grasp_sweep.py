"""Grasp sweeps (``kind = "grasp"``): expansion and validation, the checks before running, and
a tiny sweep of closed-loop grasp episodes through ``qpfinger sweep``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from qpfinger.exceptions import ConfigError
from qpfinger.scenario import GraspScenario, load_grasp_suite
from qpfinger.scenario.sweep import load_sweep, parse_sweep

TINY = """
kind = "grasp"
name = "grasp_tiny"
n = 3
seed = 0

[base]
suite = "grasp"
scenario = "pinch_thumb_index_sphere"
duration = 0.6

[axes]
"object.mass" = { uniform = [0.03, 0.06] }
"contacts.index.target.angle" = { uniform = [-0.1, 0.1] }
"""


def _base(**extra: object) -> dict[str, object]:
    target = {"frame": "normal", "angle": 0.0, "normal_force": 1.0}
    return {
        "kind": "grasp",
        "base": {
            "fingers": ["thumb", "index", "middle"],
            "object": {"shape": "sphere", "size": [0.022], "mass": 0.05},
            "contacts": {f: {"target": dict(target)} for f in ("thumb", "index", "middle")},
        },
        **extra,
    }


def test_a_fingers_axis_keeps_the_contacts_of_its_fingers() -> None:
    spec = parse_sweep(
        _base(
            axes={
                "fingers": [["thumb", "index"], ["thumb", "index", "middle"]],
                "contacts.thumb.target.angle": [0.05],
            }
        )
    )
    points = spec.expand()
    assert spec.kind == "grasp" and len(points) == 2
    assert all(isinstance(p.scenario, GraspScenario) for p in points)
    assert [sorted(p.scenario.contacts) for p in points] == [
        ["index", "thumb"],
        ["index", "middle", "thumb"],
    ]
    assert all(p.scenario.contacts["thumb"].target.angle == 0.05 for p in points)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (_base(axes={"fingers": [["thumb", "ring"]]}), "['ring'] have no target"),
        (_base(axes={"contacts.pinky.target.angle": [0.1]}), "unknown axis"),
        (_base(axes={"contacts.index.target.angle": [2.0]}), "contacts.index.target.angle"),
        (_base(axes={"finger": ["index"]}), "unknown axis 'finger'"),
        (_base(kind="hand", axes={"object.mass": [0.05]}), "kind must be one of finger, grasp"),
        (
            {
                "kind": "grasp",
                "base": {"suite": "default", "scenario": "index_flat_pad"},
                "axes": {"object.friction": [0.8]},
            },
            "is a one-finger suite",
        ),
        (
            {
                "base": {"suite": "grasp", "scenario": "tripod_sphere"},
                "axes": {"object.friction": [0.8]},
            },
            'give kind = "grasp"',
        ),
    ],
)
def test_bad_grasp_axes_are_one_clear_error(spec: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_sweep(spec)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_shipped_grasp_sweep_expands_into_grasps_that_can_run() -> None:
    from qpfinger.experiments.grasp_compare import check_grasp_scenarios

    spec = load_sweep("grasp_random.toml")
    points = spec.expand()
    assert spec.kind == "grasp" and len(points) == spec.n == 40
    sets = {p.scenario.fingers for p in points}
    assert len(sets) == 4 and all(
        set(p.scenario.contacts) == set(p.scenario.fingers) for p in points
    )
    masses = [p.scenario.object.mass for p in points]
    assert min(masses) >= 0.02 and max(masses) <= 0.06
    check_grasp_scenarios(p.scenario for p in points)  # every pre-grasp touches, torques hold


def _sweep(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "sweep", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


def test_an_object_too_heavy_is_refused_before_any_episode(tmp_path: Path) -> None:
    spec = tmp_path / "heavy.toml"
    spec.write_text(TINY.replace("[0.03, 0.06]", "[0.5, 0.6]"))
    out = tmp_path / "out"
    r = _sweep(str(spec), "--formulation", "qp_grasp", "--out", str(out), "--quiet")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "grasp_tiny_0000" in lines[0]  # the scenario is named
    assert "cannot be held" in lines[0] or "needs at least" in lines[0], lines[0]
    assert not (out / "manifest.json").exists()


def test_a_tiny_grasp_sweep_runs_grasp_episodes_through_the_cli(tmp_path: Path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    out = tmp_path / "out"
    js = tmp_path / "result.json"
    r = _sweep(
        str(spec),
        "--formulation",
        "qp_grasp",
        "--workers",
        "1",
        "--out",
        str(out),
        "--json",
        str(js),
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    import pandas as pd

    table = pd.read_csv(out / "results.csv")
    assert len(table) == 3 and set(table["formulation"]) == {"qp_grasp"}
    assert table["error"].isna().all()
    points = load_sweep(spec).expand()
    assert list(table["object.mass"]) == pytest.approx([p.scenario.object.mass for p in points])
    angles = [p.scenario.contacts["index"].target.angle for p in points]
    assert list(table["contacts.index.target.angle"]) == pytest.approx(angles)
    # the grasp metrics, per episode and per contact
    assert set(table["finger"]) == {"thumb+index"}
    assert not table["object_dropped"].any()
    assert (table["object_position_drift_mm"] < 5.0).all()
    for f in ("thumb", "index"):
        assert (table[f"{f}.theta_meas_final"] < 0.05).all()
    worst = table[["thumb.theta_meas_final", "index.theta_meas_final"]].max(axis=1)
    assert list(table["theta_meas_final_rad"]) == pytest.approx(list(worst))
    assert table["success"].all()
    doc = json.loads(js.read_text())
    assert doc["summary"]["qp_grasp"]["episodes"] == 3
    assert doc["summary"]["qp_grasp"]["success_rate"] == 1.0
    # the expanded scenarios load back as a grasp suite
    suite = load_grasp_suite(out / "scenarios.toml")
    assert [s.object.mass for s in suite.scenarios] == pytest.approx(list(table["object.mass"]))
    assert (out / "report.md").is_file()
