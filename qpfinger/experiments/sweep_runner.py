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
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from qpfinger.experiments.compare import EpisodeJob, episode_identity
from qpfinger.experiments.sweep_backends import Backend, WorkerLost
from qpfinger.experiments.sweep_table import ResultTable, episode_key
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
    """Every (point, recipe) pair, point-major."""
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
    for b in batches:
        pending[backend.submit([j.job for j in b])] = (b, 0)
    stats = {"episodes": 0, "skipped": len(jobs) - len(todo), "batches": len(batches)}
    retried = lost = 0
    episode_wall = 0.0
    last_write = time.perf_counter()
    retries: list[SweepJob] = []
    try:
        while pending or retries:
            if not pending:  # the first pass is over: the retries, one at a time
                j = retries.pop(0)
                pending[backend.submit([j.job])] = ([j], 1)
            for handle, outcome in backend.wait(list(pending)):
                batch, attempt = pending.pop(handle)
                if isinstance(outcome, WorkerLost):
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
                table.add(rows)
                stats["episodes"] += len(rows)
                if progress:
                    for r in rows:
                        progress(1, r)
                if time.perf_counter() - last_write > TABLE_EVERY_S:
                    table.write()
                    last_write = time.perf_counter()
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
