"""``qpfinger hardware run / probe / selftest``: the real hand, and the hardware path proven
against the simulated devices."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError, InputError
from qpfinger.types import FINGERS, TactileFrame

_TARGET_KEYS = ("frame", "angle", "axis", "normal_force")


def _target(text: str) -> Any:
    """``frame=normal,angle=0.3,axis=tip_y,normal_force=0.5`` -> TargetSpec."""
    from qpfinger.loop import TargetSpec

    kw: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep or key not in _TARGET_KEYS:
            raise ConfigError(
                f"--target takes KEY=VALUE pairs separated by commas; valid keys: "
                f"{', '.join(_TARGET_KEYS)}; got {part!r}"
            )
        try:
            kw[key] = float(value) if key in ("angle", "normal_force") else value
        except ValueError:
            raise ConfigError(f"--target {key} must be a number, got {value!r}") from None
    try:
        return TargetSpec(**kw)
    except (InputError, ValueError, TypeError) as exc:
        raise ConfigError(f"--target: {exc}") from None


def _floats(text: str, n: int, what: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise ConfigError(f"{what} must be {n} numbers separated by commas, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ConfigError(f"{what} must be {n} finite numbers separated by commas, got {text!r}")
    return v


def _session(args: argparse.Namespace) -> Any:
    from qpfinger.hardware.allegro_can import AllegroSettings
    from qpfinger.hardware.hand_session import HandSession
    from qpfinger.hardware.xela_mapping import XelaMapping

    mapping = XelaMapping.load(args.mapping) if args.mapping else XelaMapping.load()
    settings = AllegroSettings(torque_to_pwm=args.torque_to_pwm,
                               temperature_limit_c=args.temperature_limit)  # fmt: skip
    return HandSession(args.can_interface, args.can_channel, args.xela_url, mapping, settings)


def _cmd_probe(args: argparse.Namespace) -> int:
    s = _session(args)
    s.open(start_motors=False)
    try:
        d, c = s.driver, s.client
        assert d is not None and c is not None and d.info is not None
        c.start()
        c.wait_for_message(c.last_message + 1, 1.0)
        frames = c.latest()  # a fresh frame; else the one the connection checked
        if not frames and c.first_reading is not None:
            r = c.first_reading
            frames = {f: TactileFrame(r.time, f, cnt) for f, cnt in c.mapping.counts(r.raw).items()}
        out = {
            "hand": {
                "hardware_version": f"{d.info.hardware_version:#06x}",
                "firmware_version": f"{d.info.firmware_version:#06x}",
                "hand": "left" if d.info.left else "right",
                "palm_temperature_c": d.info.temperature_c, "status": f"{d.info.status:#04x}",
                "serial": d.serial,
                "joint_temperatures_c": [None if math.isnan(x) else int(x)
                                         for x in d.temperatures_c],
            },
            "xela": {
                "url": c.url, "version": c.welcome.version if c.welcome else None,
                "model": c.model,
                "fingertips": {f: {"max_abs_counts": float(np.abs(fr.counts).max()),
                                   "timestamp": fr.timestamp} for f, fr in frames.items()},
            },
            "unknown_frames": d.counts["unknown_frames"],
        }  # fmt: skip
    finally:
        s.close()
    if args.json:
        print(json.dumps(out))
    else:
        h, x = out["hand"], out["xela"]
        print(f"Allegro {h['hand']} hand, hardware {h['hardware_version']}, firmware "
              f"{h['firmware_version']}, serial {h['serial']}, status {h['status']}")  # fmt: skip
        print(f"  palm {h['palm_temperature_c']} degC, joints {h['joint_temperatures_c']} degC")
        print(f"Xela server {x['url']} version {x['version']}, sensor {x['model']}")
        for f, v in x["fingertips"].items():
            print(f"  {f:<7} max |counts| {v['max_abs_counts']:.0f}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from qpfinger.control.factory import build_controller
    from qpfinger.hand.hand_model import HandModel
    from qpfinger.hardware.hand_session import hand_loop, warm_up

    if args.finger not in FINGERS:
        raise ConfigError(f"unknown finger {args.finger!r}; valid: {', '.join(FINGERS)}")
    target = _target(args.target)
    q_target = _floats(args.q_target, 4, "--q-target") if args.q_target else None
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise ConfigError(f"--duration must be a number of seconds > 0, got {args.duration}")
    hand = HandModel()
    # the kernels compile on a loop of the same kind before the hand is started
    warm_up(hand_loop(hand, args.finger, build_controller(args.formulation), target,
                      hand.neutral(), None, args.calibration))  # fmt: skip
    controller = build_controller(args.formulation)
    session = _session(args)
    session.open(start_motors=True)
    try:
        assert session.first is not None  # kept by the driver for the first tick
        loop = hand_loop(hand, args.finger, controller, target, session.first.q, q_target,
                         args.calibration)  # fmt: skip
        report = session.run(loop, args.duration, dry_run=args.dry_run)
    finally:
        session.close()
    if args.log:
        loop.log().save(args.log)
    out = report.to_json()
    print(json.dumps(out) if args.json else
          f"stopped: {report.stop_reason}; ticks {report.ticks}, held {report.hold_ticks}, "
          f"missed deadlines {report.missed_deadlines}, safe exit {report.safe_exit}")  # fmt: skip
    return 0 if report.safe_exit and not report.stop_reason.startswith("safety") else 1


def _cmd_selftest(args: argparse.Namespace) -> int:
    from qpfinger.experiments.hardware_selftest import (
        SELFTEST_FORMULATIONS,
        SELFTEST_SCENARIOS,
        selftest,
    )
    from qpfinger.scenario.schema import default_suite_path, load_suite

    suite = load_suite(args.suite) if args.suite else load_suite(default_suite_path())
    names = args.scenarios.split(",") if args.scenarios else list(SELFTEST_SCENARIOS)
    scenarios = [suite.get(n) for n in names]
    forms = args.formulations.split(",") if args.formulations else list(SELFTEST_FORMULATIONS)
    duration = args.duration
    if duration is None and args.realtime:
        duration = 10.0
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        raise ConfigError(f"--duration must be a number of seconds > 0, got {duration}")
    out = selftest(scenarios, forms, "realtime" if args.realtime else "lockstep", duration)
    if not args.details:
        for e in out["episodes"]:
            e.pop("details", None)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"hardware selftest ({out['mode']})")
        for e in out["episodes"]:
            fmt = lambda v: "-" if v is None else f"{v:.4f}"  # noqa: E731
            theta = fmt(e["theta_meas_final_rad"])
            print(f"  {e['scenario']:<22} {e['formulation']:<20} theta_meas {theta}"
                  f" (direct {fmt(e['direct_theta_meas_final_rad'])}), max torque diff "
                  f"{fmt(e['max_torque_diff_pwm'])} PWM, missed deadlines {e['missed_deadlines']}, "
                  f"safe exit {e['safe_exit']}")  # fmt: skip
    return 0 if all(e["safe_exit"] for e in out["episodes"]) else 1


def _hand_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can-interface", default="socketcan",
                   help="python-can interface (socketcan, pcan, virtual, ...)")  # fmt: skip
    p.add_argument("--can-channel", default="can0", help="CAN channel (can0, PCAN_USBBUS1, ...)")
    p.add_argument("--xela-url", default="ws://127.0.0.1:5000", help="the Xela server")
    p.add_argument("--mapping", default=None,
                   help="Xela mapping file (default urdf/xela_allegro_mapping.toml)")  # fmt: skip
    p.add_argument("--torque-to-pwm", type=float, default=1200.0,
                   help="PWM counts per N m (1200: the public V4 driver, 12 V hand)")  # fmt: skip
    p.add_argument("--temperature-limit", type=float, default=70.0,
                   help="joint or palm temperature that stops the hand [degC]")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``hardware`` with its ``run``, ``probe`` and ``selftest`` subcommands."""
    hw = sub.add_parser("hardware", help="the real hand: run, probe, selftest")
    hsub = hw.add_subparsers(dest="hardware_command", required=True, metavar="SUBCOMMAND")

    p = hsub.add_parser("run", help="run a controller on the real hand (CAN + Xela)")
    p.add_argument("--formulation", required=True, help="recipe name or file")
    p.add_argument("--finger", required=True, help=f"one of {', '.join(FINGERS)}")
    p.add_argument("--target", default="frame=relative,angle=0.3,axis=tip_y,normal_force=0.5",
                   help="KEY=VALUE,... of frame, angle [rad], axis, normal_force [N]")  # fmt: skip
    p.add_argument(
        "--q-target",
        default=None,
        help="the finger's approach set point, 4 angles [rad] (default: where it is)",
    )
    p.add_argument("--calibration", default=None, help="calibration file of the fingertip")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C)")
    p.add_argument("--dry-run", action="store_true", help="read and estimate, send zero torques")
    p.add_argument("--log", default=None, help="save the controller log (.npz)")
    _hand_args(p)
    p.set_defaults(handler=_cmd_run)

    p = hsub.add_parser("probe", help="print the hand's info, serial, temperatures and a frame")
    _hand_args(p)
    p.set_defaults(handler=_cmd_probe)

    p = hsub.add_parser("selftest", help="the hardware path against the simulated devices")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="wall clock at 333 Hz (default: lockstep beside the direct simulation)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="seconds per episode (default: the scenario's; 10 with --realtime)",
    )
    p.add_argument("--scenarios", default=None, help="comma-separated scenario names")
    p.add_argument("--formulations", default=None, help="comma-separated recipe names")
    p.add_argument("--suite", default=None, help="suite file (default: the default suite)")
    p.add_argument("--details", action="store_true", help="add each episode's run details")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=_cmd_selftest)
