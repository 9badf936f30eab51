"""Run a sweep: every (scenario, formulation) episode of an expanded sweep spec, in batches on
a backend, rows streamed into the sweep's table, finished episodes skipped on resume.

Batches: whole episodes, about :data:`TASK_SIM_SECONDS` simulated seconds each (a few
seconds of wall time at the closed loop's real-time factor of 6-10, so that a task's fixed
cost is small against its work), and at least 4 batches per worker while there is work for
them (so the workers finish together). A batch whose worker died is retried once, one episode
per task, after the other batches and one task at a time: a process pool that loses a worker
(joblib's) fails every batch running in it, and one at a time no episode can fail for another's
crash on its retry. An episode whose worker dies again is recorded as an error, and the sweep
goes on.

Each episode's row is written by its worker as the episode ends (where the workers share this
machine's disk: joblib, a local Ray), so that Ctrl-C, which stops the workers at once
(:meth:`Backend.abort`), or a lost worker keeps every finished episode; a resume runs only the
others.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from qpfinger.experiments.compare import EpisodeJob, episode_identity
from qpfinger.experiments.sweep_backends import Backend, WorkerLost
from qpfinger.experiments.sweep_table import ResultTable, episode_key, write_episode_part
from qpfinger.scenario.sweep import FIELDLESS_AXES, SweepPoint, flatten_scenario

TASK_SIM_SECONDS = 30.0
"""Simulated seconds of episodes per batch [s]."""
BATCHES_PER_WORKER = 4
TABLE_EVERY_S = 20.0
"""How often the Parquet/CSV table is rewritten while the sweep runs [s]."""


@dataclass(frozen=True)
class SweepJob:
    """One episode of a sweep: its point and formulation."""

    point: SweepPoint
    job: EpisodeJob

    @property
    def key(self) -> str:
        return episode_key(self.point.index, self.job.formulation)


def make_sweep_jobs(
    sweep_name: str, points: Sequence[SweepPoint], recipes: Sequence[dict[str, Any]]
) -> list[SweepJob]:
    """Every (point, recipe) pair, point-major; every point's calibration file is checked
    against its finger first, and a grasp point's pre-grasp and torques
    (:func:`~qpfinger.experiments.grasp_compare.check_grasp_scenarios`): a sweep that cannot
    run stops before its first episode."""
    from qpfinger.scenario import GraspScenario
    from qpfinger.simulation.sensor_calibration import check_calibrations

    grasps = [p.scenario for p in points if isinstance(p.scenario, GraspScenario)]
    if grasps:
        from qpfinger.experiments.grasp_compare import check_grasp_scenarios

        check_grasp_scenarios(grasps)
    else:
        check_calibrations(p.scenario for p in points)
    return [
        SweepJob(p, EpisodeJob(sweep_name, p.scenario, dict(r))) for p in points for r in recipes
    ]


def plan_batches(
    jobs: Sequence[SweepJob], workers: int, task_sim_seconds: float = TASK_SIM_SECONDS
) -> list[list[SweepJob]]:
    """Split jobs into batches of about ``task_sim_seconds`` of simulated time each, at least
    :data:`BATCHES_PER_WORKER` per worker when there are enough jobs."""
    if not jobs:
        return []
    mean = sum(j.point.scenario.duration for j in jobs) / len(jobs)
    by_time = max(1, int(task_sim_seconds // max(mean, 1e-6)))
    by_balance = max(1, math.ceil(len(jobs) / (BATCHES_PER_WORKER * max(workers, 1))))
    size = min(by_time, by_balance)
    return [list(jobs[i : i + size]) for i in range(0, len(jobs), size)]


def table_row(sj: SweepJob, metrics: dict[str, Any]) -> dict[str, Any]:
    """One table row: identity, every scenario field, derived axes' values, the metrics."""
    p = sj.point
    row: dict[str, Any] = {
        "episode": p.index,
        "grid_point": p.grid_point,
        "sample": p.sample,
    }
    fields = flatten_scenario(p.scenario)
    fields.pop("name", None)
    row.update(fields)
    for name in FIELDLESS_AXES:
        if name in p.values:
            row[name] = p.values[name]
    row.update(sj.job.recipe.get("_swept", {}))  # a recipe variant's values (recipe.* axes)
    row.update(metrics)  # scenario, formulation, finger, suite, metrics, error, wall_s, worker
    return row


