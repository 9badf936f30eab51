"""compare-controllers end to end on a tiny suite: outputs, JSON schema, resume, crashes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from qpfinger.control import factory
from qpfinger.control.controller import Controller
from qpfinger.experiments.compare import make_jobs, run_jobs
from qpfinger.scenario import load_suite

TINY = """
name = "tiny"
[[scenario]]
name = "tiny_index"
finger = "index"
duration = 1.2
seed = 5
object = { shape = "box", size = [0.02, 0.02, 0.01], friction = 0.8 }
approach = { q_contact = [0.0, 0.6, 0.6, 0.5] }
target = { angle = 0.3 }

[[scenario]]
name = "tiny_thumb"
finger = "thumb"
duration = 1.2
seed = 6
object = { shape = "sphere", size = [0.02], friction = 0.8 }
approach = { q_contact = [1.0, 0.3, 0.4, 0.4] }
target = { angle = 0.3 }
"""

EPISODE_KEYS = {
    "scenario",
    "formulation",
    "finger",
    "feasible",
    "calibrated",
    "calibration",
    "success",
    "theta_meas_final_rad",
    "theta_true_final_rad",
    "settle_time_s",
    "contact_losses",
    "slip_fraction",
    "normal_force_rel_error",
    "max_torque_ratio",
    "friction_ratio_max",
    "solver_failures",
    "nonfinite_commands",
    "mujoco_warnings",
    "tick_us_median",
    "tick_us_p99",
}
SUMMARY_KEYS = {
    "episodes",
    "success_rate",
    "median_theta_true_final_rad",
    "p90_theta_true_final_rad",
    "median_theta_meas_final_rad",
    "contact_losses",
    "slip_episodes",
    "tick_us_median",
    "tick_us_p99",
}


@pytest.fixture(scope="module")
def tiny_suite(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("suite") / "tiny.toml"
    p.write_text(TINY)
    return p


def _compare(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "compare", *args],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )


def test_compare_writes_the_report_and_resumes(tiny_suite: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = _compare(
        "--suite",
        str(tiny_suite),
        "--formulation",
        "paper_proportional.toml",
        "--formulation",
        "qp_direction.toml",
        "--out",
        str(out),
        "--json",
        str(tmp_path / "m.json"),
        "--quiet",
        "--jobs",
        "2",
    )
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "m.json").read_text())
    assert data["formulations"] == ["paper_proportional", "qp_direction"]
    assert len(data["episodes"]) == 4
    for e in data["episodes"]:
        assert set(e) >= EPISODE_KEYS, EPISODE_KEYS - set(e)
        assert e["error"] is None
    assert set(data["summary"]) == {"paper_proportional", "qp_direction"}
    for s in data["summary"].values():
        assert set(s) >= SUMMARY_KEYS
    for name in (
        "report.md",
        "metrics.json",
        "metrics.csv",
        "theta_true_overview.png",
        "success_by_finger.png",
    ):
        assert (out / name).is_file(), name
    assert len(list((out / "figures").glob("*.png"))) == 4
    assert "| formulation |" in (out / "report.md").read_text()
    # resume: finished episodes are not run again, a missing one is
    done = out / "episodes" / "tiny__tiny_index__qp_direction.json"
    kept = out / "episodes" / "tiny__tiny_thumb__paper_proportional.json"
    done.unlink()
    before = kept.stat().st_mtime_ns
    r = _compare(
        "--suite",
        str(tiny_suite),
        "--formulation",
        "paper_proportional.toml",
        "--formulation",
        "qp_direction.toml",
        "--resume",
        str(out),
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    assert done.is_file()
    assert kept.stat().st_mtime_ns == before
    again = json.loads((out / "metrics.json").read_text())
    assert len(again["episodes"]) == 4


class _Exploding(Controller):
    name = "exploding"

    def reset(self) -> None:
        raise RuntimeError("boom at reset")

    def compute(self, obs: Any) -> Any:  # pragma: no cover - never reached
        raise AssertionError


def test_a_crashing_episode_is_recorded_and_the_others_run(
    tiny_suite: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(factory.CONTROLLER_FAMILIES, "exploding", lambda r: _Exploding())
    bad = tmp_path / "exploding.toml"
    bad.write_text('controller = "exploding"\nname = "exploding"\n')
    jobs = make_jobs([load_suite(tiny_suite)], [bad, "paper_proportional.toml"])
    results = run_jobs(jobs, tmp_path / "out", n_jobs=1)
    crashed = [e for e in results if e["formulation"] == "exploding"]
    fine = [e for e in results if e["formulation"] == "paper_proportional"]
    assert len(crashed) == 2 and all("boom at reset" in e["error"] for e in crashed)
    assert all(e["success"] is False for e in crashed)
    assert len(fine) == 2 and all(e["error"] is None for e in fine)
    assert (tmp_path / "out" / "episodes" / "tiny__tiny_index__exploding.json").is_file()
