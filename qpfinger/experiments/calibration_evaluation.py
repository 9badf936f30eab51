"""How well a calibration reads forces in Newtons: held-out contacts in MuJoCo.

Per finger, one simulated uSkin (``seed``) goes through a lab's day: the calibration session
on the rig (:func:`qpfinger.simulation.calibration_rig.record_presses`: a 6 mm sphere on a
Nano17, a grid of spots, staircases of 0.05-3 N, loading and unloading), from which a
reference and an in-situ calibration are fitted; then, ``gap_s`` later (the sensor's
temperature and drift running on), the held-out contacts
(:func:`~qpfinger.simulation.calibration_rig.record_heldout`): a box face, cylinders across the
fingertip and 12-25 mm spheres (objects not in the calibration set), random spots (not the
grid), random directions inside the cone and continuous magnitudes of 0.1-2.8 N (never a
staircase level), half of them on an unloading branch. The sensor is tared before each
contact, as the rig does.

Each held-out frame is read three ways: ``raw`` (counts divided by the nominal normal gain,
the paper's pseudo-force in nominal Newtons), ``reference`` and ``in_situ``, and compared with
MuJoCo's total contact force: the angle between the two forces [deg], the relative and the
absolute error of the magnitude. An invalid estimate counts as a miss (180 deg, 100 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from qpfinger.calibration import TactileCalibration, fit_calibration
from qpfinger.exceptions import ConfigError, UnknownNameError
from qpfinger.hand.hand_model import HandModel
from qpfinger.simulation.calibration_rig import (
    HeldoutSettings,
    RigSettings,
    record_heldout,
    replay,
    replay_frames,
)
from qpfinger.simulation.sensor_calibration import rig_recording
from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import FINGERS, FloatArray, TactileFrame

READINGS = ("raw", "reference", "in_situ")
"""The three readings of the evaluation, in the JSON's order."""

TARGETS: dict[str, float] = {
    "reference.direction_error_deg.median": 2.0,
    "reference.direction_error_deg.p95": 5.0,
    "reference.magnitude_rel_error.median": 0.05,
    "in_situ.direction_error_deg.median": 3.0,
    "in_situ.magnitude_rel_error.median": 0.10,
}
"""The targets of the calibration (issue 15); below 0.6 N the magnitude target is 0.03 N
absolute (reported in the table, :func:`format_table`)."""


@dataclass(frozen=True)
class CalibrationEvaluationSettings:
    """What :func:`evaluate` does.

    Attributes:
        fingers: the fingertips evaluated.
        contacts_per_finger: held-out contacts per finger [-].
        sensor: the uncalibrated sensor (its ``seed`` is the sensor evaluated).
        rig: the calibration protocol.
        heldout: the held-out protocol (``n_contacts`` is set from ``contacts_per_finger``).
        gap_s: time from the end of the calibration session to the held-out contacts [s].
    """

    fingers: tuple[str, ...] = FINGERS
    contacts_per_finger: int = 80
    sensor: TactileSensorSettings = field(default_factory=TactileSensorSettings)
    rig: RigSettings = field(default_factory=RigSettings)
    heldout: HeldoutSettings = field(default_factory=HeldoutSettings)
    gap_s: float = 60.0

    def __post_init__(self) -> None:
        for f in self.fingers:
            if f not in FINGERS:
                raise UnknownNameError("finger", f, FINGERS)
        if not self.fingers:
            raise ConfigError("the evaluation needs at least one finger")
        if self.contacts_per_finger < 1:
            raise ConfigError(f"contacts per finger must be >= 1, got {self.contacts_per_finger}")
        if not (self.gap_s >= 0 and math.isfinite(self.gap_s)):
            raise ConfigError(f"gap_s must be >= 0 [s], got {self.gap_s}")


@dataclass
class FingerEvaluation:
    """The held-out forces of one finger and the three readings of them.

    Attributes:
        finger: the fingertip.
        truth: (m, 3) MuJoCo's contact forces in {W} [N].
        readings: per reading name, (m, 3) forces in {W} [N] (zeros where invalid).
        valid: per reading name, (m,) validity of the estimates.
        calibrations: the fitted reference and in-situ calibrations.
    """

    finger: str
    truth: FloatArray
    readings: dict[str, FloatArray]
    valid: dict[str, np.ndarray]
    calibrations: dict[str, TactileCalibration]


def evaluate_finger(
    finger: str, settings: CalibrationEvaluationSettings, hand: HandModel | None = None
) -> FingerEvaluation:
    """Calibrate one finger's sensor on the rig and read its held-out contacts."""
    hand = hand or HandModel()
    layout = TaxelLayout.load(finger, description=hand.description)
    sensor = XelaSensor(layout, settings.sensor)
    rec = rig_recording(finger, settings.rig, hand)
    data = replay(rec, sensor)
    cals = {src: fit_calibration(data, src, layout, hand) for src in ("reference", "in_situ")}
    ho_cfg = replace(settings.heldout, n_contacts=settings.contacts_per_finger)
    ho = record_heldout(finger, ho_cfg, hand)
    frames = replay_frames(ho, sensor, time_offset=float(rec.t[-1]) + settings.gap_s)
    full_scale = sensor.settings.full_scale
    estimators = {
        "raw": ContactEstimator(layout, settings.sensor.gain_normal, full_scale=full_scale),
        **{src: cal.estimator(layout, full_scale) for src, cal in cals.items()},
    }
    R = ho.R_WE[ho.sample_state]
    t = ho.t[ho.sample_state]
    readings: dict[str, FloatArray] = {}
    valid: dict[str, np.ndarray] = {}
    for name, est in estimators.items():
        forces = np.zeros((ho.n_samples, 3))
        ok = np.zeros(ho.n_samples, dtype=bool)
        for j in range(ho.n_samples):
            frame = TactileFrame(float(t[j]), finger, frames.counts[j])
            e = est.estimate(frame, R[j])
            ok[j] = e.valid
            forces[j] = e.force_W
        readings[name], valid[name] = forces, ok
    return FingerEvaluation(finger, ho.true_force_W.copy(), readings, valid, cals)