@dataclass(frozen=True)
class PartWriter:
    """Run in the worker on each finished episode of a batch: writes its table row into the
    sweep folder (:func:`~qpfinger.experiments.sweep_table.write_episode_part`)."""

    folder: str
    batch: tuple[SweepJob, ...]

    def __call__(self, metrics: dict[str, Any]) -> None:
        index = _point_index(self.batch, metrics)
        sj = next(
            j
            for j in self.batch
            if j.point.index == index and j.job.formulation == metrics["formulation"]
        )
        write_episode_part(self.folder, table_row(sj, metrics))


def _error_metrics(sj: SweepJob, reason: str) -> dict[str, Any]:
    return {
        **episode_identity(sj.job),
        "success": False,
        "error": reason,
        "wall_s": None,
        "worker": None,
    }


def run_sweep(
    jobs: Sequence[SweepJob],
    backend: Backend,
    table: ResultTable,
    progress: Callable[[int, dict[str, Any]], None] | None = None,
    task_sim_seconds: float = TASK_SIM_SECONDS,
) -> dict[str, Any]:
    """Run the jobs not yet in ``table`` on ``backend`` (already started).

    Args:
        jobs: the sweep's episodes.
        backend: a started backend.
        table: the sweep's table; finished episodes (its rows) are skipped, new rows are
            added as each batch finishes, and the Parquet/CSV files rewritten every
            :data:`TABLE_EVERY_S` seconds and at the end.
        progress: called with (1, row) for every finished episode.
        task_sim_seconds: simulated seconds per batch.

    Returns:
        Timing of the run: ``{"episodes", "skipped", "wall_s", "episode_wall_s", "batches",
        "retried", "lost"}`` (``episode_wall_s``: sum of the episodes' own run times).
    """
    done = table.done()
    todo = [j for j in jobs if j.key not in done]
    by_key = {j.key: j for j in todo}
    t0 = time.perf_counter()
    batches = plan_batches(todo, backend.workers, task_sim_seconds)
    pending: dict[Any, tuple[list[SweepJob], int]] = {}
    per_episode = bool(getattr(backend, "shares_files", False))

    def submit(b: list[SweepJob], attempt: int) -> None:
        writer = PartWriter(str(table.folder), tuple(b)) if per_episode else None
        pending[backend.submit([j.job for j in b], writer)] = (b, attempt)

    for b in batches:
        submit(b, 0)
    stats = {"episodes": 0, "skipped": len(jobs) - len(todo), "batches": len(batches)}
    retried = lost = 0
    episode_wall = 0.0
    last_write = time.perf_counter()
    retries: list[SweepJob] = []
    try:
        while pending or retries:
            if not pending:  # the first pass is over: the retries, one at a time
                submit([retries.pop(0)], 1)
            for handle, outcome in backend.wait(list(pending)):
                batch, attempt = pending.pop(handle)
                if isinstance(outcome, WorkerLost):
                    if per_episode:  # what the worker finished before it died is kept
                        table.reload()
                        batch = [j for j in batch if j.key not in table.rows]
                    if attempt == 0:
                        retried += len(batch)
                        retries.extend(batch)
                        continue
                    lost += len(batch)
                    rows = [
                        table_row(j, _error_metrics(j, f"worker died twice ({outcome})"))
                        for j in batch
                    ]
                else:
                    rows = []
                    for m in outcome:
                        key = episode_key(_point_index(batch, m), str(m["formulation"]))
                        rows.append(table_row(by_key[key], m))
                        episode_wall += float(m.get("wall_s") or 0.0)
                lost_rows = isinstance(outcome, WorkerLost)
                table.add(rows, write=lost_rows or not per_episode)
                stats["episodes"] += len(rows)
                if progress:
                    for r in rows:
                        progress(1, r)
                if time.perf_counter() - last_write > TABLE_EVERY_S:
                    table.write()
                    last_write = time.perf_counter()
    except KeyboardInterrupt:
        backend.abort(list(pending))  # the workers stop now, not when their batch ends
        table.reload()  # every episode a worker finished, in batches cut short too
        raise
    finally:
        table.write()
    return {
        **stats,
        "wall_s": time.perf_counter() - t0,
        "episode_wall_s": episode_wall,
        "retried": retried,
        "lost": lost,
    }


def _point_index(batch: Sequence[SweepJob], metrics: dict[str, Any]) -> int:
    for j in batch:
        if (
            j.point.scenario.name == metrics["scenario"]
            and j.job.formulation == metrics["formulation"]
        ):
            return j.point.index
    raise KeyError(f"episode {metrics['scenario']} / {metrics['formulation']} not in its batch")
