"""Compare formulations on scenario suites: run every (scenario, formulation) episode,
in parallel, save each log and its metrics atomically as it finishes, and summarise.

An episode that crashes is recorded as failed with its reason; the others still run.
``resume`` skips the episodes whose metrics file already exists in the output folder.
"""

from __future__ import annotations

import json
import math
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.control.factory import build_controller
from qpfinger.control.recipe import load_recipe
from qpfinger.exceptions import DataFileError
from qpfinger.resources import write_atomic
from qpfinger.scenario import GraspScenario, Scenario, Suite


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to run: a scenario and a formulation recipe."""

    suite: str
    scenario: Scenario | GraspScenario
    recipe: dict[str, Any]

    @property
    def formulation(self) -> str:
        return str(self.recipe["name"])

    @property
    def key(self) -> str:
        """File-name stem of the episode's outputs."""
        return f"{self.suite}__{self.scenario.name}__{self.formulation}"


def write_json_atomic(path: Path, data: Any) -> None:
    """Write ``data`` as JSON (no NaN) to ``path`` with :func:`~qpfinger.resources.write_atomic`
    (temporary file + rename, mode 0666 less the umask)."""
    write_atomic(path, json.dumps(data, indent=1, allow_nan=False))


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def episode_identity(job: EpisodeJob) -> dict[str, Any]:
    """The fields that name an episode in every results row (compare and sweep); a grasp's
    ``finger`` is its fingers joined by ``+`` (``thumb+index``)."""
    sc = job.scenario
    return {
        "suite": job.suite,
        "scenario": sc.name,
        "formulation": job.formulation,
        "finger": "+".join(sc.fingers) if isinstance(sc, GraspScenario) else sc.finger,
        "calibrated": job.scenario.sensor.in_newtons,
        "calibration": job.scenario.sensor.calibration,
    }


def run_job(
    job: EpisodeJob, out_dir: Path | None, figures: bool = True, video: bool = False
) -> dict[str, Any]:
    """Run one episode and return its metrics as a JSON dict (with ``error`` on a crash); a
    grasp scenario's through :func:`~qpfinger.experiments.grasp_compare.run_grasp_job` (its
    outputs, ``out_dir``, are the comparison's own)."""
    from qpfinger.experiments.metrics import episode_metrics
    from qpfinger.simulation.runner import run_episode

    base = episode_identity(job)
    if isinstance(job.scenario, GraspScenario):
        from qpfinger.experiments.grasp_compare import run_grasp_job

        return _clean({**run_grasp_job(job), **base})
    try:
        controller = build_controller(job.recipe)
        log = run_episode(job.scenario, controller)
        m = episode_metrics(log, job.formulation).to_json()
        m.update(base)
        m["error"] = None
        if out_dir is not None:
            log.save(out_dir / "episodes" / f"{job.key}.npz")
            if figures:
                from qpfinger.experiments.plots import paper_figure

                paper_figure(log, out_dir / "figures" / f"{job.key}.png")
            if video:
                from qpfinger.simulation.video import render_episode

                render_episode(job.scenario, log, out_dir / "videos" / f"{job.key}.mp4")
    except Exception as exc:  # recorded, never fatal to the other episodes
        m = {
            **base,
            "success": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=8),
        }
    m = _clean(m)
    if out_dir is not None:
        write_json_atomic(out_dir / "episodes" / f"{job.key}.json", m)
    return m


def load_recipes(formulations: Sequence[str | Path]) -> list[dict[str, Any]]:
    """Load and check recipes: each builds a controller (an unknown task, solver or gain is an
    error now, not in every episode), and their names are unique."""
    recipes = [load_recipe(f) for f in formulations]
    for r in recipes:
        build_controller(r)
    names = [r["name"] for r in recipes]
    if len(set(names)) != len(names):
        raise DataFileError(f"formulation names must be unique, got {names}")
    return recipes


def make_jobs(suites: Sequence[Suite], formulations: Sequence[str | Path]) -> list[EpisodeJob]:
    """Every (scenario, formulation) pair, in suite order; the recipes and every scenario's
    calibration file are checked first (:func:`check_calibrations`), so that a run that
    cannot work stops before its first episode."""
    from qpfinger.simulation.sensor_calibration import check_calibrations

    recipes = load_recipes(formulations)
    check_calibrations(sc for s in suites for sc in s.scenarios)
    return [EpisodeJob(s.name, sc, r) for s in suites for sc in s.scenarios for r in recipes]


def run_jobs(
    jobs: Sequence[EpisodeJob],
    out_dir: Path | None,
    n_jobs: int = -1,
    resume: bool = False,
    progress: Callable[[dict[str, Any]], None] | None = None,
    video: bool = False,
) -> list[dict[str, Any]]:
    """Run the jobs (joblib, ``n_jobs`` processes; -1 = all cores) and return their metrics
    in job order. With ``resume``, finished episodes (metrics file present) are read back."""
    from joblib import Parallel, delayed

    results: dict[int, dict[str, Any]] = {}
    todo = []
    for i, job in enumerate(jobs):
        done = out_dir / "episodes" / f"{job.key}.json" if out_dir is not None else None
        if resume and done is not None and done.is_file():
            try:
                results[i] = json.loads(done.read_text())
                if progress:
                    progress(results[i])
                continue
            except json.JSONDecodeError:
                pass  # corrupted: run it again
        todo.append(i)
    if todo:
        par = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
        gen = par(delayed(_indexed)(i, jobs[i], out_dir, video) for i in todo)
        for i, m in gen:
            results[i] = m
            if progress:
                progress(m)
    return [results[i] for i in range(len(jobs))]


