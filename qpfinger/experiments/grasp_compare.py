"""Compare controllers on a grasp suite: every formulation on every grasp scenario, side by
side, with a per-contact table.

``compare-controllers --suite grasp.toml`` comes here (a suite with ``kind = "grasp"``): the
formulations are the grasp recipes (``controller = "qp_grasp"``: one QP for the whole hand)
and the one-finger recipes run on each finger independently (the per-finger baseline; by
default the paper's law). The run folder gets ``grasp_episodes.json`` (every episode's
:class:`~qpfinger.experiments.grasp_metrics.GraspMetrics`), ``grasp_summary.json``,
``figures/`` (the picture of every grasp with a force arrow per contact,
:mod:`qpfinger.experiments.grasp_plot`) and ``report.md`` (a summary table per formulation,
the pictures and a per-contact table per episode).
"""

from __future__ import annotations

import json
import math
import traceback
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from qpfinger.control.factory import build_grasp_controller
from qpfinger.control.recipe import load_recipe
from qpfinger.experiments.grasp_metrics import grasp_metrics
from qpfinger.hand.hand_model import HandModel
from qpfinger.scenario import GraspScenario, GraspSuite
from qpfinger.simulation.grasp_runner import run_grasp_episode


def run_grasp_comparison(
    suites: Sequence[GraspSuite],
    formulations: Sequence[str | Path],
    on_episode: Callable[[dict[str, Any]], None] | None = None,
    figures: Path | None = None,
    videos: Path | None = None,
) -> list[dict[str, Any]]:
    """Every formulation on every scenario; one row (the metrics as plain data, with
    ``formulation``, ``suite``, ``figure`` (the picture of the grasp, with ``figures``),
    ``video`` (with ``videos``: :func:`~qpfinger.simulation.video.render_grasp_episode`) and,
    for an episode that could not run, ``error``) each."""
    from qpfinger.experiments.grasp_plot import grasp_figure

    hand = HandModel.load()
    rows = []
    for suite in suites:
        for sc in suite.scenarios:
            for path in formulations:
                recipe = load_recipe(path)
                name = str(recipe.get("name", Path(str(path)).stem))
                controller = build_grasp_controller(recipe, sc.fingers)
                row: dict[str, Any] = {"suite": suite.name, "formulation": name}
                try:
                    log = run_grasp_episode(sc, controller, hand)
                    row.update(grasp_metrics(log).as_dict())
                    if figures is not None:
                        png = figures / f"{sc.name}__{name}.png"
                        grasp_figure(log, png, f"{sc.name}: {name}")
                        row["figure"] = str(png.relative_to(figures.parent))
                    if videos is not None:
                        from qpfinger.simulation.video import render_grasp_episode

                        mp4 = render_grasp_episode(sc, log, videos / f"{sc.name}__{name}.mp4")
                        row["video"] = str(mp4.relative_to(videos.parent))
                except Exception as exc:  # one bad episode does not stop the comparison
                    row.update({"scenario": sc.name, "error": f"{type(exc).__name__}: {exc}",
                                "success": False})  # fmt: skip
                row["formulation"] = name
                rows.append(row)
                if on_episode is not None:
                    on_episode(row)
    return rows


def check_grasp_scenarios(
    scenarios: Iterable[GraspScenario], hand: HandModel | None = None
) -> None:
    """Check, before any episode runs, what a grasp episode would refuse: every pre-grasp
    touches its object and the torque limits hold its weight at its friction
    (:func:`~qpfinger.simulation.grasp_world.check_torques`).

    Raises:
        ConfigError: the first scenario that cannot run, named, with the finger and joint.
    """
    from qpfinger.simulation.grasp_world import build_grasp_episode, check_torques

    hand = hand or HandModel.load()
    for sc in scenarios:
        check_torques(sc, hand, build_grasp_episode(sc, hand))


def grasp_row(
    metrics: dict[str, Any], normal_forces: dict[str, float] | None = None
) -> dict[str, Any]:
    """A grasp episode's metrics as one flat table row: the episode's scalars, each
    contact's as ``<finger>.<metric>``, and the worst contact's under the one-finger names
    (``theta_meas_final_rad``, ``theta_true_final_rad``: the largest final direction error
    [rad]; ``slip_distance_mm``: the longest slide [mm]; ``feasible``: every target feasible;
    with ``normal_forces``, each contact's normal-force target [N] by finger,
    ``normal_force_rel_error``: the largest |true - target| / target [-]), so that a sweep's
    summary and report read grasps as they read one-finger episodes."""
    row = {k: v for k, v in metrics.items() if k != "contacts"}
    contacts = list(metrics.get("contacts") or [])
    for c in contacts:
        for k, v in c.items():
            if k != "finger":
                row[f"{c['finger']}.{k}"] = v

    def worst(key: str) -> float | None:
        v = [float(c[key]) for c in contacts if c.get(key) is not None]
        v = [x for x in v if math.isfinite(x)]
        return max(v) if v else None

    row["theta_meas_final_rad"] = worst("theta_meas_final")
    row["theta_true_final_rad"] = worst("theta_true_final")
    row["slip_distance_mm"] = worst("slip_distance_mm")
    feas = [c.get("feasible") for c in contacts]
    row["feasible"] = None if any(f is None for f in feas) or not feas else all(feas)
    row["contact_losses"] = int(bool(metrics.get("object_dropped")))
    if normal_forces:
        rel = [
            abs(float(c["normal_force_error"])) / normal_forces[c["finger"]]
            for c in contacts
            if c.get("normal_force_error") is not None and normal_forces.get(c["finger"])
        ]
        rel = [x for x in rel if math.isfinite(x)]
        row["normal_force_rel_error"] = max(rel) if rel else None
    return row


