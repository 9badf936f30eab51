"""Accuracy of the simulated uSkin + contact estimator against MuJoCo's ground truth.

Method (:func:`collect_samples`): each trial builds a :class:`qpfinger.simulation.World` with
one fixed object per fingertip. For every finger a point of its taxelised surface is drawn
(uniformly by area inside the convex hull of the taxels in the surface chart (phi, s), see
:mod:`qpfinger.tactile.taxel_layout`), and an object is placed tangent to the fingertip
there, 0.3 mm deep: a sphere, a cylinder crossing the fingertip axis at 50-130 deg, or the flat
face of a box (a 4 mm wide bar where the surface is curved in one direction only, so that the
contact is a patch around the point and not the whole line of the cylinder). The hand is held
at its configuration q0 by a soft joint PD and pushes with tau = g(q0) + J_v(q0)^T F_des
(pinocchio model of :class:`qpfinger.hand.HandModel`), F_des with a normal part of 0.2-2 N and
a tangential part up to half of it (friction 0.8: the contact sticks). After ``settle_s`` the
sensors run at their rate and latency during ``window_s``; the latest delivered frame is
compared with the ground truth at the frame's timestamp:

* location: the centre of pressure of the MuJoCo contacts (weighted by their normal force),
  projected onto the fingertip capsule, versus the estimated c (both in {E});
* normal: the normal-force weighted mean contact normal versus the estimated normal_W;
* force direction: the sum of the contact forces versus the estimated force_W.

Samples are kept only when the finger touches its own object and nothing else, the normal
force is in [0.2, 2] N, the contact sticks (slip below 1 mm/s, above MuJoCo's soft-contact
creep) and the centre of pressure is on the taxelised surface.

Location and normal errors are those of the DEFAULT (uncalibrated) sensor read in raw counts,
the paper's situation. The force direction is reported for a calibrated sensor (unit gains,
:attr:`TactileSensorSettings.calibrated`) and for the default uncalibrated one in raw counts.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError
from qpfinger.geometry import angle_between, matrix_to_rpy
from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.taxel_region import TaxelRegion
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import FINGERS, ContactEstimate, ContactPoint, FloatArray

SHAPES = ("box", "cylinder", "sphere")

TARGETS = {
    "location_median_mm": 1.5,
    "location_p95_mm": 3.0,
    "normal_median_deg": 5.0,
    "force_direction_calibrated_median_deg": 5.0,
}
"""The accuracy targets of the tactile pipeline (issue 3)."""


@dataclass(frozen=True)
class EvaluationSettings:
    """What :func:`evaluate` does.

    Attributes:
        n_contacts: number of accepted contacts to collect [-].
        fingers: fingers to use (one object per finger and trial).
        shapes: object shapes, drawn in turn.
        normal_force: range of the requested normal force [N].
        max_tangential_ratio: largest requested |f_t| / f_n [-] (below the friction 0.8).
        friction: the objects' friction coefficient [-].
        depth: initial depth of the object in the fingertip skin [m].
        settle_s: time to settle before the sensors run [s].
        window_s: time the sensors run before the frame is taken [s].
        joint_perturbation: q0 = mid-range + U(-a, a) per joint [rad].
        kp, kd: joint PD that holds q0 [N m/rad], [N m s/rad].
        sensor: settings of the uncalibrated sensor (the calibrated one is the same with
            ``calibrated=True``); seeds are derived per trial and finger from ``seed``.
        seed: seed of the contact draws [-].
        max_trials: give up after this many trials [-].
    """

    n_contacts: int = 240
    fingers: tuple[str, ...] = FINGERS
    shapes: tuple[str, ...] = SHAPES
    normal_force: tuple[float, float] = (0.2, 2.0)
    max_tangential_ratio: float = 0.5
    friction: float = 0.8
    depth: float = 0.0003
    settle_s: float = 0.15
    window_s: float = 0.03
    joint_perturbation: float = 0.25
    kp: float = 1.0
    kd: float = 0.02
    sensor: TactileSensorSettings = field(default_factory=TactileSensorSettings)
    seed: int = 0
    max_trials: int = 400


@dataclass(frozen=True)
class ContactSample:
    """One accepted contact: ground truth and the estimates.

    Attributes:
        finger, shape: where and with what.
        position_E: ground-truth centre of pressure on the skin, in {E} [m].
        normal_W: ground-truth contact normal in {W}.
        force_W: ground-truth total force of the fingertip on the object in {W} [N].
        raw: estimate from the uncalibrated sensor in raw counts (the paper's pseudo-force).
        gain_calibrated: the same frame with the sensor's true gain matrices (Newtons).
        calibrated: estimate from a calibrated sensor (unit gains; Newtons).
    """

    finger: str
    shape: str
    position_E: FloatArray
    normal_W: FloatArray
    force_W: FloatArray
    raw: ContactEstimate
    gain_calibrated: ContactEstimate
    calibrated: ContactEstimate


def _angle_deg(a: FloatArray, b: FloatArray) -> float:
    """Angle between two vectors [deg] (:func:`qpfinger.geometry.angle_between`); a zero
    vector counts as the worst error, 180 deg."""
    angle = angle_between(a, b)
    return 180.0 if math.isnan(angle) else math.degrees(angle)


def _place(
    shape: str,
    p: FloatArray,
    n: FloatArray,
    t1: FloatArray,
    t2: FloatArray,
    polar_deg: float,
    depth: float,
    rng: np.random.Generator,
) -> tuple[tuple[float, ...], FloatArray, FloatArray]:
    """Size, centre and rotation (columns = the object's axes) of an object tangent at p."""
    if shape == "sphere":
        rho = rng.uniform(0.006, 0.02)
        return (rho,), p + (rho - depth) * n, np.eye(3)
    if shape == "cylinder":
        rho = rng.uniform(0.005, 0.012)
        beta = math.radians(rng.uniform(50.0, 130.0))
        a = math.cos(beta) * t1 + math.sin(beta) * t2
        return (rho, 0.015), p + (rho - depth) * n, np.column_stack([n, np.cross(a, n), a])
    # box: x along the normal (face -x touches), y along the meridian, z around
    half_meridian = 0.02 if polar_deg < 70.0 else 0.002
    hs = (0.01, half_meridian, 0.015)
    return hs, p + (hs[0] - depth) * n, np.column_stack([n, t1, t2])


def _ground_truth(cs: list[ContactPoint]) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    fn = np.array([max(float(c.force @ c.normal), 0.0) for c in cs])
    total = float(fn.sum())
    F = np.sum([c.force for c in cs], axis=0)
    if total <= 0.0:
        return cs[0].position, cs[0].normal, F, 0.0
    cop = np.sum([w * c.position for w, c in zip(fn, cs, strict=True)], axis=0) / total
    nrm = np.sum([w * c.normal for w, c in zip(fn, cs, strict=True)], axis=0)
    nrm = nrm / np.linalg.norm(nrm)
    return cop, nrm, F, float(F @ nrm)


def collect_samples(
    settings: EvaluationSettings | None = None,
) -> tuple[list[ContactSample], dict[str, int]]:
    """Run the trials; return the accepted samples and the count of rejections by reason."""
    from qpfinger.hand import HandDescription, HandModel
    from qpfinger.simulation.world import ObjectSpec, World

    cfg = settings or EvaluationSettings()
    desc = HandDescription.load()
    hand = HandModel(desc)
    layouts = {f: TaxelLayout.load(f, description=desc) for f in cfg.fingers}
    regions = {f: TaxelRegion(layouts[f]) for f in cfg.fingers}
    rng = np.random.default_rng(cfg.seed)
    dt = 0.001
    n_settle = round(cfg.settle_s / dt)
    n_window = round(cfg.window_s / dt)
    samples: list[ContactSample] = []
    rejected: dict[str, int] = {}
    probe = World(desc)
    shape_i = 0

    def reject(reason: str) -> None:
        rejected[reason] = rejected.get(reason, 0) + 1

    for trial in range(cfg.max_trials):
        if len(samples) >= cfg.n_contacts:
            break
        q0 = np.clip(
            hand.neutral() + rng.uniform(-cfg.joint_perturbation, cfg.joint_perturbation, 16),
            hand.q_min,
            hand.q_max,
        )
        probe.reset(q0)
        hand.update(q0, np.zeros(16))
        tau_ff = hand.gravity_torques()
        objects = []
        shapes: dict[str, str] = {}
        for f in cfg.fingers:
            region = regions[f]
            phi, s = region.draw(rng)
            pE, nE = region.surface.from_chart(np.array([phi]), np.array([s]))
            pE, nE = pE[0], nE[0]
            t1 = np.array([0.0, 0.0, 1.0]) - nE[2] * nE
            t1 = (
                t1 / np.linalg.norm(t1)
                if np.linalg.norm(t1) > 1e-6
                else layouts[f].rotations[-1][:, 1]
            )
            t2 = np.cross(nE, t1)
            p_tip, R_WE = probe.tip_pose(f)
            shape = cfg.shapes[shape_i % len(cfg.shapes)]
            shape_i += 1
            shapes[f] = shape
            size, centre, R_obj = _place(
                shape,
                p_tip + R_WE @ pE,
                R_WE @ nE,
                R_WE @ t1,
                R_WE @ t2,
                math.degrees(s / region.surface.radius),
                cfg.depth,
                rng,
            )
            rpy = matrix_to_rpy(R_obj)
            objects.append(
                ObjectSpec(
                    name=f"obj_{f}",
                    shape=shape,
                    size=size,
                    position=(float(centre[0]), float(centre[1]), float(centre[2])),
                    rpy=(float(rpy[0]), float(rpy[1]), float(rpy[2])),
                    friction=cfg.friction,
                    fixed=True,
                )
            )
            fn = rng.uniform(*cfg.normal_force)
            ang = rng.uniform(0.0, 2.0 * math.pi)
            tdir = math.cos(ang) * t1 + math.sin(ang) * t2
            F_des_E = fn * nE + rng.uniform(0.0, cfg.max_tangential_ratio) * fn * tdir
            kin = hand.finger_kinematics(f, pE)
            tau_ff[desc.finger_slice(f)] += kin.J_v.T @ (R_WE @ F_des_E)
        world = World(desc, objects=objects)
        world.reset(q0)
        sensors = {}
        for i, f in enumerate(cfg.fingers):
            seed = cfg.seed * 100_003 + trial * 17 + i
            sensors[f] = (
                XelaSensor(layouts[f], replace(cfg.sensor, seed=seed)),
                XelaSensor(layouts[f], replace(cfg.sensor, seed=seed, calibrated=True)),
            )
        history: dict[float, dict[str, tuple[list[ContactPoint], FloatArray, FloatArray]]] = {}
        for k in range(n_settle + n_window):
            js = world.joint_state()
            world.step(tau_ff + cfg.kp * (q0 - js.q) - cfg.kd * js.v)
            if k < n_settle:
                continue
            t = world.time
            snap = {}
            for f in cfg.fingers:
                cs = world.contacts(f)
                p_tip, R_WE = world.tip_pose(f)
                snap[f] = (cs, p_tip, R_WE)
                for sensor in sensors[f]:
                    sensor.update(t, cs, p_tip, R_WE)
            history[t] = snap
        if world.warnings():
            reject("MuJoCo warning")
            continue
        for f in cfg.fingers:
            raw_sensor, cal_sensor = sensors[f]
            frame, frame_cal = raw_sensor.latest, cal_sensor.latest
            if frame is None or frame_cal is None or frame.timestamp not in history:
                reject("no frame")
                continue
            cs, p_tip, R_WE = history[frame.timestamp][f]
            if not cs:
                reject("no contact")
                continue
            if any(c.other != f"obj_{f}" for c in cs):
                reject("touches another object")
                continue
            if max(c.slip_speed for c in cs) > 1e-3:
                reject("slipping")
                continue
            cop_W, n_W, F_W, f_n = _ground_truth(cs)
            if not (cfg.normal_force[0] <= f_n <= cfg.normal_force[1]):
                reject("normal force out of range")
                continue
            region = regions[f]
            cop_E, _ = region.surface.closest_point(R_WE.T @ (cop_W - p_tip))
            if not region.contains_point(cop_E):
                reject("off the taxelised surface")
                continue
            est = ContactEstimator(layouts[f], full_scale=raw_sensor.settings.full_scale)
            est_g = ContactEstimator.from_sensor(raw_sensor)
            est_c = ContactEstimator.from_sensor(cal_sensor)
            samples.append(
                ContactSample(
                    finger=f,
                    shape=shapes[f],
                    position_E=cop_E,
                    normal_W=n_W,
                    force_W=F_W,
                    raw=est.estimate(frame, R_WE),
                    gain_calibrated=est_g.estimate(frame, R_WE),
                    calibrated=est_c.estimate(frame_cal, R_WE),
                )
            )
    return samples[: cfg.n_contacts], rejected


def _stats(x: list[float]) -> dict[str, float]:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return {"median": float("nan"), "p95": float("nan")}
    return {"median": round(float(np.median(a)), 3), "p95": round(float(np.percentile(a, 95)), 3)}


def _errors(samples: list[ContactSample], which: str) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"location": [], "normal": [], "force": [], "invalid": []}
    for s in samples:
        e: ContactEstimate = getattr(s, which)
        if not e.valid:
            out["invalid"].append(1.0)
            # an invalid estimate counts as a miss, not as a skipped sample
            out["location"].append(float(np.linalg.norm(e.position_E - s.position_E) * 1e3))
            out["normal"].append(180.0)
            out["force"].append(180.0)
            continue
        out["location"].append(float(np.linalg.norm(e.position_E - s.position_E) * 1e3))
        out["normal"].append(_angle_deg(e.normal_W, s.normal_W))
        out["force"].append(_angle_deg(e.force_W, s.force_W))
    return out


EDGE_SHARE = 0.3
"""A contact whose raw estimate reads more than this share of its signal on the array's
boundary taxels counts as at the array's edge (the normal-force loop's own gate)."""


def location(sample: ContactSample) -> str:
    """``edge`` or ``inside``: where on the array a contact lies (by its raw edge share)."""
    return "edge" if sample.raw.edge_share > EDGE_SHARE else "inside"


def by_shape_location(samples: list[ContactSample]) -> dict[str, dict[str, Any]]:
    """Per shape and location (inside the array, at its edge): contacts, the raw sensor's
    location and normal errors, the calibrated force direction's."""
    out: dict[str, dict[str, Any]] = {}
    for sh in SHAPES:
        for loc in ("inside", "edge"):
            group = [s for s in samples if s.shape == sh and location(s) == loc]
            if not group:
                continue
            raw, cal = _errors(group, "raw"), _errors(group, "calibrated")
            out.setdefault(sh, {})[loc] = {
                "contacts": len(group),
                "location_error_mm": _stats(raw["location"]),
                "normal_error_deg": _stats(raw["normal"]),
                "force_direction_calibrated_deg": _stats(cal["force"]),
            }
    return out


def summarise(samples: list[ContactSample]) -> dict[str, Any]:
    """The accuracy JSON of the issue (errors of the raw, uncalibrated sensor for location and
    normal; force direction for the calibrated and the uncalibrated sensor), and the same per
    shape and location (``by_shape_location``)."""
    raw = _errors(samples, "raw")
    cal = _errors(samples, "calibrated")
    return {
        "contacts": len(samples),
        "location_error_mm": _stats(raw["location"]),
        "normal_error_deg": _stats(raw["normal"]),
        "force_direction_error_deg": {
            "calibrated": {"median": _stats(cal["force"])["median"]},
            "uncalibrated": {"median": _stats(raw["force"])["median"]},
        },
        "by_shape_location": by_shape_location(samples),
    }


def evaluate(settings: EvaluationSettings | None = None) -> dict[str, Any]:
    """Collect contacts in MuJoCo and return the accuracy summary (see :func:`summarise`)."""
    samples, _ = collect_samples(settings)
    return summarise(samples)


def check_targets(result: dict[str, Any]) -> list[str]:
    """The targets that ``result`` misses (empty when all are met)."""
    misses = []
    checks = [
        ("location_median_mm", result["location_error_mm"]["median"]),
        ("location_p95_mm", result["location_error_mm"]["p95"]),
        ("normal_median_deg", result["normal_error_deg"]["median"]),
        (
            "force_direction_calibrated_median_deg",
            result["force_direction_error_deg"]["calibrated"]["median"],
        ),
    ]
    for name, value in checks:
        if not (value <= TARGETS[name]):
            misses.append(f"{name} = {value} > {TARGETS[name]}")
    if result["contacts"] < 200:
        misses.append(f"contacts = {result['contacts']} < 200")
    return misses


def format_table(samples: list[ContactSample], rejected: dict[str, int]) -> str:
    """A human-readable table: overall and per shape and finger, for the three estimates."""
    lines = [
        f"tactile accuracy against MuJoCo ground truth: {len(samples)} contacts",
        "",
        f"{'subset':<18}{'n':>5}{'loc med':>9}{'loc p95':>9}{'nrm med':>9}{'nrm p95':>9}"
        f"{'f raw':>8}{'f gain':>8}{'f cal':>8}",
        f"{'':<18}{'':>5}{'[mm]':>9}{'[mm]':>9}{'[deg]':>9}{'[deg]':>9}"
        f"{'[deg]':>8}{'[deg]':>8}{'[deg]':>8}",
    ]
    groups: list[tuple[str, list[ContactSample]]] = [("all", samples)]
    groups += [(f"shape {sh}", [s for s in samples if s.shape == sh]) for sh in SHAPES]
    groups += [
        (f"{sh} {loc}", [s for s in samples if s.shape == sh and location(s) == loc])
        for sh in SHAPES
        for loc in ("inside", "edge")
    ]
    groups += [(f"finger {f}", [s for s in samples if s.finger == f]) for f in FINGERS]
    for name, group in groups:
        if not group:
            continue
        raw = _errors(group, "raw")
        gain = _errors(group, "gain_calibrated")
        cal = _errors(group, "calibrated")
        lines.append(
            f"{name:<18}{len(group):>5}{np.median(raw['location']):>9.2f}"
            f"{np.percentile(raw['location'], 95):>9.2f}{np.median(raw['normal']):>9.2f}"
            f"{np.percentile(raw['normal'], 95):>9.2f}{np.median(raw['force']):>8.2f}"
            f"{np.median(gain['force']):>8.2f}{np.median(cal['force']):>8.2f}"
        )
    invalid = sum(1 for s in samples if not s.raw.valid)
    lines += [
        "",
        "loc, nrm: uncalibrated sensor in raw counts; f: force direction error (median) "
        "with raw counts, with the sensor's true gains, and with a calibrated sensor.",
        f"invalid estimates: {invalid}; rejected draws: "
        + (", ".join(f"{k} {v}" for k, v in sorted(rejected.items())) or "none"),
    ]
    return "\n".join(lines)


def add_evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``qpfinger tactile evaluate`` (shared by the CLI and :func:`main_evaluate`)."""
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument(
        "--contacts",
        type=int,
        default=EvaluationSettings.n_contacts,
        help="number of contacts (default %(default)s)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default %(default)s)")
    parser.add_argument(
        "--check", action="store_true", help="exit with code 1 when an accuracy target is missed"
    )


def run_evaluate(args: argparse.Namespace) -> int:
    """Handler of ``qpfinger tactile evaluate`` for parsed ``args`` (see :func:`main_evaluate`)."""
    if args.contacts < 1:
        raise ConfigError(f"--contacts must be >= 1, got {args.contacts}")
    samples, rejected = collect_samples(
        EvaluationSettings(n_contacts=args.contacts, seed=args.seed)
    )
    result = summarise(samples)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(format_table(samples, rejected))
    misses = check_targets(result)
    if misses:
        print("targets missed: " + "; ".join(misses), file=sys.stderr)
        return 1 if args.check else 0
    return 0


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add ``tactile evaluate`` to the ``qpfinger`` subcommands (``handler`` default set)."""
    tactile = sub.add_parser("tactile", help="tactile sensor tools")
    tsub = tactile.add_subparsers(dest="tactile_command", required=True, metavar="COMMAND")
    p = tsub.add_parser(
        "evaluate", help="accuracy of the tactile contact estimation against MuJoCo"
    )
    add_evaluate_arguments(p)
    p.set_defaults(handler=run_evaluate)


def main_evaluate(argv: list[str] | None = None) -> int:
    """``qpfinger tactile evaluate [--json] [--contacts N] [--seed S] [--check]``.

    Prints the table (or the JSON with ``--json``). With ``--check`` the exit code is 1 when a
    target is missed.

    Raises:
        ConfigError: ``--contacts`` < 1.
    """
    parser = argparse.ArgumentParser(
        prog="qpfinger tactile evaluate",
        description="Accuracy of the tactile contact estimation against MuJoCo ground truth.",
    )
    add_evaluate_arguments(parser)
    return run_evaluate(parser.parse_args(argv))
