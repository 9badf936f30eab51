"""``qpfinger run`` and ``qpfinger compare`` / ``compare-controllers``.

Every output path is checked before the first episode runs (one line and exit 2 for a file
where a folder is needed, a folder where a file is needed, or a place that cannot be
written), and every file is written atomically with the usual mode
(:func:`qpfinger.resources.write_atomic`). A comparison writes ``manifest.json`` into its run
folder at the start (:mod:`qpfinger.experiments.run_manifest`); ``--resume DIR`` reads the
suites, formulations, seed and video setting from it and continues exactly that run.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, OutputPathError
from qpfinger.resources import output_dir, output_file, write_atomic

COMPARE_INPUTS = ("suites", "formulations", "seed", "video")
"""The inputs of a comparison that its manifest records and a resume must not change."""


def _with_seed(suite: Any, seed: int | None) -> Any:
    if not seed:
        return suite
    scen = tuple(s.model_copy(update={"seed": s.seed + seed}) for s in suite.scenarios)
    return suite.model_copy(update={"scenarios": scen})


def _json_target(target: str | None) -> Path | None:
    """The ``--json FILE`` path, checked before anything runs (None: no file, or stdout)."""
    if target is None or target == "-":
        return None
    return output_file(target, "--json")


def emit_json(data: Any, target: str | None) -> None:
    """Write ``data`` as JSON to ``target`` (``-``: standard output; None: nowhere)."""
    if target is None:
        return
    text = json.dumps(data, indent=1)
    if target == "-":
        print(text)
    else:
        write_atomic(target, text + "\n")


def _video_note() -> None:
    """Say before the run when ``--video`` writes GIF files (no ``video`` extra)."""
    from qpfinger.simulation.video import VIDEO_EXTRA_NOTE, video_suffix

    if video_suffix() == ".gif":
        print(f"--video: {VIDEO_EXTRA_NOTE}", file=sys.stderr)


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
    controller = build_controller(recipe)
    out = output_dir(args.out or f"runs/{datetime.now():%Y%m%d-%H%M%S}-{scenario.name}", "--out")
    if args.video:
        _video_note()
    log = run_episode(scenario, controller)
    m = episode_metrics(log, recipe["name"]).to_json()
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
        print(friction_line(log.meta.get("joint_friction")))
        print(f"log and figure written to {out}/")
    return 0


def calibration_line(mode: str, c: dict[str, Any]) -> str:
    """One line of a summary's ``by_calibration`` entry."""

    def pct(v: Any) -> str:
        return "-" if v is None else f"{v:.0%}"

    return (
        f"calibration {mode}: {c['episodes']} episodes, success {pct(c['success_rate'])}, "
        f"true direction {pct(c['true_direction_rate'])}, true normal force within 10 % "
        f"{pct(c['true_normal_force_rate'])}"
    )


def friction_line(report: dict[str, Any] | None) -> str:
    """The identified joint friction of an episode (``meta["joint_friction"]``) in one line."""
    if not report:
        return f"{'joint_friction':>26}: not identified"
    fin = report["final"]
    parts = []
    for i, (fc, fv, b) in enumerate(zip(fin["coulomb"], fin["viscous"], fin["offset"],
                                        strict=True)):  # fmt: skip
        if fin["converged"][i]:
            parts.append(f"j{i} Fc {fc * 1e3:.1f} mN m, Fv {fv * 1e3:.1f} mN m s, b {b * 1e3:.1f}")
        elif fin["one_way"][i]:
            parts.append(f"j{i} one way: b - Fc {b * 1e3:.1f} mN m")
        else:
            parts.append(f"j{i} not identified ({fin['samples'][i]} samples)")
    return f"{'joint_friction':>26}: " + "; ".join(parts)


def jobs_recipes(jobs: Any) -> list[dict[str, Any]]:
    """The distinct recipes of the jobs, in order."""
    seen: dict[str, dict[str, Any]] = {}
    for j in jobs:
        seen.setdefault(j.recipe["_path"], j.recipe)
    return list(seen.values())


def _resume_folder(path: str) -> Path:
    """The folder of ``--resume``: it must exist, be a folder, and be writable."""
    p = Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"--resume {p} is a file, not a run folder")
    if not p.is_dir():
        raise ConfigError(f"--resume {p}: no such run folder")
    return output_dir(p, "--resume")


