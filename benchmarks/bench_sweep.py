"""Throughput of ``qpfinger sweep``: episodes/s with 1 and 2 workers and the machinery's
overhead per episode (see :mod:`qpfinger.experiments.sweep_benchmark`; results in
``docs/benchmarks.md``). Not a test: timings depend on the machine.

Run: ``python benchmarks/bench_sweep.py [--episodes N] [--ray] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys

from qpfinger.experiments.sweep_benchmark import benchmark_sweep, format_sweep_benchmark


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_sweep.py", description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=24, help="episodes per run (>= 2)")
    parser.add_argument("--ray", action="store_true", help="also on a local Ray")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.episodes < 2:
        parser.error("--episodes must be >= 2")
    backends = ("joblib", "ray") if args.ray else ("joblib",)
    result = benchmark_sweep(episodes=args.episodes, backends=backends)
    print(json.dumps(result, indent=1) if args.json else format_sweep_benchmark(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