def force_errors(
    estimate: FloatArray, truth: FloatArray, valid: np.ndarray
) -> dict[str, FloatArray]:
    """Per contact: direction error [deg], relative and absolute magnitude errors [-], [N];
    an invalid estimate is a miss (180 deg, 100 %, the true magnitude)."""
    m_true = np.linalg.norm(truth, axis=1)
    m_est = np.linalg.norm(estimate, axis=1)
    cross = np.linalg.norm(np.cross(estimate, truth), axis=1)
    ang = np.degrees(np.arctan2(cross, np.einsum("ij,ij->i", estimate, truth)))
    ang = np.where(valid & (m_est > 0), ang, 180.0)
    abs_err = np.where(valid, np.abs(m_est - m_true), m_true)
    return {
        "direction_deg": ang,
        "magnitude_rel": abs_err / np.maximum(m_true, 1e-12),
        "magnitude_abs_n": abs_err,
        "magnitude_true_n": m_true,
    }


def _stats(x: FloatArray, digits: int) -> dict[str, float]:
    return {
        "median": round(float(np.median(x)), digits),
        "p95": round(float(np.percentile(x, 95)), digits),
    }


def summarise(results: list[FingerEvaluation]) -> dict[str, Any]:
    """The evaluation JSON: ``contacts``, and per reading ``direction_error_deg``,
    ``magnitude_rel_error``, ``magnitude_abs_error_n`` (each ``median`` and ``p95``)."""
    out: dict[str, Any] = {"contacts": int(sum(len(r.truth) for r in results))}
    for name in READINGS:
        errs = [force_errors(r.readings[name], r.truth, r.valid[name]) for r in results]
        cat = {k: np.concatenate([e[k] for e in errs]) for k in errs[0]}
        out[name] = {
            "direction_error_deg": _stats(cat["direction_deg"], 2),
            "magnitude_rel_error": _stats(cat["magnitude_rel"], 4),
            "magnitude_abs_error_n": _stats(cat["magnitude_abs_n"], 4),
        }
    return out


def evaluate(
    settings: CalibrationEvaluationSettings | None = None, hand: HandModel | None = None
) -> tuple[dict[str, Any], list[FingerEvaluation]]:
    """Run the evaluation on every finger; return the JSON summary and the per-finger data."""
    cfg = settings or CalibrationEvaluationSettings()
    hand = hand or HandModel()
    results = [evaluate_finger(f, cfg, hand) for f in cfg.fingers]
    return summarise(results), results


def check_targets(summary: dict[str, Any]) -> list[str]:
    """The targets the summary misses (empty when all are met)."""
    misses = []
    for key, bound in TARGETS.items():
        reading, metric, stat = key.split(".")
        value = summary[reading][metric][stat]
        if not value <= bound:
            misses.append(f"{key} = {value} > {bound}")
    return misses


def format_table(results: list[FingerEvaluation]) -> str:
    """A table per reading and finger, with the absolute magnitude error below 0.6 N."""
    lines = [
        f"held-out contacts: {sum(len(r.truth) for r in results)} "
        f"({', '.join(f'{r.finger} {len(r.truth)}' for r in results)})",
        "",
        f"{'reading':<10}{'subset':<8}{'n':>5}{'dir med':>9}{'dir p95':>9}{'|f| med':>9}"
        f"{'|f| p95':>9}{'abs med':>9}{'<0.6N abs':>11}{'invalid':>9}",
        f"{'':<10}{'':<8}{'':>5}{'[deg]':>9}{'[deg]':>9}{'[%]':>9}{'[%]':>9}{'[N]':>9}"
        f"{'[N]':>11}{'':>9}",
    ]
    for name in READINGS:
        groups = [("all", results)] + [(r.finger, [r]) for r in results]
        for label, group in groups:
            errs = [force_errors(r.readings[name], r.truth, r.valid[name]) for r in group]
            e = {k: np.concatenate([x[k] for x in errs]) for k in errs[0]}
            low = e["magnitude_true_n"] < 0.6
            invalid = sum(int((~r.valid[name]).sum()) for r in group)
            low_abs = float(np.median(e["magnitude_abs_n"][low])) if low.any() else math.nan
            ang = e["direction_deg"]
            lines.append(
                f"{name:<10}{label:<8}{len(ang):>5}"
                f"{np.median(ang):>9.2f}{np.percentile(ang, 95):>9.2f}"
                f"{100 * np.median(e['magnitude_rel']):>9.1f}"
                f"{100 * np.percentile(e['magnitude_rel'], 95):>9.1f}"
                f"{np.median(e['magnitude_abs_n']):>9.3f}{low_abs:>11.3f}{invalid:>9}"
            )
    lines += [
        "",
        "raw: counts / nominal normal gain; reference: fitted to the rig's Nano17; in_situ: "
        "fitted to forces from the joint torques. Targets: reference direction median <= 2 "
        "deg, p95 <= 5 deg, magnitude median <= 5 % (<= 0.03 N below 0.6 N); in_situ "
        "direction median <= 3 deg, magnitude median <= 10 %.",
    ]
    return "\n".join(lines)
