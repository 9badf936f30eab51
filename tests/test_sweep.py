"""``qpfinger sweep`` end to end: joblib and a local Ray give the same results, resume,
a worker that dies, the table, the JSON, the report, and bad input."""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qpfinger.control.recipe import load_recipe
from qpfinger.experiments.compare import EPISODE_KEYS, run_job
from qpfinger.experiments.sweep_backends import make_backend
from qpfinger.experiments.sweep_report import write_sweep_report
from qpfinger.experiments.sweep_runner import make_sweep_jobs, plan_batches, run_sweep
from qpfinger.experiments.sweep_table import ResultTable, read_table
from qpfinger.scenario.sweep import load_sweep

SPEC = """
name = "tiny"
[base]
finger = "index"
duration = 1.2
seed = 5
object = { shape = "box", size = [0.02, 0.02, 0.01], friction = 0.8 }
approach = { q_contact = [0.0, 0.6, 0.6, 0.5] }
target = { frame = "normal", angle = 0.2 }
[axes]
finger = ["index", "thumb"]
"target.angle" = [0.1, 0.2, 0.3]
"""

TIMING = {"tick_us_median", "tick_us_p99", "wall_s", "worker"}


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("spec") / "tiny.toml"
    p.write_text(SPEC)
    return p


def _sweep(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "sweep", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        cwd=cwd,
    )


def _run(spec_file: Path, backend: str, out: Path, episode_fn: Any = None) -> list[dict]:
    spec = load_sweep(spec_file)
    jobs = make_sweep_jobs(spec.name, spec.expand(), [load_recipe("qp_direction")])
    b = make_backend(backend, 2, episode_fn=episode_fn)
    b.start()
    try:
        table = ResultTable(out, spec.swept_fields)
        run_sweep(jobs, b, table)
    finally:
        b.stop()
    return table.sorted_rows()


