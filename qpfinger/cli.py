"""Command-line entry points: ``qpfinger <command>`` and ``compare-controllers``.

Every error a user can cause ends with exit code 2 and one line naming the problem and the
valid choices; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from qpfinger.exceptions import QPFingerError

Handler = Callable[[argparse.Namespace], int]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (the problem, and where the valid
    choices are), exit code 2, like every other error a user can cause."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _version_action(parser: argparse.ArgumentParser) -> None:
    from qpfinger.resources import package_version

    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {package_version('qpfinger')}"
    )


def _cmd_check_model(args: argparse.Namespace) -> int:
    from qpfinger.simulation.parity import BOUNDS, UPSTREAM_FK_BOUND, check_parity

    report = check_parity(configurations=args.configurations, seed=args.seed)
    if args.json:
        print(json.dumps(report.to_json()))
    else:
        print(f"parity of pinocchio and MuJoCo at {report.configurations} random states")
        for k, v in report.max_abs_diff.items():
            flag = "ok" if v <= BOUNDS[k] else "FAIL"
            print(f"  {k:<9} max abs diff {v:.3e}  (bound {BOUNDS[k]:.0e})  {flag}")
        up = report.upstream_fk_max_abs_diff
        if up is None:
            print("  upstream  example-robot-data is not installed: FK against it not checked")
        else:
            flag = "ok" if up <= UPSTREAM_FK_BOUND else "FAIL"
            print(
                f"  upstream  fingertip FK max abs diff {up:.3e}  "
                f"(bound {UPSTREAM_FK_BOUND:.0e})  {flag}"
            )
        for scene, warns in report.scene_warnings.items():
            print(f"  scene {scene}: {warns if warns else 'ok'}")
    return 0 if report.ok else 1


def build_parser() -> argparse.ArgumentParser:
    """The ``qpfinger`` argument parser with all its subcommands."""
    parser = OneLineParser(
        prog="qpfinger",
        description="Tactile fingertip force-direction control: model checks, tactile and "
        "stability tools, episodes, controller comparisons and benchmarks.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    _version_action(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("check-model", help="parity of the pinocchio and MuJoCo hand models")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--configurations", type=int, default=100, help="random states (>= 1)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(handler=_cmd_check_model)

    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


def compare_parser() -> argparse.ArgumentParser:
    """The ``compare-controllers`` argument parser (the options of ``qpfinger compare``)."""
    from qpfinger.experiments.cli import add_compare_arguments, cmd_compare

    parser = OneLineParser(
        prog="compare-controllers",
        description="Every formulation on every scenario of the suites: report, metrics, "
        "figures (same as qpfinger compare).",
    )
    _version_action(parser)
    add_compare_arguments(parser)
    parser.set_defaults(handler=cmd_compare)
    return parser


def _register_experiments(sub: argparse._SubParsersAction) -> None:
    from qpfinger.experiments.cli import register

    register(sub)


def _register_tactile(sub: argparse._SubParsersAction) -> None:
    from qpfinger.experiments.tactile_evaluation import register_cli

    register_cli(sub)


def _register_stability(sub: argparse._SubParsersAction) -> None:
    from qpfinger.experiments.stability_cli import register

    register(sub)


def _register_sweep(sub: argparse._SubParsersAction) -> None:
    from qpfinger.experiments.sweep_cli import register

    register(sub)


def _register_calibrate(sub: argparse._SubParsersAction) -> None:
    from qpfinger.experiments.calibration_cli import register

    register(sub)


def _register_bench(sub: argparse._SubParsersAction) -> None:
    from qpfinger.experiments.benchmark import register

    register(sub)


def _register_hardware(sub: argparse._SubParsersAction) -> None:
    from qpfinger.experiments.hardware_cli import register

    register(sub)


_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _register_experiments,
    _register_tactile,
    _register_stability,
    _register_sweep,
    _register_calibrate,
    _register_bench,
    _register_hardware,
]


def _run(
    parser: argparse.ArgumentParser, argv: Sequence[str], command: Sequence[str] | None = None
) -> int:
    """Parse ``argv`` and run its handler; ``command`` is the command line as the user typed
    it (program and arguments; default ``qpfinger`` and ``argv``), which reports and run
    manifests record."""
    debug = "--debug" in argv
    command = ["qpfinger", *argv] if command is None else list(command)
    try:
        args = parser.parse_args(argv)
        args.argv = command
        args.command_line = shlex.join(command)
        handler: Handler = args.handler
        return handler(args)
    except QPFingerError as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``qpfinger`` (``argv``: the arguments; default ``sys.argv[1:]``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    return _run(build_parser(), args, ["qpfinger", *args])


def compare_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``compare-controllers`` (same as ``qpfinger compare``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    return _run(compare_parser(), args, ["compare-controllers", *args])


if __name__ == "__main__":
    raise SystemExit(main())
