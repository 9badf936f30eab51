"""``qpfinger run`` and ``qpfinger compare`` / ``compare-controllers``."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError


def _with_seed(suite: Any, seed: int | None) -> Any:
    if seed is None:
        return suite
    scen = tuple(s.model_copy(update={"seed": s.seed + seed}) for s in suite.scenarios)
    return suite.model_copy(update={"scenarios": scen})


def _emit_json(data: Any, target: str | None) -> None:
    if target is None:
        return
    text = json.dumps(data, indent=1)
    if target == "-":
        print(text)
    else:
        Path(target).write_text(text + "\n")


def cmd_run(args: argparse.Namespace) -> int:
    """Run one episode, print its metrics, write its log and figure."""
    from qpfinger.control.factory import build_controller
    from qpfinger.control.recipe import load_recipe
    from qpfinger.experiments.metrics import episode_metrics
    from qpfinger.experiments.plots import paper_figure
    from qpfinger.scenario import load_suite
    from qpfinger.simulation.runner import run_episode

    suite = _with_seed(load_suite(args.suite), args.seed)
    scenario = suite.get(args.scenario)
    recipe = load_recipe(args.formulation)
    log = run_episode(scenario, build_controller(recipe))
    m = episode_metrics(log, recipe["name"]).to_json()
    out = Path(args.out or f"runs/{datetime.now():%Y%m%d-%H%M%S}-{scenario.name}")
    stem = f"{scenario.name}__{recipe['name']}"
    log.save(out / f"{stem}.npz")
    paper_figure(log, out / f"{stem}.png")
    if args.video:
        from qpfinger.simulation.video import render_episode

        render_episode(scenario, log, out / f"{stem}.mp4")
    if args.json:
        print(json.dumps(m, indent=1))
    else:
        for k, v in m.items():
            print(f"{k:>26}: {v}")
        print(f"log and figure written to {out}/")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Every formulation on every scenario of the suites; report in --out."""
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from qpfinger.control.factory import default_formulations
    from qpfinger.experiments.compare import make_jobs, run_jobs, summarise
    from qpfinger.experiments.report import write_report
    from qpfinger.scenario import default_suite_path, load_suite

    if args.jobs == 0 or args.jobs < -1:
        raise ConfigError(f"--jobs must be >= 1 or -1 (all cores), got {args.jobs}")
    suites = [
        _with_seed(load_suite(s), args.seed) for s in (args.suite or [str(default_suite_path())])
    ]
    forms = args.formulation or [str(p) for p in default_formulations()]
    jobs = make_jobs(suites, forms)
    if args.resume:
        out = Path(args.resume)
        if not out.is_dir():
            raise ConfigError(f"--resume {out}: no such run folder")
    else:
        out = Path(args.out or f"runs/{datetime.now():%Y%m%d-%H%M%S}")
    out.mkdir(parents=True, exist_ok=True)
    console = Console(stderr=True, quiet=args.quiet)
    if not console.is_terminal:
        console.width = 140  # a log file or a pipe: room for the whole table
    with Progress(console=console, transient=True, disable=args.quiet) as progress:
        task = progress.add_task("episodes", total=len(jobs))

        def tick(m: dict[str, Any]) -> None:
            progress.advance(task)
            if not args.quiet:
                flag = "ok" if m.get("success") else ("ERROR" if m.get("error") else "fail")
                progress.console.print(f"  {m['scenario']:<32} {m['formulation']:<20} {flag}")

        episodes = run_jobs(
            jobs, out, n_jobs=args.jobs, resume=bool(args.resume), progress=tick, video=args.video
        )
    recipes = list(dict.fromkeys(j.formulation for j in jobs))
    result: dict[str, Any] = {
        "suite": ",".join(s.name for s in suites),
        "formulations": recipes,
        "episodes": episodes,
        "summary": summarise(episodes),
    }
    from qpfinger.experiments.faults_report import faults_table

    faults = faults_table(out, episodes)
    if faults:
        result["faults"] = faults
    command_line = shlex.join(["compare-controllers", *sys.argv[2:]]) if sys.argv else ""
    write_report(out, result, command_line)
    _emit_json(result, args.json)
    if not args.quiet:
        table = Table(title=f"compare-controllers: {result['suite']}")
        for col in (
            "formulation",
            "episodes",
            "success",
            "median θ_true",
            "p90 θ_true",
            "median θ_meas",
            "losses",
            "slip eps",
            "tick µs",
        ):
            table.add_column(col)
        for name, s in result["summary"].items():

            def f(v: Any) -> str:
                return "-" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))

            table.add_row(
                name,
                str(s["episodes"]),
                f"{s['success_rate']:.0%}",
                f(s["median_theta_true_final_rad"]),
                f(s["p90_theta_true_final_rad"]),
                f(s["median_theta_meas_final_rad"]),
                str(s["contact_losses"]),
                str(s["slip_episodes"]),
                f(s["tick_us_median"]),
            )
        console.print(table)
        console.print(f"report: {out / 'report.md'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``run`` and ``compare`` to the ``qpfinger`` parser."""
    p = sub.add_parser("run", help="run one episode of a suite with one formulation")
    p.add_argument("suite", help="suite TOML (path, or name in sim/suites/)")
    p.add_argument("--scenario", required=True, help="scenario name in the suite")
    p.add_argument("--formulation", required=True, help="recipe TOML (path or name)")
    p.add_argument("--out", help="output folder (default runs/<timestamp>-<scenario>/)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--seed", type=int, help="offset added to the scenario's seed")
    p.add_argument("--video", action="store_true", help="also render an MP4 (MUJOCO_GL=egl)")
    p.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(handler=cmd_run)

    c = sub.add_parser("compare", help="every formulation on every scenario (compare-controllers)")
    add_compare_arguments(c)
    c.set_defaults(handler=cmd_compare)


def add_compare_arguments(c: argparse.ArgumentParser) -> None:
    """Options of ``compare-controllers``."""
    c.add_argument("--suite", action="append", help="suite TOML (repeatable; default: default)")
    c.add_argument(
        "--formulation",
        action="append",
        help="recipe TOML (repeatable; default: every recipe in formulations/)",
    )
    c.add_argument("--jobs", type=int, default=-1, help="parallel episodes (-1: all cores)")
    c.add_argument("--out", help="output folder (default runs/<timestamp>/)")
    c.add_argument("--json", metavar="FILE", help="write the JSON there ('-' for stdout)")
    c.add_argument("--seed", type=int, help="offset added to every scenario's seed")
    c.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    c.add_argument("--resume", metavar="DIR", help="finish an interrupted run in DIR")
    c.add_argument("--video", action="store_true", help="also render an MP4 per episode")
    c.add_argument("--debug", action="store_true", help="show tracebacks of errors")
