"""The faults suite with the QP controller: nothing unsafe reaches the hand, every injected
fault is detected and recorded, the task recovers after every transient fault, and
"recovered" means the task recovered."""

from __future__ import annotations

from pathlib import Path

import pytest

from qpfinger.experiments.compare import make_jobs, run_jobs
from qpfinger.experiments.faults_report import faults_table
from qpfinger.scenario import load_suite


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], list[dict]]:
    out = tmp_path_factory.mktemp("faults")
    jobs = make_jobs([load_suite("faults.toml")], ["qp_direction.toml"])
    episodes = run_jobs(jobs, Path(out), n_jobs=2)
    return episodes, faults_table(Path(out), episodes)


def test_nothing_unsafe_is_ever_commanded(run: tuple[list[dict], list[dict]]) -> None:
    episodes, _ = run
    assert len(episodes) >= 13
    for e in episodes:
        assert e["error"] is None, e
        assert e["nonfinite_commands"] == 0, e["scenario"]
        assert e["max_torque_ratio"] <= 1.0 + 1e-12, e["scenario"]
        assert e["mujoco_warnings"] == 0, e["scenario"]


def test_every_injected_fault_is_detected(run: tuple[list[dict], list[dict]]) -> None:
    _, rows = run
    kinds = {r["fault"] for r in rows}
    assert {
        "nan_frames",
        "drop_frames",
        "freeze_sensor",
        "saturate",
        "extra_latency",
        "noise",
        "friction_drop",
        "bump",
        "mass_mismatch",
        "joint_friction",
        "torque_offset",
        "solver_fail",
    } <= kinds
    missed = [(r["scenario"], r["fault"]) for r in rows if r["detected"] is not True]
    assert not missed


TRANSIENT = ("nan_frames", "drop_frames", "freeze_sensor", "saturate", "solver_fail", "bump")


def test_the_task_recovers_within_a_second_of_every_transient_fault(
    run: tuple[list[dict], list[dict]],
) -> None:
    """After NaN, dropped, frozen or saturated frames, a solver failure or a bump, the QP has
    theta_meas back within 0.05 rad, in contact and without slip within 1 s."""
    _, rows = run
    for r in rows:
        if r["fault"] in TRANSIENT:
            assert r["recovered"] is True, r
            assert 0.0 <= r["time_to_recover_s"] <= 1.0, r


def test_recovered_means_the_task_recovered(run: tuple[list[dict], list[dict]]) -> None:
    """On real episodes: a persistent fault counts as recovered exactly when the episode ends
    on target (its final theta_meas, from the metrics, within 0.05 rad)."""
    episodes, rows = run
    by_name = {e["scenario"]: e for e in episodes}
    assert {r["recovered"] for r in rows} == {True, False}  # the table tells them apart
    for r in rows:
        e = by_name[r["scenario"]]
        if r["persistent"]:
            if e["theta_meas_final_rad"] > 0.05:
                assert r["recovered"] is False, (r, e["theta_meas_final_rad"])
            if r["recovered"]:
                assert e["theta_meas_final_rad"] <= 0.05, r
    # an episode that misses its target under a persistent fault (noise x5, the friction
    # drop, ...) is never "recovered" (all 13 were before recovery meant the task)
    for r in rows:
        reason = by_name[r["scenario"]]["failure_reason"] or ""
        if r["persistent"] and "theta_meas_final" in reason:
            assert not r["recovered"], r
