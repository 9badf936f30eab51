"""``qpfinger calibrate collect | fit | evaluate``: tactile calibration from the command line.

* ``collect --finger F --out DIR``: run the calibration rig (MuJoCo: a sphere indenter on a
  simulated Nano17, a grid of spots, loading and unloading staircases) on one fingertip and
  write the data set (counts, reference forces, q, tau, estimated contact points) into DIR.
* ``fit DIR --out FILE [--in-situ]``: fit a calibration (per-taxel polynomial, scikit-learn
  ridge) to the reference forces, or with ``--in-situ`` to the forces estimated from the
  joint torques, and write the JSON calibration file.
* ``evaluate [--json]``: calibrate one sensor per finger on the rig and read held-out contacts
  (other objects, spots and forces) raw, with the reference and with the in-situ calibration.

Handlers take the parsed ``args`` and return an exit code; errors are qpfinger exceptions
(exit 2 at the command line).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

from qpfinger.exceptions import ConfigError
from qpfinger.types import FINGERS


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _sensor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="sensor seed (default %(default)s)")
    p.add_argument(
        "--noise-scale",
        type=float,
        default=1.0,
        help="x the default sensor noise (default %(default)s)",
    )


def _sensor_settings(args: argparse.Namespace) -> object:
    from qpfinger.tactile.xela_sensor import TactileSensorSettings

    if not (args.noise_scale >= 0):
        raise ConfigError(f"--noise-scale must be >= 0, got {args.noise_scale}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    base = TactileSensorSettings()
    return replace(base, noise_std=base.noise_std * args.noise_scale, seed=args.seed)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``calibrate collect|fit|evaluate`` to the ``qpfinger`` parser."""
    p = subparsers.add_parser("calibrate", help="tactile calibration: rig data, fit, evaluation")
    sub = p.add_subparsers(dest="calibrate_command", required=True, metavar="STEP")

    c = sub.add_parser("collect", help="run the calibration rig on one fingertip (MuJoCo)")
    c.add_argument("--finger", required=True, choices=FINGERS, help="the fingertip")
    c.add_argument("--out", required=True, help="folder of the data set")
    _sensor_arguments(c)
    c.add_argument(
        "--joint-friction",
        type=float,
        default=0.0,
        help="Coulomb friction of the simulated hand's joints [N m] (default %(default)s)",
    )
    c.add_argument(
        "--torque-offset",
        type=float,
        default=0.0,
        help="torque offset of every joint of the simulated hand [N m] (default %(default)s)",
    )
    c.add_argument("--rig-seed", type=int, default=0, help="poses and spot order")
    c.set_defaults(handler=cmd_collect)

    f = sub.add_parser("fit", help="fit a calibration file to a data set")
    f.add_argument("data", help="folder written by `qpfinger calibrate collect`")
    f.add_argument("--out", required=True, help="calibration file to write (.json)")
    f.add_argument(
        "--in-situ",
        action="store_true",
        help="fit to forces estimated from the joint torques instead of the reference sensor",
    )
    f.add_argument("--degree", type=int, default=2, help="polynomial degree 1-3 (default 2)")
    f.add_argument(
        "--alpha",
        type=float,
        nargs="+",
        help="ridge strength(s); several: the best on held-out spots is kept",
    )
    f.add_argument("--json", action="store_true", help="print the fit statistics as JSON")
    f.set_defaults(handler=cmd_fit)

    e = sub.add_parser("evaluate", help="held-out accuracy of raw, reference and in-situ readings")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    _sensor_arguments(e)
    e.add_argument(
        "--contacts",
        type=_positive_int,
        default=80,
        help="held-out contacts per finger (default %(default)s)",
    )
    e.add_argument(
        "--fingers", nargs="+", choices=FINGERS, default=list(FINGERS), help="fingertips"
    )
    e.add_argument("--check", action="store_true", help="exit with code 1 when a target is missed")
    e.set_defaults(handler=cmd_evaluate)


def cmd_collect(args: argparse.Namespace) -> int:
    """``calibrate collect``."""
    from qpfinger.resources import output_dir
    from qpfinger.simulation.calibration_rig import RigSettings, replay
    from qpfinger.simulation.sensor_calibration import rig_recording

    out = output_dir(args.out, "calibration data folder")
    sensor = _sensor_settings(args)
    for name in ("joint_friction", "torque_offset"):
        v = getattr(args, name)
        if not abs(v) <= 0.1:
            raise ConfigError(f"--{name.replace('_', '-')} must be within +-0.1 N m, got {v}")
    if args.joint_friction < 0:
        raise ConfigError(f"--joint-friction must be >= 0, got {args.joint_friction}")
    rig = RigSettings(
        joint_friction=args.joint_friction, torque_offset=args.torque_offset, seed=args.rig_seed
    )
    t0 = time.perf_counter()
    rec = rig_recording(args.finger, rig)
    data = replay(rec, sensor)  # type: ignore[arg-type]
    data.save(out)
    print(
        f"wrote {out}: {data.n_samples} samples of {args.finger} at "
        f"{rec.metadata.get('spots')} spots ({time.perf_counter() - t0:.1f} s)"
    )  # a result: stdout, as fit's
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    """``calibrate fit``."""
    from qpfinger.calibration import CalibrationDataset, FitSettings, fit_calibration
    from qpfinger.resources import output_file

    out = output_file(args.out, "calibration file")
    if not 1 <= args.degree <= 3:
        raise ConfigError(f"--degree must be 1, 2 or 3, got {args.degree}")
    fit = FitSettings(degree=args.degree)
    if args.alpha:
        if min(args.alpha) <= 0:
            raise ConfigError(f"--alpha must be > 0, got {args.alpha}")
        fit = replace(fit, alphas=tuple(args.alpha))
    data = CalibrationDataset.load(args.data)
    source = "in_situ" if args.in_situ else "reference"
    t0 = time.perf_counter()
    cal = fit_calibration(data, source, fit=fit)
    cal.save(out)
    stats = cal.fit["stats"]
    if args.json:
        print(json.dumps({"file": str(out), "source": source, **cal.fit}, indent=1))
    else:
        train = stats["training"]
        print(
            f"wrote {out}: {source} calibration of {data.finger}, {stats['samples']} samples "
            f"at {stats['spots']} spots, alpha {cal.fit['alpha']:g}, training errors: "
            f"direction {train['direction_deg_median']:.2f} deg (median), magnitude "
            f"{100 * train['magnitude_rel_median']:.1f} % ({time.perf_counter() - t0:.1f} s)"
        )
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``calibrate evaluate``."""
    from qpfinger.experiments.calibration_evaluation import (
        CalibrationEvaluationSettings,
        check_targets,
        evaluate,
        format_table,
    )

    cfg = CalibrationEvaluationSettings(
        fingers=tuple(args.fingers),
        contacts_per_finger=args.contacts,
        sensor=_sensor_settings(args),  # type: ignore[arg-type]
    )
    summary, results = evaluate(cfg)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(format_table(results))
    misses = check_targets(summary)
    if misses:
        print("targets missed: " + "; ".join(misses), file=sys.stderr)
        return 1 if args.check else 0
    return 0
