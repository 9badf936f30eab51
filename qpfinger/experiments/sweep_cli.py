"""``qpfinger sweep``: run a sweep spec, resume one, or redraw its report.

    qpfinger sweep SPEC [--formulation F ...] [--backend joblib|ray] [--address ADDR]
                   [--workers N] [--out DIR] [--json F|-] [--seed S] [--quiet]
    qpfinger sweep --resume DIR [...]
    qpfinger sweep --report DIR

Everything a user can get wrong is checked before an episode runs (and, for an unreachable
Ray address, before anything is written): one line, exit 2.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, UnknownNameError
from qpfinger.experiments.cli import (
    emit_json,
    exit_code,
    result_console,
    resumed_command_line,
)
from qpfinger.experiments.wording import plural


def _speed_column() -> Any:
    from rich.progress import ProgressColumn
    from rich.text import Text

    class SpeedColumn(ProgressColumn):
        """Episodes per second over the last 30 s."""

        def render(self, task: Any) -> Text:
            speed = task.finished_speed or task.speed
            return Text("- ep/s" if speed is None else f"{speed:.2f} ep/s", style="cyan")

    return SpeedColumn()


def _progress(console: Any, quiet: bool) -> Any:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _speed_column(),
        TextColumn("elapsed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[failed]} failed"),
        console=console,
        transient=True,
        disable=quiet,
    )


def json_result(spec_name: str, rows: list[dict[str, Any]], swept: list[str]) -> dict[str, Any]:
    """The ``--json`` document: compare-controllers' shape (``suite``, ``formulations``,
    ``episodes`` with its keys plus ``episode`` and the swept fields, ``summary``)."""
    from qpfinger.experiments.compare import _clean, summarise

    hidden = {"traceback", "worker", "grid_point", "sample"}
    from qpfinger.scenario.sweep import DERIVED_AXES, VALID_FIELDS

    scenario_cols = set(VALID_FIELDS) | set(DERIVED_AXES)
    episodes = []
    for r in rows:
        e = {k: v for k, v in r.items() if k not in hidden and (k not in scenario_cols)}
        e.update({k: r.get(k) for k in swept})
        episodes.append(e)
    return _clean(
        {
            "suite": spec_name,
            "formulations": list(dict.fromkeys(str(r["formulation"]) for r in rows)),
            "swept": swept,
            "episodes": episodes,
            "summary": summarise(episodes) if episodes else {},
        }
    )


def _grasp_recipes(names: list[str], fingers: list[tuple[str, ...]]) -> list[dict[str, Any]]:
    """A grasp sweep's recipes, each built for every finger set of the sweep now (an unknown
    family or a bad value is one error before anything runs); names unique."""
    from qpfinger.control.factory import build_grasp_controller
    from qpfinger.control.recipe import load_recipe
    from qpfinger.exceptions import DataFileError

    recipes = [load_recipe(f) for f in names]
    for r in recipes:
        for fs in fingers:
            build_grasp_controller(r, fs)
    got = [r["name"] for r in recipes]
    if len(set(got)) != len(got):
        raise DataFileError(f"formulation names must be unique, got {got}")
    return recipes


def _recipes(
    names: list[str] | None, kind: str = "finger", fingers: list[tuple[str, ...]] | None = None
) -> list[dict[str, Any]]:
    from qpfinger.control.factory import default_formulations
    from qpfinger.experiments.compare import load_recipes

    grasp = kind == "grasp"
    chosen = names or [str(p) for p in default_formulations(grasp=grasp)]
    return _grasp_recipes(chosen, fingers or []) if grasp else load_recipes(chosen)


def _variants(
    spec: Any, recipes: list[dict[str, Any]], fingers: list[tuple[str, ...]] | None = None
) -> list[dict[str, Any]]:
    """The spec's recipe variants (``recipe.*`` axes), each built once now: a value its
    family refuses is one error before anything runs, naming the variant."""
    from qpfinger.control.factory import build_controller, build_grasp_controller

    variants = spec.recipe_variants(recipes)
    if spec.recipe_axes:
        for v in variants:
            try:
                if spec.kind == "grasp":
                    for fs in fingers or []:
                        build_grasp_controller(v, fs)
                else:
                    build_controller(v)
            except (ConfigError, UnknownNameError) as exc:
                where = f"{spec.path or spec.name}, recipe variant {v['name']}"
                raise ConfigError(f"{where}: {exc}") from None
    return variants


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run (or resume) a sweep, or redraw a sweep's report."""
    from rich.console import Console

    from qpfinger.experiments.run_manifest import write_manifest
    from qpfinger.experiments.sweep_backends import make_backend
    from qpfinger.experiments.sweep_report import write_sweep_report
    from qpfinger.experiments.sweep_runner import make_sweep_jobs, run_sweep
    from qpfinger.experiments.sweep_table import (
        ResultTable,
        read_sweep_manifest,
        read_table,
        sweep_differences,
        sweep_files,
        sweep_inputs,
    )
    from qpfinger.resources import output_file, write_atomic
    from qpfinger.scenario.sweep import load_sweep, suite_toml

    console = Console(stderr=True, quiet=args.quiet)
    if args.report:
        extra = [
            opt
            for opt, v in (
                ("SPEC", args.spec), ("--resume", args.resume), ("--formulation", args.formulation),
                ("--seed", args.seed), ("--out", args.out), ("--workers", args.workers),
                ("--address", args.address), ("--json", args.json),
                ("--backend", None if args.backend == "joblib" else args.backend),
            )
            if v is not None
        ]  # fmt: skip
        if extra:
            raise ConfigError(
                f"--report DIR redraws an existing sweep's report from its table alone: "
                f"{', '.join(extra)} would be ignored, give --report DIR only"
            )
        frame, swept = read_table(Path(args.report))
        folder = Path(args.report) if Path(args.report).is_dir() else Path(args.report).parent
        line = _command_line(args)
        if (folder / "manifest.json").is_file():
            line = resumed_command_line(read_sweep_manifest(folder).command_line, line)
        report = write_sweep_report(folder, frame, swept, command_line=line)
        result_console().print(f"report: {report}", soft_wrap=True)
        return 0
    old: dict[str, Any] | None = None
    if args.resume:
        recorded = read_sweep_manifest(Path(args.resume))
        old = recorded.inputs
        spec = load_sweep(args.spec or str(old.get("spec")))
        if spec.path != old.get("spec"):
            raise ConfigError(
                f"--resume {args.resume} ran the spec {old.get('spec')}, not {spec.path}"
            )
        seed = old.get("seed") if args.seed is None else args.seed
        forms = args.formulation or list(
            old.get("base_formulations") or old.get("formulations") or []
        )
        if args.workers is None:  # the run's own --workers, unless given again
            args.workers = recorded_option(recorded.argv, "--workers", int)
    else:
        if not args.spec:
            raise ConfigError(
                "give a sweep spec (a path, or a name in sim/sweeps/), or --resume DIR"
            )
        spec = load_sweep(args.spec)
        seed = args.seed
        forms = args.formulation or list(spec.formulations)
    if seed is not None and seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {seed}")
    points = spec.expand(seed)
    finger_sets = list(dict.fromkeys(tuple(getattr(p.scenario, "fingers", ())) for p in points))
    bases = _recipes(forms, spec.kind, finger_sets)
    recipes = _variants(spec, bases, finger_sets)
    inputs = sweep_inputs(spec, recipes, seed, args.backend, len(points) * len(recipes))
    if spec.recipe_axes:  # a resume loads these, not the variants' names
        inputs["base_formulations"] = [str(r["name"]) for r in bases]
    if old is not None:
        diff = sweep_differences(recorded, inputs)
        if diff:
            raise ConfigError(f"--resume {args.resume}: " + "; ".join(diff))
        out = Path(args.resume)
    else:
        out = Path(args.out or f"runs/sweep-{spec.name}-{datetime.now():%Y%m%d-%H%M%S}")
        if out.exists() and not out.is_dir():
            raise ConfigError(f"--out {out} is a file, not a folder")
        if (out / "manifest.json").is_file():
            raise ConfigError(f"--out {out} already holds a sweep: resume it with --resume {out}")
    if args.json and args.json != "-":
        p = Path(args.json)
        if p.is_dir():
            raise ConfigError(f"--json {p} is a folder, not a file")
    jobs = make_sweep_jobs(spec.name, points, recipes)
    backend = make_backend(args.backend, args.workers, args.address)
    backend.start()  # an unreachable cluster fails here, before anything is written
    try:
        if args.json and args.json != "-":
            output_file(args.json, "--json file")
        table = ResultTable(out, spec.swept_fields, [str(r["name"]) for r in recipes])
        if old is None:
            argv = list(getattr(args, "argv", ["qpfinger"]))[1:]
            line = _command_line(args)
            write_manifest(out, "sweep", inputs, sweep_files(spec, recipes), argv, line)
            write_atomic(
                out / "scenarios.toml", suite_toml(spec.name, points, spec.description, spec.kind)
            )
        console.print(
            f"sweep {spec.name}: {plural(len(points), 'scenario')} x "
            f"{plural(len(recipes), 'formulation')} = {plural(len(jobs), 'episode')} on "
            f"{args.backend} ({plural(backend.workers, 'worker')}); {out}/",
            soft_wrap=True,
        )
        with _progress(console, args.quiet) as progress:
            task = progress.add_task("episodes", total=len(jobs), failed=0)
            failed = 0
            progress.update(task, completed=len(table.done() & {j.key for j in jobs}))

            def tick(n: int, row: dict[str, Any]) -> None:
                nonlocal failed
                failed += 0 if row.get("success") else 1
                progress.update(task, advance=n, failed=failed)

            try:
                stats = run_sweep(jobs, backend, table, progress=tick)
            except KeyboardInterrupt:
                progress.stop()
                kept = len(table.done() & {j.key for j in jobs})
                print(
                    f"interrupted: {kept} of {plural(len(jobs), 'episode')} done and kept in "
                    f"{out}/; resume with: qpfinger sweep --resume {shlex.quote(str(out))}",
                    file=sys.stderr,
                )
                return 130
    finally:
        backend.stop()
    rows = [table.rows[j.key] for j in jobs if j.key in table.rows]
    frame, swept = read_table(out)
    line = _command_line(args)
    if old is not None:
        line = resumed_command_line(recorded.command_line, line)
    report = write_sweep_report(out, frame, swept, command_line=line)
    result = json_result(spec.name, rows, list(spec.swept_fields))
    emit_json(result, args.json)
    if not args.quiet:
        from rich.table import Table

        t = Table(title=f"sweep {spec.name}: {len(points)} scenarios")
        t.add_column("formulation", no_wrap=True)
        for col in ("episodes", "success", "errors", "slip eps", "losses"):
            t.add_column(col)
        for name, s in result["summary"].items():
            t.add_row(
                name,
                str(s["episodes"]),
                f"{s['success_rate']:.0%}",
                str(s["errors"]),
                str(s["slip_episodes"]),
                str(s["contact_losses"]),
            )
        results = result_console(json_target=args.json)
        results.print(t)
        from qpfinger.experiments.cli import calibration_line

        for name, s in result["summary"].items():
            for mode, c in (s.get("by_calibration") or {}).items():
                results.print(f"  {name} {calibration_line(mode, c)}", soft_wrap=True)
            if s.get("force_infeasible"):
                results.print(
                    f"  {name}: {s['force_infeasible']} force-infeasible targets (judged at "
                    f"the clamped force), success {s['success_rate_force_infeasible']:.0%}",
                    soft_wrap=True,
                )
        rate = stats["episodes"] / stats["wall_s"] if stats["wall_s"] > 0 else 0.0
        results.print(
            f"{stats['episodes']} episodes run ({stats['skipped']} already done) in "
            f"{stats['wall_s']:.1f} s: {rate:.2f} episodes/s; table: {out / 'results.parquet'}; "
            f"report: {report}",
            soft_wrap=True,
        )
    return exit_code(rows)


