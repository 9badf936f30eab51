"""Stage benchmarks of the control loop (the same as ``qpfinger bench``).

Run: ``python benchmarks/bench_stages.py [--json] [--quick] [--scaling] [--tsid] [--profile]``.
Prints the median and p99 [us] of every stage of the loop, the ratios measured in the same
run, the closed-loop real-time factor and the issue-8 targets (see
``docs/benchmarks.md``). Not a test: timings depend on the machine.
"""

from __future__ import annotations

import argparse
import sys

from qpfinger.cli import _run
from qpfinger.experiments.benchmark import register


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_stages.py", description=__doc__.split("\n")[0])
    parser.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    register(parser.add_subparsers(dest="command", required=True))
    return _run(parser, ["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
