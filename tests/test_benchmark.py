"""Tests of the benchmark machinery (``qpfinger bench``) and of the TSID comparison.

No test asserts a speed: timings depend on the machine. They check that the machinery runs,
that the JSON has the documented schema, and that TSID and our QP give the same torques where
the two formulations coincide (skipped when TSID is not installed: it is a bench extra).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from qpfinger.exceptions import QPFingerError
from qpfinger.experiments import benchmark
from qpfinger.experiments.benchmark import BenchSettings, summary, time_calls
from qpfinger.experiments.tsid_peer import (
    MissingDependencyError,
    import_tsid,
    tsid_available,
)

REQUIRED_STAGES = (
    "tactile_sensor", "contact_estimation", "contact_estimation_calibrated", "stability",
    "qp_assembly", "qp_solve_fast", "qp_solve_proxsuite_warm", "qp_solve_proxsuite_cold",
    "qp_solve_daqp_warm", "qp_solve_daqp_direct",
    "qp_solve_qpsolvers_proxqp", "qp_solve_qpsolvers_daqp", "control_tick_qp",
    "control_tick_baseline", "control_tick_in_loop", "control_tick_in_loop_any",
    "hand_model_update", "joint_force_estimation",
    *(f"tick_{part}" for part in benchmark.TICK_PARTS),
    "control_tick_hand_qp_1", "control_tick_hand_qp_2", "control_tick_hand_qp_3",
    "control_tick_hand_qp_4", "qp_hand_4",
)  # fmt: skip
"""Every stage the issues' targets and the per-stage breakdown name."""
REQUIRED_RATIOS = (
    "qp_warm_vs_fastest_cold", "qp_fast_vs_qpsolvers_proxqp", "control_tick_baseline_vs_qp",
    "control_tick_in_loop_vs_control_tick_qp", "control_tick_hand_qp_4_vs_1",
)  # fmt: skip

TINY = replace(BenchSettings.quick(), samples=30, warmup=5, qp_ticks=15, replay_rounds=1,
               episode_duration=0.8, scaling_ticks=12)  # fmt: skip


def _finite_numbers(node: Any) -> bool:
    if isinstance(node, dict):
        return all(_finite_numbers(v) for v in node.values())
    if isinstance(node, list | tuple):
        return all(_finite_numbers(v) for v in node)
    if isinstance(node, float):
        return math.isfinite(node)
    return True


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="qpfinger")
    parser.add_argument("--debug", action="store_true")
    benchmark.register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_time_calls_and_summary() -> None:
    calls: list[int] = []
    t = time_calls(calls.append, 20, warmup=3)
    assert t.shape == (20,) and np.all(t >= 0.0)
    assert calls == [0, 1, 2, *range(20)]
    s = summary([1.0, 2.0, 3.0, 100.0])
    assert s["median_us"] == 2.5 and s["n"] == 4 and s["p99_us"] <= 100.0
    assert summary([])["n"] == 0


def test_machine_info_has_the_schema() -> None:
    m = benchmark.machine_info()
    for key in ("cpu", "cores", "python", "versions"):
        assert key in m
    for pkg in ("numpy", "pin", "mujoco", "proxsuite", "qpsolvers"):
        assert pkg in m["versions"]


