"""The default suite covers what it says: most targets inside the friction cone (set from the
contact normal), a few of the paper's relative targets, and only the ``*_outside_cone``
scenarios outside the cone; the QP controller passes all of it."""

from __future__ import annotations

import math

import pytest

from qpfinger.experiments.compare import make_jobs, run_jobs, summarise
from qpfinger.scenario import load_suite

QP_MARGIN = 0.1  # [-] the QP recipes' friction margin: their cone is atan(mu - 0.1)


def test_the_targets_are_mostly_inside_the_cone_by_construction() -> None:
    suite = load_suite("default.toml")
    normal = [s for s in suite.scenarios if s.target.frame == "normal"]
    relative = [s for s in suite.scenarios if s.target.frame == "relative"]
    outside = [s for s in suite.scenarios if s.name.endswith("_outside_cone")]
    assert len(suite.scenarios) == 15
    assert len(normal) > len(suite.scenarios) / 2  # most
    assert 3 <= len(relative) <= 6  # the paper's definition, kept in a few
    assert len(outside) == 2
    for s in normal:
        cone = math.atan(s.friction_estimate - QP_MARGIN)
        if s in outside:
            assert abs(s.target.angle) > math.atan(s.friction_estimate) + 0.1, s.name
        else:  # inside with room for a few degrees of normal-estimation error
            assert abs(s.target.angle) <= cone - 0.1, (s.name, s.target.angle, cone)


@pytest.mark.slow
def test_the_qp_passes_the_default_suite_with_the_intended_feasibility() -> None:
    jobs = make_jobs([load_suite("default.toml")], ["qp_direction.toml"])
    episodes = run_jobs(jobs, out_dir=None, n_jobs=2)
    infeasible = sorted(e["scenario"] for e in episodes if e["feasible"] is False)
    assert infeasible == ["index_flat_outside_cone", "thumb_flat_outside_cone"]
    failed = {e["scenario"]: e["failure_reason"] or e["error"] for e in episodes}
    failed = {k: why for k, why in failed.items() if why}
    assert not failed
    s = summarise(episodes)["qp_direction"]
    assert (s["feasible"], s["infeasible"]) == (13, 2)
    assert s["success_rate_feasible"] == 1.0 and s["success_rate_infeasible"] == 1.0
