"""The faults suite with the QP controller: nothing unsafe reaches the hand, every injected
fault is detected and recorded, contact is recovered after a bump or a friction drop."""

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


def test_contact_is_recovered_after_bump_and_friction_drop(
    run: tuple[list[dict], list[dict]],
) -> None:
    _, rows = run
    world_faults = [r for r in rows if r["fault"] in ("bump", "friction_drop")]
    assert world_faults
    recovered = sum(r["recovered"] for r in world_faults) / len(world_faults)
    assert recovered >= 0.8
