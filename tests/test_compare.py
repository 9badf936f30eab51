"""compare-controllers end to end on a tiny suite: outputs, JSON schema, resume, crashes."""

from __future__ import annotations

import json
import os
import shlex
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from qpfinger import cli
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
    "slip_distance_mm",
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
    "feasible",
    "success_rate_feasible",
    "infeasible",
    "success_rate_infeasible",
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
    )
    assert r.returncode == 0, r.stderr
    # results on stdout (the table, whole names, the report's path on one line), progress on
    # stderr
    assert f"report: {out / 'report.md'}" in r.stdout.splitlines()
    assert "paper_proportional" in r.stdout and "qp_direction" in r.stdout
    assert "report:" not in r.stderr and "tiny_index" in r.stderr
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


ONE = """
name = "one"
[[scenario]]
name = "one_index"
finger = "index"
duration = 1.0
seed = 5
object = { shape = "box", size = [0.02, 0.02, 0.01], friction = 0.8 }
approach = { q_contact = [0.0, 0.6, 0.6, 0.5] }
target = { frame = "normal", angle = 0.3 }
"""


def _fenced_command(report: Path) -> str:
    lines = report.read_text().splitlines()
    return lines[lines.index("```") + 1]


@pytest.mark.parametrize("entry", ["compare-controllers", "qpfinger"])
def test_the_report_records_the_real_command_line(
    entry: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both entry points, called as the console scripts call them (``sys.argv``), record the
    whole command line: the first argument is not dropped, and every file the run writes
    has mode 0666 less the umask."""
    suite = tmp_path / "one.toml"
    suite.write_text(ONE)
    out = tmp_path / "run"
    args = [
        "--jobs",
        "1",
        "--out",
        str(out),
        "--suite",
        str(suite),
        "--formulation",
        "paper_proportional.toml",
        "--json",
        str(tmp_path / "m.json"),
        "--quiet",
    ]
    argv = [entry, *args] if entry == "compare-controllers" else [entry, "compare", *args]
    monkeypatch.setattr(sys, "argv", [f"/some/bin/{entry}", *argv[1:]])
    old = os.umask(0o022)
    try:
        code = cli.compare_main() if entry == "compare-controllers" else cli.main()
    finally:
        os.umask(old)
    assert code == 0
    assert _fenced_command(out / "report.md") == shlex.join(argv)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["argv"] == argv[1:]
    assert manifest["command_line"] == shlex.join(argv)
    written = [p for p in [*out.rglob("*"), tmp_path / "m.json"] if p.is_file()]
    assert len(written) >= 9  # report, metrics x2, manifest, 2 pictures, log, json, figure
    for p in written:
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, (p, oct(p.stat().st_mode))


@pytest.fixture
def interrupted(tiny_suite: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A run of the QP alone on a copy of the tiny suite, then one episode removed."""
    suite = tmp_path / "tiny.toml"
    suite.write_text(tiny_suite.read_text())
    out = tmp_path / "run"
    args = ["--suite", str(suite), "--formulation", "qp_direction.toml", "--out", str(out)]
    code = cli.main(["compare", *args, "--quiet", "--jobs", "1", "--seed", "2"])
    assert code == 0
    (out / "episodes" / "tiny__tiny_thumb__qp_direction.json").unlink()
    return suite, out


def test_resume_alone_continues_exactly_that_run(interrupted: tuple[Path, Path]) -> None:
    suite, out = interrupted
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["inputs"]["seed"] == 2
    assert manifest["inputs"]["suites"] == [str(suite.resolve())]
    recipe = manifest["inputs"]["formulations"]
    assert [Path(r).name for r in recipe] == ["qp_direction.toml"]
    assert set(manifest["files"]) == {str(suite.resolve()), *recipe}
    kept = out / "episodes" / "tiny__tiny_index__qp_direction.json"
    before = kept.stat().st_mtime_ns
    started = _fenced_command(out / "report.md")
    assert cli.main(["compare", "--resume", str(out), "--quiet", "--jobs", "1"]) == 0
    # the report records the command that started the run, not the resume's
    assert _fenced_command(out / "report.md") == started and "--resume" not in started
    assert (
        "# resumed (or redrawn) with: qpfinger compare --resume" in (out / "report.md").read_text()
    )
    data = json.loads((out / "metrics.json").read_text())
    assert data["formulations"] == ["qp_direction"]  # not every recipe of formulations/
    assert sorted(e["scenario"] for e in data["episodes"]) == ["tiny_index", "tiny_thumb"]
    assert kept.stat().st_mtime_ns == before
    assert (out / "episodes" / "tiny__tiny_thumb__qp_direction.json").is_file()
    # the same seed as the run (seed 6 + 2 in the thumb's log), not the command's default
    redone = json.loads((out / "episodes" / "tiny__tiny_thumb__qp_direction.json").read_text())
    assert redone["error"] is None
    from qpfinger.simulation.episode_log import EpisodeLog

    log = EpisodeLog.load(out / "episodes" / "tiny__tiny_thumb__qp_direction.npz")
    assert log.meta["scenario"]["seed"] == 8


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--formulation", "paper_proportional.toml"], "formulations: the run used"),
        (["--seed", "3"], "seed: the run used 2, now 3"),
        (["--video"], "video: the run used False, now True"),
        (["--out", "elsewhere"], "name different folders"),
    ],
)
def test_resume_with_conflicting_arguments_stops(
    interrupted: tuple[Path, Path], extra: list[str], needle: str, capsys: pytest.CaptureFixture
) -> None:
    _, out = interrupted
    capsys.readouterr()
    assert cli.main(["compare", "--resume", str(out), "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (out / "episodes" / "tiny__tiny_thumb__qp_direction.json").exists()


def test_resume_with_the_same_arguments_goes_on(interrupted: tuple[Path, Path]) -> None:
    suite, out = interrupted
    args = ["--suite", str(suite), "--formulation", "qp_direction.toml", "--seed", "2"]
    assert cli.main(["compare", "--resume", str(out), "--quiet", *args]) == 0
    assert (out / "episodes" / "tiny__tiny_thumb__qp_direction.json").is_file()


def test_resume_after_the_suite_changed_stops(
    interrupted: tuple[Path, Path], capsys: pytest.CaptureFixture
) -> None:
    suite, out = interrupted
    suite.write_text(suite.read_text().replace("duration = 1.2", "duration = 1.5", 1))
    capsys.readouterr()
    assert cli.main(["compare", "--resume", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{suite.resolve()} changed since the run started" in err


def test_resume_of_a_folder_without_manifest_stops(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert cli.main(["compare", "--resume", str(tmp_path), "--quiet"]) == 2
    assert "has no manifest.json" in capsys.readouterr().err


def test_the_summary_counts_success_per_calibration_mode_on_the_true_force() -> None:
    from qpfinger.experiments.compare import summarise

    def ep(mode: str, ok: bool, theta: float | None, fn_err: float | None,
           force_feasible: bool | None = True) -> dict:  # fmt: skip
        return {"formulation": "qp", "calibration": mode, "success": ok,
                "theta_true_final_rad": theta, "normal_force_rel_error": fn_err,
                "force_feasible": force_feasible, "feasible": True}  # fmt: skip

    episodes = [
        ep("in_situ", True, 0.02, 0.05),
        ep("in_situ", False, 0.08, 0.05),
        ep("in_situ", False, None, None),  # never reached the direction phase: a miss
        ep("reference", True, 0.01, 0.15, force_feasible=False),
        ep("none", True, 0.1, 0.02),
    ]
    s = summarise(episodes)["qp"]
    per = s["by_calibration"]
    assert set(per) == {"in_situ", "reference", "none"}
    assert per["in_situ"]["episodes"] == 3
    assert per["in_situ"]["success_rate"] == pytest.approx(1 / 3)
    assert per["in_situ"]["true_direction_rate"] == pytest.approx(1 / 3)
    assert per["in_situ"]["true_normal_force_rate"] == pytest.approx(2 / 3)
    assert per["reference"]["true_normal_force_rate"] == 0.0
    assert s["force_infeasible"] == 1 and s["success_rate_force_infeasible"] == 1.0


def _thumb_suite_with_an_index_calibration(tmp_path: Path) -> Path:
    """A suite whose thumb scenario reads its sensor through a calibration fitted for the
    index (cached by the test run after the first fit)."""
    from qpfinger.simulation.sensor_calibration import sensor_calibration
    from qpfinger.tactile import TactileSensorSettings

    cal = sensor_calibration("index", TactileSensorSettings(seed=7), "reference")
    path = cal.save(tmp_path / "index_cal.json")
    suite = tmp_path / "wrong_cal.toml"
    suite.write_text(TINY + f'sensor = {{ calibration = "{path}" }}\n')  # the thumb's
    return suite


def test_a_calibration_of_another_finger_stops_compare_and_sweep_up_front(
    tmp_path: Path,
) -> None:
    """compare and sweep check every calibration file against its finger before the first
    episode (as ``run`` does): one line, exit 2, no episode run."""
    suite = _thumb_suite_with_an_index_calibration(tmp_path)
    assert load_suite(suite).get("tiny_index").sensor.calibration == "none"
    out = tmp_path / "run"
    r = _compare("--suite", str(suite), "--out", str(out), "--jobs", "1")
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and "tiny_thumb" in line and "for finger 'index', not 'thumb'" in line
    assert not (out / "episodes").exists()
    spec = tmp_path / "wrong_cal_sweep.toml"
    cal = load_suite(suite).get("tiny_thumb").sensor.calibration
    spec.write_text(
        'name = "wrong"\n[base]\nfinger = "index"\nduration = 1.0\n'
        'object = { shape = "box", size = [0.02, 0.02, 0.01], friction = 0.8 }\n'
        "approach = { q_contact = [0.0, 0.6, 0.6, 0.5] }\n"
        f'sensor = {{ calibration = "{cal}" }}\n[axes]\nfinger = ["index", "thumb"]\n'
    )
    r = subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "sweep", str(spec), "--out", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    assert r.returncode == 2, r.stderr
    assert "for finger 'index', not 'thumb'" in r.stderr and "\n" not in r.stderr.strip()
    assert not (tmp_path / "s" / "manifest.json").exists()


def test_a_comparison_with_a_crashed_episode_writes_its_report_and_exits_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An episode that crashes is an error row: the report, its table and both figures are
    written, and the exit code is 1 (README: a comparison with error rows)."""
    monkeypatch.setitem(factory.CONTROLLER_FAMILIES, "exploding", lambda r: _Exploding())
    bad = tmp_path / "exploding.toml"
    bad.write_text('controller = "exploding"\nname = "exploding"\n')
    suite = tmp_path / "one.toml"
    suite.write_text(ONE)
    out = tmp_path / "run"
    args = ["--suite", str(suite), "--formulation", str(bad), "--out", str(out), "--jobs", "1"]
    assert cli.main(["compare", *args, "--quiet"]) == 1
    report = (out / "report.md").read_text()
    assert "boom at reset" in report
    assert "| exploding | 1 | 0% | 0 | - | 0 | - |" in report  # rates as percentages
    assert (out / "success_by_finger.png").is_file() and (out / "theta_true_overview.png").is_file()
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 2 and "boom at reset" in rows[1]
    assert rows[0].endswith(",reached_direction_phase,normal_force_mean,failure_reason,error")