def compare_inputs(args: argparse.Namespace) -> tuple[dict[str, Any], Path]:
    """The inputs of a comparison (suite and recipe files resolved, seed, video) and its run
    folder (for a new run not created yet); with ``--resume`` they come from the folder's
    manifest, checked against what the command line gives again.

    Raises:
        ConfigError: a resume whose inputs conflict with the manifest, or whose files changed
            since the run started (each difference named).
        DataFileError: a resume folder without a manifest.
        OutputPathError: an output folder that cannot be used.
    """
    from qpfinger.control.factory import default_formulations
    from qpfinger.control.recipe import load_recipe
    from qpfinger.experiments.run_manifest import manifest_differences, read_manifest
    from qpfinger.scenario import default_suite_path, load_suite

    given: dict[str, Any] = {}
    if args.suite:
        given["suites"] = [load_suite(s).path for s in args.suite]
    if args.formulation:
        given["formulations"] = [load_recipe(f)["_path"] for f in args.formulation]
    if args.seed is not None:
        given["seed"] = int(args.seed)
    if args.video is not None:
        given["video"] = bool(args.video)
    if not args.resume:
        inputs = {
            "suites": given.get("suites", [str(default_suite_path())]),
            "formulations": given.get(
                "formulations", [str(p.resolve()) for p in default_formulations()]
            ),
            "seed": given.get("seed", 0),
            "video": given.get("video", False),
        }
        return inputs, Path(args.out or f"runs/{datetime.now():%Y%m%d-%H%M%S}")
    out = _resume_folder(args.resume)
    if args.out and Path(args.out).expanduser().resolve() != out.resolve():
        raise ConfigError(
            f"--out {args.out} and --resume {args.resume} name different folders: a resume "
            "writes into the run folder it continues"
        )
    manifest = read_manifest(out)
    if manifest.command != "compare":
        raise ConfigError(
            f"--resume {out} is a {manifest.command} folder, not a comparison's: resume it with "
            f"qpfinger {manifest.command} --resume {out}"
        )
    diffs = manifest_differences(manifest, "compare", given)
    if diffs:
        raise ConfigError(
            f"--resume {out} cannot continue that run: "
            + "; ".join(diffs)
            + " (resume with --resume alone, or start a new run with --out)"
        )
    missing = [k for k in COMPARE_INPUTS if k not in manifest.inputs]
    if missing:
        raise ConfigError(f"--resume {out}: the manifest lacks the inputs {missing}")
    return {k: manifest.inputs[k] for k in COMPARE_INPUTS}, out


def result_console(quiet: bool = False, json_target: str | None = None) -> Any:
    """The console of a command's results: standard output (progress and logs go to
    standard error; with ``--json -`` the JSON is the result on standard output and the table
    goes to standard error), never wrapped to 80 columns in a pipe or a log file."""
    from rich.console import Console

    console = Console(quiet=quiet, stderr=json_target == "-")
    if not console.is_terminal:
        console.width = 240  # a log file or a pipe: room for the whole table
    return console


def resumed_command_line(started: str, now: str) -> str:
    """The command lines a report of a resumed run records: the one that started it, and
    the one that continued it (as a shell comment)."""
    if not started or started == now:
        return now or started
    return f"{started}\n# resumed (or redrawn) with: {now}" if now else started


def _count_and_rate(count: int, rate: float | None) -> str:
    return f"{count} ({rate:.0%})" if rate is not None else str(count)


def _grasp_suites(names: list[str]) -> bool:
    """True when the ``--suite`` files are grasp suites (``kind = "grasp"``); a mix of grasp
    and one-finger suites is an error."""
    from qpfinger.resources import read_toml, resolve_user_path
    from qpfinger.scenario import is_grasp_suite

    kinds = [is_grasp_suite(read_toml(resolve_user_path(n, "sim", "suites"), "suite"))
             for n in names]  # fmt: skip
    if any(kinds) and not all(kinds):
        raise ConfigError(
            '--suite mixes grasp suites (kind = "grasp") and one-finger suites: compare '
            "them in separate runs"
        )
    return bool(kinds) and all(kinds)