def test_cli_quick_json_has_the_schema(capsys: pytest.CaptureFixture[str],
                                       monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.setattr(BenchSettings, "quick", classmethod(lambda cls: TINY))
    from qpfinger.cli import _run

    assert _run(_parser(), ["bench", "--quick", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= {"machine", "stages", "ratios", "closed_loop_rtf", "targets"}
    for stage in REQUIRED_STAGES:
        s = result["stages"][stage]
        assert s["median_us"] > 0.0 and s["p99_us"] >= s["median_us"] and s["n"] > 0
    for ratio in REQUIRED_RATIOS:
        assert result["ratios"][ratio] > 0.0, ratio
    # the tick's parts are timed inside the same ticks: they add up to about the tick
    stages = result["stages"]
    parts = sum(stages[f"tick_{p}"]["median_us"] for p in benchmark.TICK_PARTS)
    assert 0.3 * stages["control_tick_qp"]["median_us"] < parts
    assert all(stages[f"tick_{p}"]["n"] == stages["control_tick_qp"]["n"]
               for p in benchmark.TICK_PARTS)  # fmt: skip
    # the warm paths against the cold solvers on every problem of the bench
    problem = result["qp_problem"]
    assert problem["fast_backend"] == "daqp_warm"
    for backend in benchmark.WARM_BACKENDS:
        for label in ("trajectories", "stress"):
            c = problem["warm_path"][backend][label]
            assert c["problems"] > 0 and c["false_infeasible"] == 0, (backend, label, c)
            assert c["max_abs_dx"] < 1e-6
    assert problem["warm_false_infeasible"] == 0
    assert "qp_hand_4 median <= 300 us" in result["targets"]
    # the in-loop tick is the runner's own tick_us: its direction-phase ticks, some with a frame
    loop = result["stages"]
    assert 0 < loop["control_tick_in_loop"]["n"] < loop["control_tick_in_loop_any"]["n"]
    assert result["closed_loop_rtf"] > 0.0
    assert result["episode"]["solver_failures"] == 0
    assert _finite_numbers(result)
    assert set(result["targets"]) == set(benchmark.TARGETS)
    assert result["targets"]["control_tick_qp <= 1.5x TSID's tick"]["met"] is None  # not run
    assert result["targets"]["4 contacts <= 3x the 1-contact tick"]["met"] is None
    assert result["targets"]["warm QP path never infeasible where a cold solve solves"]["met"]


def test_cli_human_report(capsys: pytest.CaptureFixture[str],
                          monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    fake = {
        "machine": {"cpu": "x", "cores": 2, "python": "3.11"},
        "stages": {s: {"median_us": 1.0, "p99_us": 2.0, "n": 3} for s in REQUIRED_STAGES},
        "ratios": {"qp_fast_vs_qpsolvers_proxqp": 3.0},
        "closed_loop_rtf": 5.0,
        "episode": {"scenario": "s", "duration_s": 1.0, "wall_s": 0.2},
    }
    fake["targets"] = benchmark.check_targets(fake)
    monkeypatch.setattr(benchmark, "run_benchmarks", lambda *a, **k: fake)
    from qpfinger.cli import _run

    assert _run(_parser(), ["bench", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "qp_solve_fast" in out and "MISSED" in out and "not run" in out


def test_bad_repeat_is_a_user_error(capsys: pytest.CaptureFixture[str]) -> None:
    from qpfinger.cli import _run

    assert _run(_parser(), ["bench", "--repeat", "1"]) == 2
    assert "--repeat" in capsys.readouterr().err


def test_scaling_machinery(hand_model: Any) -> None:
    fingers = benchmark.bench_scaling_fingers(TINY, hand_model)
    for variant in ("qp_per_finger", "qp_stacked", "per_finger_qp"):
        assert set(fingers[variant]) == {"1", "2", "4"}
        assert all(v["n"] == TINY.scaling_ticks for v in fingers[variant].values())
    # one stacked QP and one QP per finger solve the same (separable) problem
    for v in fingers["qp_stacked"].values():
        assert v["max_tau_difference_Nm"] < 1e-4
    assert fingers["project_uses"] == "per_finger_qp"
    # the grasp's target: 4 contacts against 1
    pf = fingers["per_finger_qp"]
    assert fingers["tick_4_vs_1"] == round(pf["4"]["median_us"] / pf["1"]["median_us"], 2)
    assert fingers["qp_stacked_4_vs_1"] > 0.0
    taxels = benchmark.bench_scaling_taxels(TINY)
    assert set(taxels) == {"30", "120"}


def test_scaling_contacts_are_seen_by_every_fingertip() -> None:
    """The multi-finger tick is only a measure of N QP controllers if every fingertip's
    simulated sensor sees its synthetic contact (a contact off the taxel pad would leave that
    controller in its approach phase)."""
    from qpfinger.tactile import ContactEstimator, TactileSensorSettings, TaxelLayout, XelaSensor
    from qpfinger.types import FINGERS, ContactPoint

    ticks = benchmark._finger_ticks(20, seed=0)
    for f in FINGERS:
        sensor = XelaSensor(TaxelLayout.load(f), TactileSensorSettings(seed=1))
        estimator = ContactEstimator.from_sensor(sensor, calibrated=False)
        for k, tk in enumerate(ticks[f]):
            kin = tk.kinematics
            force = tk.normal_force * tk.measured / float(tk.measured @ tk.normal)
            frame = sensor.measure(k / 150.0, [ContactPoint(kin.p_point, tk.normal, force, 0.0)],
                                   kin.p_tip, kin.R_WE)  # fmt: skip
            assert estimator.estimate(frame, kin.R_WE).valid, (f, k, estimator.last_reason)


def test_dense_layout_has_120_valid_taxels() -> None:
    layout = benchmark.dense_layout("index")
    assert layout.n_taxels == 120
    assert layout.nearest_neighbour_distances().min() > 1e-4  # no two taxels on top


def test_check_targets_reads_paths() -> None:
    r = {"stages": {"control_tick_qp": {"median_us": 50.0, "p99_us": 400.0}},
         "ratios": {"qp_warm_vs_fastest_cold": 0.9, "control_tick_baseline_vs_qp": 0.6},
         "qp_problem": {"warm_false_infeasible": 0}, "closed_loop_rtf": 10.0}  # fmt: skip
    t = benchmark.check_targets(r)
    assert t["control_tick_qp median <= 60 us"]["met"] is True
    assert t["control_tick_qp p99 <= 150 us"]["met"] is False
    assert t["warm QP path no slower than the fastest cold path"]["met"] is True
    assert t["warm QP path never infeasible where a cold solve solves"]["met"] is True
    assert t["control_tick_baseline <= 0.5x control_tick_qp"]["met"] is False
    assert t["closed_loop_rtf >= 20"]["met"] is False
    assert t["4 contacts <= 3x the 1-contact tick"]["met"] is None


def test_missing_tsid_is_a_clear_qpfinger_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "tsid", None)  # makes "import tsid" fail
    with pytest.raises(MissingDependencyError, match=r"benchmarks/README\.md") as info:
        import_tsid()
    assert isinstance(info.value, QPFingerError)
    assert not tsid_available()


def test_bench_tsid_without_tsid_exits_2(monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    monkeypatch.setitem(sys.modules, "tsid", None)
    from qpfinger.cli import _run

    assert _run(_parser(), ["bench", "--quick", "--tsid"]) == 2
    assert "tsid" in capsys.readouterr().err


needs_tsid = pytest.mark.skipif(
    not tsid_available(), reason="tsid not installed or not usable (benchmarks/README.md)"
)


@needs_tsid
def test_tsid_agrees_on_torques_where_the_formulations_coincide() -> None:
    from qpfinger.experiments.tsid_peer import compare_agreement

    result = compare_agreement(n_states=100, seed=3)
    for config in ("reduced", "reduced_motion"):
        a = result[config]
        assert a["states"] == 100
        assert a["tau_max_abs"] < 1e-6, (config, a)  # [N m]; limits are 0.2-0.6 N m
        assert a["force_max_abs"] < 1e-5, (config, a)
    # the comparison covers active friction and torque constraints, not only free optima
    assert result["reduced"]["active_pyramid"] + result["reduced_motion"]["active_pyramid"] > 0
    # where they differ, they differ (the full recipe is not TSID's problem) ...
    assert result["full"]["tau_max_abs"] > result["reduced_motion"]["tau_max_abs"]
    # ... but only by what docs/benchmarks.md explains (pyramid, force task, weighted vs hard
    # contact): the rotation demand, orientation servo included, is the same on both sides
    assert result["full"]["tau_max_abs"] < 1e-3, result["full"]  # 0.5 % of the smallest limit


@needs_tsid
def test_tsid_timing_machinery() -> None:
    from qpfinger.experiments.tsid_peer import compare_timing

    t = compare_timing(ticks=20, rounds=1)
    for key in ("tsid_tick", "tsid_solve", "ours_tick", "ours_qp", "ours_tick_daqp"):
        assert t[key]["n"] == 20 and t[key]["median_us"] > 0.0
    assert t["ours_vs_tsid"] > 0.0
    assert t["tau_max_abs"] < 1e-5
