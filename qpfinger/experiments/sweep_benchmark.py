"""Throughput of the sweep machinery: episodes per second with 1 and 2 workers, and the
machinery's own cost per episode (``benchmarks/bench_sweep.py``; a measurement, never a test).

The same episodes (the first ``episodes`` scenarios of ``sim/sweeps/random.toml`` with the
QP controller) run through :func:`~qpfinger.experiments.sweep_runner.run_sweep` into a
temporary table, on each backend and worker count, after a warm-up that runs one episode per
worker (imports and the compiled kernels loaded, as in a long sweep). Per run:

* ``episodes_per_s`` = episodes / wall time of :func:`run_sweep` (batches, submission,
  pickling, the table's part files and its Parquet/CSV rewrites included);
* ``overhead_per_episode_s`` = (workers x wall - sum of the episodes' own run times) /
  episodes: what the machinery (and idle workers at the end) add to each episode;
  ``overhead_fraction`` = that / the mean episode run time;
* ``speedup`` = episodes/s of n workers / episodes/s of 1 worker, in the same run.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from qpfinger.control.recipe import load_recipe
from qpfinger.experiments.sweep_backends import make_backend
from qpfinger.experiments.sweep_runner import make_sweep_jobs, run_sweep
from qpfinger.experiments.sweep_table import ResultTable
from qpfinger.scenario.sweep import load_sweep


def benchmark_sweep(
    episodes: int = 24,
    workers: tuple[int, ...] = (1, 2),
    backends: tuple[str, ...] = ("joblib",),
    spec: str = "random",
    formulation: str = "qp_direction",
) -> dict[str, Any]:
    """Run the throughput benchmark (see the module docstring); return its numbers."""
    sw = load_sweep(spec)
    points = sw.expand()[:episodes]
    warm_points = sw.expand(seed=1)[: max(workers)]
    recipe = load_recipe(formulation)
    jobs = make_sweep_jobs(sw.name, points, [recipe])
    warm = make_sweep_jobs(sw.name, warm_points, [recipe])
    sim_s = sum(p.scenario.duration for p in points)
    out: dict[str, Any] = {
        "spec": sw.name,
        "episodes": len(jobs),
        "simulated_s": sim_s,
        "formulation": formulation,
        "cores": os.cpu_count(),
        "load_average_before": round(os.getloadavg()[0], 2),
        "runs": {},
    }
    for name in backends:
        for n in workers:
            backend = make_backend(name, n)
            t_start = time.perf_counter()
            backend.start()
            start_s = time.perf_counter() - t_start
            try:
                with tempfile.TemporaryDirectory() as tmp:
                    run_sweep(warm, backend, ResultTable(Path(tmp) / "warm"), task_sim_seconds=1.0)
                    stats = run_sweep(jobs, backend, ResultTable(Path(tmp) / "run"))
            finally:
                backend.stop()
            wall = stats["wall_s"]
            ep_wall = stats["episode_wall_s"]
            mean_ep = ep_wall / len(jobs)
            over = (n * wall - ep_wall) / len(jobs)
            out["runs"][f"{name}_{n}"] = {
                "backend": name,
                "workers": n,
                "start_s": round(start_s, 3),
                "wall_s": round(wall, 3),
                "episodes_per_s": round(len(jobs) / wall, 4),
                "mean_episode_s": round(mean_ep, 4),
                "overhead_per_episode_s": round(over, 4),
                "overhead_fraction": round(over / mean_ep, 4),
                "batches": stats["batches"],
            }
        base = out["runs"].get(f"{name}_1")
        if base:
            for n in workers:
                r = out["runs"][f"{name}_{n}"]
                r["speedup"] = round(r["episodes_per_s"] / base["episodes_per_s"], 3)
    out["load_average_after"] = round(os.getloadavg()[0], 2)
    return out


def format_sweep_benchmark(result: dict[str, Any]) -> str:
    """A human-readable table of :func:`benchmark_sweep`'s result."""
    lines = [
        f"sweep throughput: {result['episodes']} episodes of {result['spec']} "
        f"({result['simulated_s']:.0f} s simulated), {result['formulation']}; "
        f"{result['cores']} cores, load average {result['load_average_before']} before, "
        f"{result['load_average_after']} after (other work on the machine slows every run)",
        f"{'run':<10}{'ep/s':>8}{'speedup':>9}{'mean ep [s]':>13}"
        f"{'overhead/ep [s]':>17}{'overhead':>10}{'start [s]':>11}",
    ]
    for name, r in result["runs"].items():
        lines.append(
            f"{name:<10}{r['episodes_per_s']:>8.3f}{r.get('speedup', float('nan')):>9.2f}"
            f"{r['mean_episode_s']:>13.3f}{r['overhead_per_episode_s']:>17.4f}"
            f"{r['overhead_fraction']:>10.1%}{r['start_s']:>11.2f}"
        )
    return "\n".join(lines)