def cmd_compare_grasp(args: argparse.Namespace) -> int:
    """compare-controllers on grasp suites (:mod:`qpfinger.experiments.grasp_compare`)."""
    from rich.console import Console

    from qpfinger.control.factory import default_formulations
    from qpfinger.control.recipe import load_recipe
    from qpfinger.experiments.grasp_compare import run_grasp_comparison, write_grasp_comparison
    from qpfinger.scenario import load_grasp_suite

    if args.resume:
        raise ConfigError("--resume is not supported for grasp suites yet; start a new run")
    suites = [load_grasp_suite(s) for s in args.suite]
    formulations = (
        [load_recipe(f)["_path"] for f in args.formulation]
        if args.formulation
        else [str(p) for p in default_formulations(grasp=True)]
    )
    out = output_dir(Path(args.out or f"runs/{datetime.now():%Y%m%d-%H%M%S}"), "--out")
    console = Console(stderr=True, quiet=args.quiet)

    def tick(row: dict[str, Any]) -> None:
        console.print(f"{row['scenario']} {row['formulation']}: "
                      f"{'ok' if row.get('success') else 'fail'}")  # fmt: skip

    if args.video:
        _video_note()
    videos = out / "videos" if args.video else None
    rows = run_grasp_comparison(suites, formulations, tick, figures=out / "figures", videos=videos)
    summary = write_grasp_comparison(out, rows)
    for name, s in summary.items():
        console.print(f"{name}: {s['success']}/{s['episodes']} succeeded, {s['dropped']} dropped")
    if args.json:
        emit = json.dumps({"summary": summary, "episodes": rows}, default=str)
        if args.json == "-":
            print(emit)
        else:
            Path(args.json).write_text(emit)
    console.print(f"report: {out / 'report.md'}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Every formulation on every scenario of the suites; report in --out (or the --resume
    folder)."""
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from qpfinger.experiments.compare import make_jobs, run_jobs, summarise
    from qpfinger.experiments.faults_report import faults_table
    from qpfinger.experiments.report import write_report
    from qpfinger.experiments.run_manifest import write_manifest
    from qpfinger.scenario import load_suite

    if args.jobs == 0 or args.jobs < -1:
        raise ConfigError(f"--jobs must be >= 1 or -1 (all cores), got {args.jobs}")
    if _grasp_suites(args.suite or []):
        return cmd_compare_grasp(args)
    inputs, out = compare_inputs(args)
    suites = [_with_seed(load_suite(s), inputs["seed"]) for s in inputs["suites"]]
    jobs = make_jobs(suites, inputs["formulations"])
    _json_target(args.json)  # checked now, written at the end
    command = getattr(args, "argv", None) or ["compare-controllers"]
    command_line = getattr(args, "command_line", "")
    if args.resume:  # the report records the command that started the run, then this one
        from qpfinger.experiments.run_manifest import read_manifest

        command_line = resumed_command_line(read_manifest(out).command_line, command_line)
    else:
        out = output_dir(out, "--out")
        write_manifest(
            out,
            "compare",
            inputs,
            # a recipe's file and every recipe it extends
            files=[*inputs["suites"], *(src for r in jobs_recipes(jobs) for src in r["_sources"])],
            argv=command[1:],
            command_line=command_line,
        )
    if inputs["video"]:
        _video_note()
    console = Console(stderr=True, quiet=args.quiet)  # progress and episode lines
    results = result_console(args.quiet, args.json)  # the table and where the report is
    with Progress(console=console, transient=True, disable=args.quiet) as progress:
        task = progress.add_task("episodes", total=len(jobs))

        def tick(m: dict[str, Any]) -> None:
            progress.advance(task)
            if not args.quiet:
                flag = "ok" if m.get("success") else ("ERROR" if m.get("error") else "fail")
                progress.console.print(f"  {m['scenario']:<32} {m['formulation']:<20} {flag}")

        try:
            episodes = run_jobs(
                jobs,
                out,
                n_jobs=args.jobs,
                resume=bool(args.resume),
                progress=tick,
                video=bool(inputs["video"]),
            )
        except KeyboardInterrupt:  # every finished episode is on disk already
            progress.stop()
            print(
                f"interrupted; resume with: {command[0]} "
                f"{'' if command[0] == 'compare-controllers' else 'compare '}"
                f"--resume {shlex.quote(str(out))}",
                file=sys.stderr,
            )
            return 130
    recipes = list(dict.fromkeys(j.formulation for j in jobs))
    result: dict[str, Any] = {
        "suite": ",".join(s.name for s in suites),
        "formulations": recipes,
        "episodes": episodes,
        "summary": summarise(episodes),
    }
    faults = faults_table(out, episodes)
    if faults:
        result["faults"] = faults
    write_report(out, result, command_line)
    emit_json(result, args.json)
    if not args.quiet:
        table = Table(title=f"compare-controllers: {result['suite']}")
        table.add_column("formulation", no_wrap=True, min_width=max(map(len, recipes), default=11))
        for col in (
            "episodes",
            "success",
            "feasible (success)",
            "infeasible (success)",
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
                _count_and_rate(s["feasible"], s["success_rate_feasible"]),
                _count_and_rate(s["infeasible"], s["success_rate_infeasible"]),
                f(s["median_theta_true_final_rad"]),
                f(s["p90_theta_true_final_rad"]),
                f(s["median_theta_meas_final_rad"]),
                str(s["contact_losses"]),
                str(s["slip_episodes"]),
                f(s["tick_us_median"]),
            )
        results.print(table)
        for name, s in result["summary"].items():
            for mode, c in (s.get("by_calibration") or {}).items():
                results.print(f"  {name} {calibration_line(mode, c)}", soft_wrap=True)
        results.print(f"report: {out / 'report.md'}", soft_wrap=True)
    return exit_code(episodes)


EXIT_ERRORS = 1
"""Exit code of a comparison or sweep that finished with error rows (episodes that crashed):
the report is written, and a script sees that something went wrong."""


def exit_code(episodes: Any) -> int:
    """0 when no episode crashed, :data:`EXIT_ERRORS` when any has an ``error``."""
    return EXIT_ERRORS if any(e.get("error") for e in episodes) else 0


def cmd_log_export(args: argparse.Namespace) -> int:
    """``qpfinger log export LOG.npz --mcap OUT.mcap``: a log as MCAP (Foxglove, ROS 2)."""
    from qpfinger.simulation.episode_log import EpisodeLog

    out = EpisodeLog.load(args.log).export_mcap(args.mcap)
    print(f"wrote {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``run``, ``compare`` and ``log`` to the ``qpfinger`` parser."""
    p = sub.add_parser("run", help="run one episode of a suite with one formulation")
    p.add_argument("suite", help="suite TOML (path, or name in sim/suites/)")
    p.add_argument("--scenario", required=True, help="scenario name in the suite")
    p.add_argument("--formulation", required=True, help="recipe TOML (path or name)")
    p.add_argument("--out", help="output folder (default runs/<timestamp>-<scenario>/)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--seed", type=int, help="offset added to the scenario's seed")
    p.add_argument(
        "--video",
        action="store_true",
        help="also render a video (MP4 with the video extra, else GIF; MUJOCO_GL=egl)",
    )
    p.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(handler=cmd_run)

    c = sub.add_parser("compare", help="every formulation on every scenario (compare-controllers)")
    add_compare_arguments(c)
    c.set_defaults(handler=cmd_compare)

    lg = sub.add_parser("log", help="episode and controller logs")
    lsub = lg.add_subparsers(dest="log_command", required=True, metavar="ACTION")
    e = lsub.add_parser("export", help="export a log (.npz) to MCAP for Foxglove and ROS 2 tools")
    e.add_argument("log", help="the log (.npz: an episode's or a controller log)")
    e.add_argument("--mcap", required=True, metavar="OUT", help="the MCAP file to write")
    e.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    e.set_defaults(handler=cmd_log_export)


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
    c.add_argument(
        "--resume",
        metavar="DIR",
        help="finish the interrupted run in DIR, with the suites, formulations, seed and video "
        "setting of its manifest.json",
    )
    c.add_argument(
        "--video",
        action="store_true",
        default=None,
        help="also render a video per episode (MP4 with the video extra, else GIF)",
    )
    c.add_argument("--debug", action="store_true", help="show tracebacks of errors")