def _indexed(
    i: int, job: EpisodeJob, out_dir: Path | None, video: bool
) -> tuple[int, dict[str, Any]]:
    return i, run_job(job, out_dir, video=video)


def _success_rate(episodes: Sequence[dict[str, Any]]) -> float | None:
    return float(np.mean([bool(e.get("success")) for e in episodes])) if episodes else None


def _median(v: np.ndarray) -> float | None:
    """The median, None without values (a formulation whose every episode crashed)."""
    return float(np.median(v)) if v.size else None


def summarise(episodes: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per-formulation summary of the episodes (JSON ``summary``).

    ``feasible`` and ``infeasible`` count the episodes whose target lay inside (outside) the
    friction cone when the direction phase started, each with its own success rate (None
    without such episodes); an episode that never fixed a target is in neither;
    ``slip_episodes`` those that slid more than the success bound in the direction phase.
    ``force_infeasible`` counts the episodes whose normal-force target was beyond what the
    finger could press (judged against the clamped value), with their success rate.
    ``by_calibration`` gives, per calibration mode, the episodes, the success rate and, on the
    TRUE force, the share with the true direction within ``SUCCESS_ANGLE`` and the true
    normal force within ``TRUE_FORCE_TOLERANCE`` of its (clamped) target."""
    from qpfinger.experiments.metrics import SLIP_DISTANCE_MM

    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(e["formulation"] for e in episodes):
        sel = [e for e in episodes if e["formulation"] == name]

        def vals(key: str, sel: list[dict[str, Any]] = sel) -> np.ndarray:
            return np.array([e[key] for e in sel if e.get(key) is not None], dtype=float)

        tt = vals("theta_true_final_rad")
        tm = vals("theta_meas_final_rad")
        feasible = [e for e in sel if e.get("feasible") is True]
        infeasible = [e for e in sel if e.get("feasible") is False]
        force_infeasible = [e for e in sel if is_false(e.get("force_feasible"))]
        out[name] = _clean(
            {
                "episodes": len(sel),
                "success_rate": _success_rate(sel),
                "feasible": len(feasible),
                "success_rate_feasible": _success_rate(feasible),
                "infeasible": len(infeasible),
                "success_rate_infeasible": _success_rate(infeasible),
                "median_theta_true_final_rad": float(np.median(tt)) if tt.size else None,
                "p90_theta_true_final_rad": float(np.percentile(tt, 90)) if tt.size else None,
                "median_theta_meas_final_rad": float(np.median(tm)) if tm.size else None,
                "contact_losses": int(vals("contact_losses").sum()),
                "slip_episodes": int(np.sum(vals("slip_distance_mm") > SLIP_DISTANCE_MM)),
                "tick_us_median": _median(vals("tick_us_median")),
                "tick_us_p99": _median(vals("tick_us_p99")),
                "errors": sum(1 for e in sel if e.get("error")),
                "force_infeasible": len(force_infeasible),
                "success_rate_force_infeasible": _success_rate(force_infeasible),
                "by_calibration": by_calibration(sel),
            }
        )
    return out


TRUE_FORCE_TOLERANCE = 0.1
"""Relative error of the true normal force that ``by_calibration`` counts as on target."""


def is_false(v: Any) -> bool:
    """A flag that is False (a Python or NumPy bool, or 0), not None nor NaN (a table's
    missing value)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return False
    return not bool(v)


def _share(flags: Sequence[bool]) -> float | None:
    return float(np.mean(flags)) if flags else None


def by_calibration(episodes: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per calibration mode: episodes, success rate and, on the TRUE force, the share of
    episodes with theta_true_final <= ``SUCCESS_ANGLE`` and the true normal force within
    ``TRUE_FORCE_TOLERANCE`` of its target (episodes that never reached the direction phase
    count as misses)."""
    from qpfinger.experiments.metrics import SUCCESS_ANGLE

    out: dict[str, dict[str, Any]] = {}
    for mode in sorted({str(e.get("calibration", "none")) for e in episodes}):
        sel = [e for e in episodes if str(e.get("calibration", "none")) == mode]

        def ok(key: str, bound: float, sel: list[dict[str, Any]] = sel) -> list[bool]:
            return [e.get(key) is not None and float(e[key]) <= bound for e in sel]  # NaN: no

        out[mode] = {
            "episodes": len(sel),
            "success_rate": _success_rate(sel),
            "true_direction_rate": _share(ok("theta_true_final_rad", SUCCESS_ANGLE)),
            "true_normal_force_rate": _share(ok("normal_force_rel_error", TRUE_FORCE_TOLERANCE)),
        }
    return out


EPISODE_KEYS = (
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
)