def recorded_option(argv: list[str], option: str, kind: Any = str) -> Any:
    """The value of ``option`` in a recorded argv (``--workers 2`` or ``--workers=2``; None
    when absent or unreadable)."""
    for i, a in enumerate(argv):
        value = None
        if a == option and i + 1 < len(argv):
            value = argv[i + 1]
        elif a.startswith(option + "="):
            value = a.split("=", 1)[1]
        if value is not None:
            try:
                return kind(value)
            except ValueError:
                return None
    return None


def _command_line(args: argparse.Namespace) -> str:
    """The command line as the user typed it (``qpfinger.cli.main`` sets it; ``sys.argv``
    when the command is called otherwise): the manifest and the report record the same."""
    import shlex

    line = getattr(args, "command_line", "")
    return line or (shlex.join(["qpfinger", *sys.argv[1:]]) if sys.argv else "")


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``qpfinger sweep`` to the ``qpfinger`` parser."""
    p = sub.add_parser(
        "sweep",
        help="run every formulation over a sweep spec's scenarios (grid or random axes)",
        description="Run a sweep spec (sim/sweeps/*.toml): a base scenario plus axes, every "
        "formulation on every expanded scenario, results in one table (Parquet + CSV) and "
        "a report (success maps per finger, per axis, the worst scenarios).",
    )
    p.add_argument("spec", nargs="?", help="sweep spec TOML (path, or name in sim/sweeps/)")
    p.add_argument(
        "--formulation",
        action="append",
        help="recipe TOML (repeatable; default: every recipe in formulations/)",
    )
    p.add_argument("--backend", default="joblib", help="joblib (this machine; default) or ray")
    p.add_argument("--address", help="a Ray cluster's address (host:port, ray://host:port, auto)")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--out", help="output folder (default runs/sweep-<name>-<timestamp>/)")
    p.add_argument("--resume", metavar="DIR", help="finish an interrupted sweep in DIR")
    p.add_argument("--json", metavar="FILE", help="write the JSON there ('-' for stdout)")
    p.add_argument("--seed", type=int, help="seed of the random draws (added to scenario seeds)")
    p.add_argument("--report", metavar="DIR", help="redraw DIR's report from its table only")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    p.set_defaults(handler=cmd_sweep)
