"""The paper's law at its best: the gain sweep's machinery (a sweep over a suite's scenarios
and over recipe values), the metrics that tell a limit cycle from a stall, the switching
diagnosis in the closed loop, and the tuned recipe's per-finger gains."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from qpfinger.control.factory import build_controller
from qpfinger.control.recipe import load_recipe
from qpfinger.exceptions import ConfigError, UnknownNameError
from qpfinger.experiments.metrics import episode_metrics
from qpfinger.scenario import load_suite
from qpfinger.scenario.sweep import load_sweep, parse_sweep
from qpfinger.simulation.episode_log import SERIES_SHAPES, EpisodeLog
from qpfinger.simulation.runner import run_episode


def _spec(axes: dict[str, Any], base: dict[str, Any] | None = None, **top: Any) -> Any:
    if base is None:
        base = {"suite": "default"}
        if "base.scenario" not in axes:
            base["scenario"] = "index_flat_pad"
    return parse_sweep({"name": "t", "base": base, "axes": axes, **top})


# -- the sweep spec ---------------------------------------------------------------------------
def test_a_scenario_axis_runs_each_scenario_of_the_suite_with_its_own_fields() -> None:
    names = ["index_flat_pad", "thumb_sphere_side", "ring_cylinder_pad"]
    s = _spec({"base.scenario": names, "target.angle": [0.1, 0.2]})
    pts = s.expand()
    assert len(pts) == 6
    suite = load_suite("default")
    for p in pts:
        src = suite.get(p.values["base.scenario"])
        assert p.scenario.finger == src.finger
        assert p.scenario.object == src.object
        assert p.scenario.approach == src.approach
        assert p.scenario.seed == src.seed
        assert p.scenario.target.angle == p.values["target.angle"]
    assert [p.values["base.scenario"] for p in pts[::2]] == names
    assert "base.scenario" in s.swept_fields


def test_recipe_axes_make_named_variants_that_their_family_checks() -> None:
    s = _spec(
        {
            "base.scenario": ["index_flat_pad"],
            "recipe.gains.default.k_theta": [0.01, 0.03],
            "recipe.gains.thumb.k_s": [0.5, 1.0, 1.5],
        },
        formulations=["paper_proportional"],
    )
    assert s.formulations == ("paper_proportional",)
    assert len(s.expand()) == 1  # recipe axes add no scenario
    assert s.swept_fields == (
        "base.scenario",
        "recipe.gains.default.k_theta",
        "recipe.gains.thumb.k_s",
    )
    base = load_recipe("paper_proportional")
    variants = s.recipe_variants([base])
    assert len(variants) == 6
    assert variants[4]["name"] == "paper_proportional@k_theta=0.03,k_s=1"
    assert variants[4]["gains"]["default"]["k_theta"] == 0.03
    assert variants[4]["gains"]["thumb"] == {"k_s": 1.0}
    assert variants[4]["_swept"] == {
        "recipe.gains.default.k_theta": 0.03,
        "recipe.gains.thumb.k_s": 1.0,
    }
    assert base["gains"]["default"]["k_theta"] == 0.01  # the recipe itself is left alone
    c = build_controller(variants[4])  # the loader's keys never reach the family
    assert c.gains["thumb"].k_s == 1.0 and c.gains["thumb"].k_theta == 0.03
    assert c.gains["index"].k_s == base["gains"]["default"]["k_s"]
    # two axes that end alike are labelled by their paths
    s2 = _spec({"recipe.gains.index.k_s": [0.5], "recipe.gains.thumb.k_s": [0.7]})
    assert s2.recipe_variants([base])[0]["name"] == (
        "paper_proportional@gains.index.k_s=0.5,gains.thumb.k_s=0.7"
    )


@pytest.mark.parametrize(
    ("axes", "base", "match"),
    [
        ({"base.scenario": ["index_flat_pad"]}, {"finger": "index"}, "needs \\[base\\] suite"),
        (
            {"base.scenario": ["index_flat_pad"]},
            {"suite": "default", "scenario": "index_flat_pad"},
            "no \\[base\\] scenario",
        ),
        ({"base.scenario": "index_flat_pad"}, None, "list of distinct scenario names"),
        ({"base.scenario": ["index_flat_pad", "index_flat_pad"]}, None, "distinct"),
        ({"recipe.gains.default.k_s": {"uniform": [0.1, 1.0]}}, None, "a recipe axis is a grid"),
        ({"recipe.gains.default.k_s": []}, None, "a recipe axis is a grid"),
        ({"recipe.gains.default.k_s": [[0.1]]}, None, "distinct numbers, strings"),
        ({"recipe.": [1]}, None, "dotted path"),
        ({"recipe.gains..k_s": [1]}, None, "dotted path"),
    ],
)
def test_bad_scenario_and_recipe_axes_are_one_clear_error(
    axes: dict[str, Any], base: dict[str, Any] | None, match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        _spec({"target.angle": [0.1], **axes}, base=base)


def test_an_unknown_scenario_names_the_valid_ones() -> None:
    with pytest.raises(UnknownNameError, match="index_flat_pad"):
        _spec({"base.scenario": ["index_flat_pads"]})
    with pytest.raises(ConfigError, match=r"recipe\.<a recipe's dotted path>"):
        _spec({"target.angel": [0.1]})
    with pytest.raises(ConfigError, match="formulations must be a list"):
        _spec({"target.angle": [0.1]}, formulations="paper_proportional")


def test_the_shipped_gain_sweep_covers_the_default_suite() -> None:
    s = load_sweep("paper_gains")
    suite = load_suite("default")
    assert [p.values["base.scenario"] for p in s.expand()] == [sc.name for sc in suite.scenarios]
    assert s.formulations == ("paper_proportional",)
    variants = s.recipe_variants([load_recipe("paper_proportional")])
    assert len(variants) == 24
    for v in variants:
        build_controller(v)


# -- the sweep on the command line --------------------------------------------------------------
SPEC = """
name = "gains_tiny"
formulations = ["paper_proportional"]
[base]
suite = "regression"
duration = 1.2
[axes]
"base.scenario" = ["reg_thumb_flat_pad"]
"recipe.gains.default.k_s" = [0.4, 0.6]
"""


def _sweep(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "sweep", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )


def test_a_gain_sweep_runs_resumes_and_refuses_bad_gains(tmp_path: Path) -> None:
    spec = tmp_path / "gains_tiny.toml"
    spec.write_text(SPEC)
    out = tmp_path / "run"
    r = _sweep(str(spec), "--workers", "1", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = pd.read_csv(out / "results.csv")
    assert sorted(rows["formulation"]) == [
        "paper_proportional@k_s=0.4",
        "paper_proportional@k_s=0.6",
    ]
    assert sorted(rows["recipe.gains.default.k_s"]) == [0.4, 0.6]
    assert set(rows["base.scenario"]) == {"reg_thumb_flat_pad"}
    assert set(rows["finger"]) == {"thumb"}
    assert rows["error"].isna().all()
    # a stronger push presses harder: the variants really ran with their own gains
    by_ks = rows.set_index("recipe.gains.default.k_s")["normal_force_mean"]
    assert by_ks[0.6] > by_ks[0.4] + 0.05
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["inputs"]["base_formulations"] == ["paper_proportional"]
    again = _sweep("--resume", str(out), "--workers", "1", "--quiet")
    assert again.returncode == 0, again.stderr
    assert len(pd.read_csv(out / "results.csv")) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.replace("[0.4, 0.6]", "[0.4, -1.0]"))
    r = _sweep(str(bad), "--workers", "1", "--quiet", "--out", str(tmp_path / "bad"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "recipe variant paper_proportional@k_s=-1" in lines[0]
    assert ">= 0" in lines[0]
    assert not (tmp_path / "bad").exists()


# -- the metrics of a limit cycle ---------------------------------------------------------------
def _log(y: np.ndarray, theta: np.ndarray, dt: float = 0.003) -> EpisodeLog:
    n = len(y)
    s = {k: np.zeros((n, *shape)) for k, shape in SERIES_SHAPES.items()}
    s["t"] = np.arange(n) * dt
    s["phase"][100:] = 1
    s["in_contact"][50:] = 1
    s["normal_true_W"][:] = [0, 0, -1]
    s["f_true_W"][:] = [0, 0, -0.5]
    s["y"] = y
    s["theta_meas_ref"] = theta
    s["theta_true_ref"] = theta
    meta = {
        "scenario": {"name": "syn", "sensor": {"calibrated": False}},
        "controller": {"name": "c"},
        "finger": "index",
        "feasible": True,
        "normal_force_target": 0.5,
        "slip_threshold": 1e-3,
        "limits_tau_max": [0.2] * 4,
        "object": {"friction": 0.8},
        "counts": {},
        "mujoco_warnings": {},
    }
    return EpisodeLog(s, meta)


def test_a_limit_cycle_and_a_stall_are_told_apart() -> None:
    n = 1100  # 3.3 s; the direction phase starts at tick 100 (0.3 s): 3.0 s of it
    k = np.arange(n)
    cycle_y = np.where(k < 100, 0.0, ((k - 100) // 6) % 2 == 0).astype(float)  # 36 ms period
    cycle_theta = np.where(cycle_y > 0, 0.1, 0.5)
    m = episode_metrics(_log(cycle_y, cycle_theta))
    switches = np.count_nonzero(np.diff(cycle_y[100:]))
    assert m.y_switch_rate_hz == pytest.approx(switches / (0.003 * (n - 1 - 100)), rel=1e-12)
    assert 50.0 < m.y_switch_rate_hz < 60.0
    assert m.theta_meas_swing_rad == pytest.approx(0.4, abs=1e-12)
    stall_y = (k >= 100).astype(float)
    stall_theta = 0.2 + 0.3 * np.exp(-np.clip(k - 100, 0, None) / 40.0)
    m = episode_metrics(_log(stall_y, stall_theta))
    assert m.y_switch_rate_hz == 0.0
    assert m.theta_meas_swing_rad < 1e-6
    assert m.theta_meas_final_rad == pytest.approx(0.2, abs=1e-6)
    never = episode_metrics(_no_phase(n))
    assert np.isnan(never.y_switch_rate_hz) and np.isnan(never.theta_meas_swing_rad)


def _no_phase(n: int) -> EpisodeLog:
    log = _log(np.zeros(n), np.full(n, np.nan))
    log.series["phase"][:] = 0
    return log


# -- the switching, in the closed loop ---------------------------------------------------------
def test_the_paper_switching_cycles_and_a_latched_y_does_not() -> None:
    """The diagnosis of docs/controllers.md on thumb_flat_pad: with the paper's switching the
    phase flips with the classifier's y tens of times a second (each switch a torque step that
    the next frame reads as an unstable contact); latched, the law stays in its direction
    phase and theta_meas settles (a decay that stalls, as the paper describes)."""
    sc = load_suite("default").get("thumb_flat_pad").model_copy(update={"duration": 2.5})
    recipe = load_recipe("paper_proportional")
    out = {}
    for switching in ("classifier", "latched"):
        log = run_episode(sc, build_controller({**recipe, "switching": switching}))
        m = episode_metrics(log)
        phase = log["phase"]
        start = int(np.flatnonzero(phase == 1)[0])
        dur = log["t"][-1] - log["t"][start]
        out[switching] = (np.count_nonzero(np.diff(phase[start:])) / dur, m)
    rate, m = out["classifier"]
    assert rate > 20.0, rate  # measured: 55 switches/s
    assert m.y_switch_rate_hz > 20.0
    rate, m = out["latched"]
    assert rate == 0.0
    assert m.contact_losses == 0
    assert m.theta_meas_swing_rad < 0.5 * out["classifier"][1].theta_meas_swing_rad
    with pytest.raises(UnknownNameError, match="classifier, latched"):
        build_controller({**recipe, "switching": "hysteresis"})


# -- the tuned recipe ---------------------------------------------------------------------------
def test_the_tuned_recipe_has_its_own_gains_per_finger() -> None:
    tuned = build_controller("paper_proportional_tuned")
    untuned = build_controller("paper_proportional")
    assert tuned.name == "paper_proportional_tuned"
    assert tuned.describe()["switching"] == "classifier"  # the paper's law, only its gains
    gains = {f: vars(tuned.gains[f]) for f in ("index", "middle", "ring", "thumb")}
    assert any(gains[f] != vars(untuned.gains[f]) for f in gains)
    assert len({json.dumps(g, sort_keys=True) for g in gains.values()}) >= 2


# -- the choice of gains --------------------------------------------------------------------
def _row(form: str, finger: str, **kw: Any) -> dict[str, Any]:
    row = {
        "formulation": form,
        "finger": finger,
        "feasible": True,
        "error": None,
        "success": False,
        "reached_direction_phase": True,
        "contact_losses": 0,
        "slip_distance_mm": 0.1,
        "normal_force_rel_error": 0.1,
        "theta_meas_final_rad": 0.2,
        "y_switch_rate_hz": 10.0,
        "recipe.gains.default.k_s": 0.5,
    }
    row.update(kw)
    return row


def test_gains_are_chosen_by_held_contacts_then_success_then_angle() -> None:
    from qpfinger.experiments.gain_choice import gains_table, score_variants

    rows = [
        # a: closest angle, but presses twice too hard: holds nothing
        _row("a", "index", theta_meas_final_rad=0.05, normal_force_rel_error=1.0),
        _row("a", "index", theta_meas_final_rad=0.06, normal_force_rel_error=1.0),
        # b: holds both, 0.2 rad; c: holds both, 0.15 rad -> c before b
        _row("b", "index"),
        _row("b", "index"),
        _row("c", "index", theta_meas_final_rad=0.15, **{"recipe.gains.default.k_s": 0.7}),
        _row("c", "index", theta_meas_final_rad=0.15, **{"recipe.gains.default.k_s": 0.7}),
        # d: one success, one slip: holds one; its infeasible and crashed rows do not count
        _row("d", "index", success=True, theta_meas_final_rad=0.04),
        _row("d", "index", theta_meas_final_rad=0.5, slip_distance_mm=2.0),
        _row("d", "index", feasible=False, success=True),
        _row("d", "index", error="EpisodeError: boom", success=True),
        # e: two successes, one of them with a contact loss: holds one, before d
        _row("e", "index", success=True, theta_meas_final_rad=0.01),
        _row("e", "index", success=True, contact_losses=1),
        _row("a", "thumb", reached_direction_phase=False, theta_meas_final_rad=float("nan")),
        _row("b", "thumb", y_switch_rate_hz=50.0),
        _row("c", "thumb", y_switch_rate_hz=5.0),
    ]
    scores = score_variants(rows)
    assert [s.formulation for s in scores["index"]] == ["c", "b", "e", "d", "a"]
    d = scores["index"][3]
    assert (d.episodes, d.losses, d.successes, d.held) == (2, 0, 1, 1)
    assert scores["index"][2].losses == 1
    assert [s.formulation for s in scores["thumb"]] == ["c", "b", "a"]  # then fewer switches
    assert scores["thumb"][-1].theta_meas_median == float("inf")
    assert gains_table("index", scores["index"][0]) == "[gains.index]\nk_s = 0.7"


def test_gain_tables_name_a_finger_or_the_default() -> None:
    recipe = load_recipe("paper_proportional")
    bad = {**recipe, "gains": {**recipe["gains"], "pinky": {"k_s": 1.0}}}
    with pytest.raises(ConfigError, match=r"unknown gain tables \['pinky'\].*valid: default, "):
        build_controller(bad)
    with pytest.raises(ConfigError, match=r"must be tables \[gains.default\]"):
        build_controller({**recipe, "gains": {"default": 1.0}})