def _same(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in set(a) - TIMING:
        x, y = a[k], b[k]
        if isinstance(x, float) and isinstance(y, float):
            assert x == pytest.approx(y, rel=1e-6, abs=1e-9), k
        else:
            assert x == y, k


@pytest.fixture(scope="module")
def joblib_rows(spec_file: Path, tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    return _run(spec_file, "joblib", tmp_path_factory.mktemp("joblib"))


def test_joblib_sweep_rows_hold_fields_and_metrics(joblib_rows: list[dict]) -> None:
    assert len(joblib_rows) == 6
    assert [r["episode"] for r in joblib_rows] == list(range(6))
    for r in joblib_rows:
        assert r["error"] is None
        assert set(EPISODE_KEYS) <= set(r)
        assert {"target.angle", "object.friction", "approach.q_contact", "sensor.rate_hz"} <= set(r)
        assert r["wall_s"] > 0
    assert [r["finger"] for r in joblib_rows] == ["index"] * 3 + ["thumb"] * 3
    assert json.loads(joblib_rows[3]["approach.q_contact"]) == [1.0, 0.3, 0.4, 0.4]
    assert sum(r["success"] for r in joblib_rows) >= 5  # the QP on easy targets


def test_one_worker_and_a_local_ray_give_the_same_results(
    spec_file: Path, joblib_rows: list[dict], tmp_path: Path
) -> None:
    pytest.importorskip("ray")
    ray_rows = _run(spec_file, "ray", tmp_path / "ray")
    for a, b in zip(joblib_rows, ray_rows, strict=True):
        _same(a, b)
    # and one worker, in this process's own way of running an episode
    spec = load_sweep(spec_file)
    job = make_sweep_jobs(spec.name, spec.expand(), [load_recipe("qp_direction")])[4]
    direct = run_job(job.job, None, figures=False)
    for k, v in direct.items():
        if k not in TIMING and isinstance(v, float):
            assert ray_rows[4][k] == pytest.approx(v, rel=1e-6, abs=1e-9), k


def _dies(job: Any, marker: str, once: bool) -> dict[str, Any]:
    """Run the episode, except that the 'tiny_0001' one kills its worker (on every attempt,
    or only on the first)."""
    if job.scenario.name == "tiny_0001":
        first = not os.path.exists(marker)
        Path(marker).touch()
        if first or not once:
            os._exit(3)
    return run_job(job, None, figures=False)


@pytest.mark.parametrize("backend", ["joblib", "ray"])
def test_a_worker_that_dies_is_retried_once_then_recorded(backend: str, tmp_path: Path) -> None:
    import cloudpickle  # joblib's own dependency

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # loky's pickler
    if backend == "ray":
        ray = pytest.importorskip("ray")
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray's own copy
    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(
        SPEC.replace('"target.angle" = [0.1, 0.2, 0.3]', '"target.angle" = [0.1, 0.2]')
    )
    always = functools.partial(_dies, marker=str(tmp_path / "a"), once=False)
    rows = _run(spec_file, backend, tmp_path / "always", episode_fn=always)
    assert len(rows) == 4
    bad = [r for r in rows if r["error"]]
    assert [r["scenario"] for r in bad] == ["tiny_0001"]
    assert "worker died twice" in bad[0]["error"] and bad[0]["success"] is False
    assert all(
        r["error"] is None and r["theta_meas_final_rad"] is not None for r in rows if r not in bad
    )
    once = functools.partial(_dies, marker=str(tmp_path / "b"), once=True)
    rows = _run(spec_file, backend, tmp_path / "once", episode_fn=once)
    assert all(r["error"] is None for r in rows)  # the retry succeeded


def test_batches_are_whole_episodes_of_a_few_seconds() -> None:
    spec = load_sweep("random")
    jobs = make_sweep_jobs(spec.name, spec.expand(), [{"name": "a"}, {"name": "b"}])
    batches = plan_batches(jobs, workers=2)
    sizes = {len(b) for b in batches}
    assert max(sizes) * 4.0 <= 30.0 + 1e-9 and len(batches) >= 8
    assert [j.key for b in batches for j in b] == [j.key for j in jobs]
    assert plan_batches(jobs[:6], workers=2) == [[j] for j in jobs[:6]]


def test_command_table_json_resume_and_report(spec_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    js = tmp_path / "sweep.json"
    r = _sweep(
        str(spec_file), "--formulation", "qp_direction", "--workers", "2", "--out", str(out),
        "--json", str(js),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    frame, swept = read_table(out)
    assert len(frame) == 6 and swept == ["finger", "target.angle"]
    assert frame["success"].dtype == bool and frame["target.angle"].dtype == float
    csv = __import__("pandas").read_csv(out / "results.csv")
    assert list(csv.columns) == list(frame.columns)
    doc = json.loads(js.read_text())
    assert set(doc) >= {"suite", "formulations", "episodes", "summary"}
    assert doc["summary"]["qp_direction"]["episodes"] == 6
    assert 0.0 <= doc["summary"]["qp_direction"]["success_rate"] <= 1.0
    for e in doc["episodes"]:
        assert set(EPISODE_KEYS) <= set(e) and {"finger", "target.angle"} <= set(e)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"] == "sweep" and manifest["inputs"]["spec_hash"]
    assert manifest["inputs"]["formulations"] == ["qp_direction"]
    assert str(spec_file.resolve()) in manifest["files"]  # hashed, like a comparison's inputs
    assert (out / "report.md").is_file() and (out / "success_by_axis.png").is_file()
    from qpfinger.scenario import load_suite

    again = load_suite(out / "scenarios.toml")  # one scenario runs alone from it
    assert [s.name for s in again.scenarios] == [f"tiny_{i:04d}" for i in range(6)]
    # an interruption leaves the parts of finished batches: drop half, resume
    parts = sorted((out / "parts").glob("*.json"))
    assert len(parts) == 6  # one episode per batch here
    kept = {json.loads(p.read_text())[0]["episode"]: json.loads(p.read_text())[0] for p in parts}
    old = {json.loads(p.read_text())[0]["episode"] for p in parts[:3]}
    for p in parts[3:]:
        p.unlink()
    (out / "results.parquet").unlink()
    started = _fenced(out / "report.md")[0]
    assert "--workers 2" in started and "--resume" not in started
    r = _sweep("--resume", str(out))
    assert r.returncode == 0, r.stderr
    assert "3 episodes run (3 already done)" in " ".join(r.stdout.split())  # a result: stdout
    assert "(2 workers)" in r.stderr  # the run's --workers 2, kept on resume
    assert _fenced(out / "report.md") == [
        started,
        f"# resumed (or redrawn) with: {_line('--resume', out)}",
    ]
    frame2, _ = read_table(out)
    assert len(frame2) == 6
    for e in old:  # the finished episodes were not run again
        assert frame2.loc[frame2["episode"] == e, "worker"].item() == kept[e]["worker"]
    for col in ("theta_meas_final_rad", "slip_distance_mm", "normal_force_rel_error"):
        assert np.allclose(frame2[col].to_numpy(float), frame[col].to_numpy(float), atol=1e-9)
    # a resume that would run something else stops
    r = _sweep("--resume", str(out), "--formulation", "paper_proportional")
    assert r.returncode == 2 and "formulations" in r.stderr
    changed = tmp_path / "changed"
    shutil.copytree(out, changed)
    spec_file2 = tmp_path / "tiny2.toml"
    spec_file2.write_text(SPEC)
    m = json.loads((changed / "manifest.json").read_text())
    m["inputs"]["spec_hash"] = "0" * 64
    (changed / "manifest.json").write_text(json.dumps(m))
    r = _sweep("--resume", str(changed))
    assert r.returncode == 2 and "changed since" in r.stderr
    # --report redraws from the table alone
    for f in out.glob("*.png"):
        f.unlink()
    (out / "report.md").unlink()
    r = _sweep("--report", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "report.md").is_file() and (out / "success_by_axis.png").is_file()
    assert _fenced(out / "report.md")[0] == started  # the command that made the table
    assert f"report: {out / 'report.md'}" in r.stdout.splitlines()
    r = _sweep("--report", str(out), "--formulation", "paper_proportional")
    assert r.returncode == 2 and "--formulation would be ignored" in r.stderr, r.stderr
    # compare-controllers on a sweep folder names the command that resumes it
    r = subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "compare", "--resume", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 2 and f"qpfinger sweep --resume {out}" in r.stderr, r.stderr


def _fenced(report: Path) -> list[str]:
    """The command lines a report records (its first fenced block)."""
    lines = report.read_text().splitlines()
    start = lines.index("```") + 1
    return lines[start : lines.index("```", start)]


def _line(*args: object) -> str:
    import shlex

    return shlex.join(["qpfinger", "sweep", *map(str, args)])


def test_report_from_a_small_table(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rows = []
    for i in range(40):
        finger = ["index", "thumb"][i % 2]
        angle = float(rng.uniform(-0.5, 0.5))
        fn = float(rng.uniform(0.2, 3.0))
        for form in ("qp", "paper"):
            ok = form == "qp" and fn < 2.0
            rows.append(
                {
                    "episode": i, "grid_point": 0, "sample": i, "scenario": f"s_{i}",
                    "formulation": form, "finger": finger, "target.angle": angle,
                    "target.normal_force": fn, "object.shape": ["box", "sphere"][i % 3 == 0],
                    "success": ok, "theta_meas_final_rad": 0.02 if ok else 0.3,
                    "theta_true_final_rad": 0.1 if i % 4 else 0.03,
                    "calibration": ["none", "in_situ"][i % 2],
                    "normal_force_rel_error": 0.05, "force_feasible": fn < 2.5,
                    "failure_reason": "" if ok else "slip 1.20 mm > 0.5 mm in the direction "
                    "phase; theta_meas_final 0.300 rad > 0.05",
                    "error": None,
                }
            )  # fmt: skip
    from qpfinger.experiments.sweep_table import write_table

    swept = ["finger", "target.angle", "target.normal_force", "object.shape"]
    write_table(tmp_path, rows, swept)
    frame, got = read_table(tmp_path)
    assert got == swept
    report = write_sweep_report(tmp_path, frame, got).read_text()
    rate = np.mean([r["success"] for r in rows if r["formulation"] == "qp"])
    assert f"| qp | 40 | {rate:.0%} |" in report and "| paper | 40 | 0% |" in report
    assert "| slip in the direction phase | " in report
    # per calibration mode on the true force; the force-infeasible targets apart
    assert "## Success per calibration mode, on the true force" in report
    n_inf = sum(1 for r in rows if r["formulation"] == "qp" and not r["force_feasible"])
    assert f"| qp | force-infeasible targets | {n_inf} |" in report
    insitu = [r for r in rows if r["formulation"] == "qp" and r["calibration"] == "in_situ"]
    ok_dir = np.mean([r["theta_true_final_rad"] <= 0.05 for r in insitu])
    assert f"| qp | in_situ | {len(insitu)} |" in report and f"| {ok_dir:.0%} | 100% |" in report
    pngs = sorted(p.name for p in tmp_path.glob("heatmap_*.png"))
    assert len(pngs) == 3  # pairs of the three axes besides the finger
    assert "heatmap_target.angle__target.normal_force.png" in pngs
    assert "## Worst scenarios" in report and "s_" in report.split("## Worst scenarios")[1]


def test_report_wording_failure_kinds_plurals_and_no_empty_tables(tmp_path: Path) -> None:
    """Failure kinds drop the numbers and their units; a formulation without failures says
    so instead of printing a table header alone; counts agree with their nouns; an error
    text is cut at a word boundary."""
    from qpfinger.experiments.sweep_report import reason_kinds
    from qpfinger.experiments.sweep_table import write_table
    from qpfinger.experiments.wording import plural, shorten

    reason = (
        "normal force 0.312 N is 38% off its target 0.500 N (> 20%); slip 1.20 mm > 0.5 mm in "
        "the direction phase; theta_true_final 0.1 rad > 0.05 (calibrated: in_situ)"
    )
    assert reason_kinds(reason, None) == [
        "normal force is off its target",
        "slip in the direction phase",
        "theta_true_final",
    ]
    assert plural(1, "failure") == "1 failure" and plural(2, "worker") == "2 workers"
    cut = shorten("RuntimeError: the worker vanished while stepping the world", 30)
    assert cut == "RuntimeError: the worker…" and len(cut) <= 30
    rows = [
        {"episode": i, "grid_point": 0, "sample": i, "scenario": f"s_{i}", "formulation": form,
         "finger": "index", "target.angle": 0.1 * i, "success": form == "qp",
         "theta_meas_final_rad": 0.01, "theta_true_final_rad": 0.02,
         "failure_reason": "" if form == "qp" else reason, "error": None}
        for i in range(2) for form in ("qp", "paper")
    ]  # fmt: skip
    write_table(tmp_path, rows, ["target.angle"])
    frame, swept = read_table(tmp_path)
    report = write_sweep_report(tmp_path, frame, swept).read_text()
    assert "2 scenarios x 2 formulations = 4 episodes" in report
    assert "**qp**: no failures" in report and "**paper** (2 failures)" in report
    assert "**qp**: none of 2 episodes failed" in report
    lines = report.splitlines()
    for i, line in enumerate(lines[:-1]):
        if line.startswith("|---"):
            assert lines[i + 1].startswith("| "), f"a table without rows after {lines[i - 1]}"


def _alive(pid: int) -> bool:
    """The process runs (a zombie, killed and not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads worker processes from /proc")
def test_ctrl_c_stops_the_workers_within_1_s_and_keeps_every_finished_episode(
    tmp_path: Path,
) -> None:
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while a batch of
    two episodes is half done: the worker is gone within 1 s, the episode it finished is
    kept (written per episode, not per batch), and the message gives the --resume command."""
    import signal
    import time

    spec = tmp_path / "stop.toml"
    spec.write_text(
        SPEC.replace("duration = 1.2", "duration = 1.0")
        .replace('finger = ["index", "thumb"]', 'finger = ["index"]')
        .replace("[0.1, 0.2, 0.3]", "[0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45]")
    )  # 8 episodes, 1 worker: batches of 2
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "qpfinger.cli", "sweep", str(spec), "--formulation",
         "qp_direction", "--workers", "1", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        parts: list[Path] = []
        while not parts and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            parts = [p for p in (out / "parts").glob("*.json") if not p.name.startswith(".")]
        assert parts, "no episode was written before its batch ended"
        (row,) = json.loads(parts[0].read_text())
        worker = int(str(row["worker"]).rsplit(":", 1)[1])
        assert _alive(worker)  # the batch's second episode is running
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        while _alive(worker) and time.monotonic() - t0 < 10:
            time.sleep(0.01)
        stopped = time.monotonic() - t0
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert stopped < 1.0, f"the worker ran on {stopped:.2f} s after Ctrl-C"
    assert proc.returncode == 130, err
    assert f"resume with: qpfinger sweep --resume {out}" in err, err
    kept = ResultTable(out).done()
    assert len(parts) <= len(kept) < 8 and f"{row['episode']}:qp_direction" in kept
    frame, _ = read_table(out)  # the table holds them too
    assert set(frame["episode"]) >= {row["episode"]}


def test_sweep_figures_read_at_a_glance() -> None:
    """The heat map: a colour bar, successes/episodes in every cell, cells with a target
    outside the cone hatched and starred, units on the axes, a title in the figure; the
    per-axis figure: a panel for the finger, the count of every point, units, percentages."""
    import matplotlib.pyplot as plt
    import pandas as pd

    from qpfinger.experiments.sweep_report import heatmap_of, success_by_axis_of

    rows = [
        {"formulation": "qp", "finger": f, "target.angle": a, "target.normal_force": fn,
         "success": a < 0.3, "feasible": a < 0.4}
        for f in ("index", "thumb") for a in (0.1, 0.2, 0.45) for fn in (0.5, 1.0, 1.0)
    ]  # fmt: skip
    frame = pd.DataFrame(rows)
    fig = heatmap_of(frame, "target.angle", "target.normal_force")
    try:
        panels = [ax for ax in fig.axes if ax.get_title()]
        (bar,) = [ax for ax in fig.axes if not ax.get_title()]
        assert bar.get_ylabel() == "success rate"
        assert panels[0].get_xlabel() == "target.angle [rad]"
        assert panels[0].get_ylabel() == "target.normal_force [N]"
        texts = sorted(t.get_text() for t in panels[0].texts)
        assert texts == ["0/1*", "0/2*", "1/1", "1/1", "2/2", "2/2"]
        assert len(panels[0].patches) == 2  # the two cells at 0.45 rad, outside the cone
        assert "outside the friction cone" in fig.get_suptitle()
    finally:
        plt.close(fig)
    fig = success_by_axis_of(frame, ["target.angle", "finger"])
    try:
        angle, finger = fig.axes[:2]
        assert angle.get_xlabel() == "target.angle [rad]" and finger.get_xlabel() == "finger"
        assert [t.get_text() for t in finger.get_xticklabels()] == ["index", "thumb"]
        assert [t.get_text() for t in finger.texts] == ["n=9", "n=9"]
        assert [t.get_text() for t in angle.texts] == ["n=6", "n=6", "n=6"]
        assert angle.yaxis.get_major_formatter()(0.25, 0) == "25%"
        assert [t.get_text() for t in fig.legends[0].get_texts()] == ["qp"]
    finally:
        plt.close(fig)


FAILING_BLOCK = """
import os
from typing import ClassVar

from qpfinger.control.qp import Scope, Task, register_block


@register_block
class FailsInWorkers(Task):
    name: ClassVar[str] = "fails_in_workers"
    scope: ClassVar[Scope] = "contact"

    def __init__(self, contact, weight: float = 1.0) -> None:
        # a sweep's workers run with one thread per pool (worker_environment): there the
        # controller cannot be built, so every episode is an error row
        if os.environ.get("OMP_NUM_THREADS") == "1":
            raise RuntimeError("this block does not build in a worker")
        super().__init__(1, weight)
        self.contact = contact

    def variables(self):
        return (self.contact.chain.qdd,)

    def compute(self) -> None:
        self.out[0][:] = 0.0
        self.out[1][:] = 0.0
"""


def test_a_sweep_with_error_rows_writes_its_report_and_exits_1(tmp_path: Path) -> None:
    (tmp_path / "fails.py").write_text(FAILING_BLOCK)
    (tmp_path / "fails.toml").write_text(
        'controller = "qp"\nextends = "qp_direction"\nname = "fails"\nplugins = ["fails.py"]\n'
        "[tasks.fails_in_workers]\nweight = 1.0\n"
    )
    spec = tmp_path / "two.toml"
    spec.write_text(SPEC.replace('finger = ["index", "thumb"]', 'finger = ["index"]').replace(
        "[0.1, 0.2, 0.3]", "[0.1, 0.2]"))  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "sweep", str(spec), "--formulation",
         str(tmp_path / "fails.toml"), "--workers", "1", "--out", str(out)],
        capture_output=True, text=True, timeout=600, env={**env, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    frame, _ = read_table(out)
    assert len(frame) == 2 and frame["error"].str.contains("does not build in a worker").all()
    assert "| error: " in (out / "report.md").read_text()  # the failure class of the rows


# -- bad input ---------------------------------------------------------------------------
def test_an_unreachable_ray_address_is_one_line_and_writes_nothing(
    spec_file: Path, tmp_path: Path
) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "never"
    r = _sweep(str(spec_file), "--backend", "ray", "--address", "127.0.0.1:9", "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "unreachable" in r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "what"),
    [
        (["--backend", "dask"], "unknown backend 'dask'; valid: joblib, ray"),
        (["--workers", "0"], "--workers must be >= 1"),
        (["--address", "x:1"], "--address needs --backend ray"),
        (["--formulation", "nope"], "nope"),
    ],
)
def test_bad_options_exit_2(spec_file: Path, tmp_path: Path, args: list[str], what: str) -> None:
    r = _sweep(str(spec_file), "--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2 and what in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_bad_specs_and_folders_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.replace('"target.angle"', '"target.angel"'))
    r = _sweep(str(bad))
    assert r.returncode == 2 and "unknown axis 'target.angel'" in r.stderr
    assert "target.angle" in r.stderr
    r = _sweep("--resume", str(tmp_path))
    assert r.returncode == 2 and "not a sweep folder" in r.stderr
    r = _sweep("--report", str(tmp_path))
    assert r.returncode == 2 and "no sweep table" in r.stderr
    f = tmp_path / "file"
    f.write_text("x")
    r = _sweep(str(bad).replace("bad", "x"), "--out", str(f))
    assert r.returncode == 2


def test_the_throughput_benchmark_runs() -> None:
    """The machinery of benchmarks/bench_sweep.py (numbers are read there, never asserted)."""
    from qpfinger.experiments.sweep_benchmark import benchmark_sweep, format_sweep_benchmark

    r = benchmark_sweep(episodes=2, workers=(1,), backends=("joblib",))
    run = r["runs"]["joblib_1"]
    assert r["episodes"] == 2 and run["workers"] == 1 and run["speedup"] == 1.0
    assert run["episodes_per_s"] > 0 and run["mean_episode_s"] > 0
    assert "joblib_1" in format_sweep_benchmark(r)