def run_grasp_job(job: Any, hand: HandModel | None = None) -> dict[str, Any]:
    """Run one grasp episode of a sweep (an :class:`~qpfinger.experiments.compare.EpisodeJob`
    whose scenario is a :class:`~qpfinger.scenario.GraspScenario`): its :func:`grasp_row`, or
    a row with ``error`` when it could not run."""
    sc = job.scenario
    try:
        controller = build_grasp_controller(job.recipe, sc.fingers)
        log = run_grasp_episode(sc, controller, hand or HandModel.load())
        targets = {f: float(c.target.normal_force) for f, c in sc.contacts.items()}
        row = grasp_row(grasp_metrics(log).as_dict(), targets)
        row["error"] = None
    except Exception as exc:  # recorded, never fatal to the other episodes
        row = {"success": False, "error": f"{type(exc).__name__}: {exc}",
               "traceback": traceback.format_exc(limit=8)}  # fmt: skip
    row["scenario"] = sc.name
    row["formulation"] = job.formulation
    return row


def summarise_grasps(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per formulation: episodes, successes, drops, medians of the drifts, and of the
    contacts' final measured and true direction errors [rad]."""
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(r["formulation"] for r in rows):
        sel = [r for r in rows if r["formulation"] == name]
        ok = [r for r in sel if "error" not in r]
        contacts = [c for r in ok for c in r["contacts"]]

        def median(values: list[float]) -> float:
            v = sorted(x for x in values if isinstance(x, float) and math.isfinite(x))
            return v[len(v) // 2] if v else math.nan

        out[name] = {
            "episodes": len(sel),
            "success": sum(bool(r.get("success")) for r in sel),
            "dropped": sum(bool(r.get("object_dropped")) for r in ok),
            "errors": len(sel) - len(ok),
            "position_drift_mm_median": median([r["object_position_drift_mm"] for r in ok]),
            "rotation_drift_rad_median": median([r["object_rotation_drift_rad"] for r in ok]),
            "theta_meas_final_median": median([c["theta_meas_final"] for c in contacts]),
            "theta_true_final_median": median([c["theta_true_final"] for c in contacts]),
            "contacts_reached": sum(bool(c["target_reached"]) for c in contacts),
            "contacts": len(contacts),
        }
    return out


def _f(x: Any, digits: int = 3) -> str:
    return f"{x:.{digits}f}" if isinstance(x, float) and math.isfinite(x) else str(x)


def grasp_report(rows: Sequence[dict[str, Any]], summary: dict[str, dict[str, Any]]) -> str:
    """The Markdown report: the summary per formulation, then each episode's contacts."""
    lines = ["# Grasp comparison", "", "| formulation | success | dropped | errors | drift mm "
             "(median) | drift rad (median) | contacts reached | theta_meas | theta_true |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, s in summary.items():
        lines.append(
            f"| {name} | {s['success']}/{s['episodes']} | {s['dropped']} | {s['errors']} | "
            f"{_f(s['position_drift_mm_median'], 2)} | {_f(s['rotation_drift_rad_median'])} | "
            f"{s['contacts_reached']}/{s['contacts']} | {_f(s['theta_meas_final_median'])} | "
            f"{_f(s['theta_true_final_median'])} |"
        )
    pictures = [r for r in rows if "figure" in r]
    if pictures:
        lines += ["", "## The grasps (true force solid, measured dashed, planned dotted)", ""]
        lines += [f"![{r['scenario']} {r['formulation']}]({r['figure']})" for r in pictures]
    lines += ["", "## Contacts", "", "| scenario | formulation | success | finger | feasible | "
              "balanceable | theta_meas | theta_true | slip mm | normal-force error N |",
              "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['scenario']} | {r['formulation']} | error: {r['error']} |"
                         " | | | | | | |")  # fmt: skip
            continue
        for c in r["contacts"]:
            lines.append(
                f"| {r['scenario']} | {r['formulation']} | {r['success']} | {c['finger']} | "
                f"{c['feasible']} | {c['balanceable']} | {_f(c['theta_meas_final'])} | "
                f"{_f(c['theta_true_final'])} | {_f(c['slip_distance_mm'], 2)} | "
                f"{_f(c['normal_force_error'])} |"
            )
    return "\n".join(lines) + "\n"


def write_grasp_comparison(out: Path, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Write ``grasp_episodes.json``, ``grasp_summary.json`` and ``report.md`` into ``out``;
    return the summary."""
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise_grasps(rows)
    (out / "grasp_episodes.json").write_text(json.dumps(list(rows), indent=1, default=str))
    (out / "grasp_summary.json").write_text(json.dumps(summary, indent=1, default=str))
    (out / "report.md").write_text(grasp_report(rows, summary))
    return summary
