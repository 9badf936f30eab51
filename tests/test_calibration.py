"""Tactile calibration (qpfinger.calibration): the fit on rig data, its held-out accuracy, the
calibration file and its schema check, the data set, and the refusal of degenerate data."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from qpfinger.calibration import (
    CalibrationDataset,
    FitSettings,
    TactileCalibration,
    check_dataset,
    fit_calibration,
)
from qpfinger.exceptions import CalibrationError, DataFileError, UnknownNameError
from qpfinger.hand import HandModel
from qpfinger.simulation.calibration_rig import RigRecording, replay
from qpfinger.simulation.sensor_calibration import rig_recording
from qpfinger.tactile import ContactEstimator, TactileSensorSettings, TaxelLayout
from qpfinger.types import TactileFrame


@pytest.fixture(scope="module")
def layout(hand_model: HandModel) -> TaxelLayout:
    return TaxelLayout.load("index", description=hand_model.description)


@pytest.fixture(scope="module")
def recording(hand_model: HandModel) -> RigRecording:
    return rig_recording("index", hand=hand_model)


@pytest.fixture(scope="module")
def data(recording: RigRecording, layout: TaxelLayout) -> CalibrationDataset:
    return replay(recording, TactileSensorSettings(seed=0), layout)


@pytest.fixture(scope="module")
def calibration(
    data: CalibrationDataset, layout: TaxelLayout, hand_model: HandModel
) -> TactileCalibration:
    return fit_calibration(data, "reference", layout, hand_model)


def _errors(est: ContactEstimator, data: CalibrationDataset) -> tuple[np.ndarray, np.ndarray]:
    """Direction [deg] and relative magnitude errors of an estimator on a data set's samples
    above 0.15 N (forces in {E}: the estimate is taken with R_WE = I)."""
    F = np.array(
        [
            est.estimate(TactileFrame(0.0, data.finger, data.counts[i]), np.eye(3)).force_W
            for i in range(data.n_samples)
        ]
    )
    T = data.force_E
    m = np.linalg.norm(T, axis=1)
    ok = m > 0.15
    ang = np.degrees(
        np.arctan2(np.linalg.norm(np.cross(F, T), axis=1), np.einsum("ij,ij->i", F, T))
    )
    rel = np.abs(np.linalg.norm(F, axis=1) - m) / m
    return ang[ok], rel[ok]


def test_a_fit_on_rig_data_meets_its_bound_on_held_out_spots(
    data: CalibrationDataset, layout: TaxelLayout, hand_model: HandModel
) -> None:
    """Fitted on 30 of the rig's 40 spots, the calibration reads the other 10 (taxels pressed
    where the fit never pressed) within direction median 2.5 deg and p95 7 deg, magnitude
    median 8 % (measured over sensor seeds 0-5: 1.3-2.0 deg, 4.0-5.5 deg, 4-6 %); the raw
    counts (nominal gain) miss the direction bound (5-7.5 deg)."""
    spots = np.unique(data.spot)
    held = np.isin(data.spot, np.random.default_rng(0).choice(spots, 10, replace=False))
    cal = fit_calibration(data.subset(~held), "reference", layout, hand_model)
    ang, rel = _errors(cal.estimator(layout), data.subset(held))
    assert np.median(ang) <= 2.5 and np.percentile(ang, 95) <= 7.0
    assert np.median(rel) <= 0.08
    raw_ang, _ = _errors(ContactEstimator(layout, 1000.0), data.subset(held))
    assert np.median(raw_ang) > 2.5


def test_fit_statistics_and_prior(calibration: TactileCalibration) -> None:
    fit = calibration.fit
    assert fit["stats"]["spots"] == 40 and fit["stats"]["samples"] > 1800
    assert fit["stats"]["taxels_never_active"] == []
    assert fit["stats"]["training"]["direction_deg_median"] < 2.0
    # the linear terms stay near the nominal inverse gains (1/1.5, 1/1.5, 1 N per 1000 counts)
    W = calibration.force_map.weights
    diag = W[:, [0, 1, 2], [1, 2, 3]]
    assert np.all(np.abs(np.median(diag, axis=0) - [1 / 1.5, 1 / 1.5, 1.0]) < 0.2)


def test_calibration_file_round_trip(calibration: TactileCalibration, tmp_path: Path) -> None:
    path = calibration.save(tmp_path / "index.json")
    data = json.loads(path.read_text())
    assert data["format"] == "qpfinger-tactile-calibration" and data["format_version"] == 1
    assert data["model"]["features"][:4] == ["1", "x0", "x1", "x2"]
    back = TactileCalibration.load(path, finger="index", n_taxels=30)
    np.testing.assert_array_equal(back.force_map.weights, calibration.force_map.weights)
    assert back.source == "reference" and back.finger == "index"
    assert back.activity_threshold == calibration.activity_threshold


def _write(tmp_path: Path, data: object, name: str = "cal.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(data))
    return p


def test_calibration_files_of_another_kind_are_refused(
    calibration: TactileCalibration, tmp_path: Path
) -> None:
    good = calibration.to_json()
    with pytest.raises(CalibrationError, match="not a qpfinger tactile calibration"):
        TactileCalibration.load(_write(tmp_path, {**good, "format": "something-else"}))
    with pytest.raises(CalibrationError, match="format version 7"):
        TactileCalibration.load(_write(tmp_path, {**good, "format_version": 7}))
    with pytest.raises(CalibrationError, match="kind 'mlp'"):
        TactileCalibration.load(
            _write(tmp_path, {**good, "model": {**good["model"], "kind": "mlp"}})
        )
    with pytest.raises(CalibrationError, match="for finger 'index', not 'thumb'"):
        TactileCalibration.load(_write(tmp_path, good), finger="thumb")
    with pytest.raises(CalibrationError, match="30 taxels, the index fingertip has 24"):
        TactileCalibration.load(_write(tmp_path, good), finger="index", n_taxels=24)
    short = {**good, "model": {**good["model"], "weights": good["model"]["weights"][:29]}}
    with pytest.raises(CalibrationError, match=r"shape \(29, 3, 10\), expected \(30, 3, 10\)"):
        TactileCalibration.load(_write(tmp_path, short))
    with pytest.raises(CalibrationError, match="features"):
        TactileCalibration.load(_write(tmp_path, {**good, "model": {**good["model"], "degree": 3}}))
    with pytest.raises(DataFileError, match="does not exist"):
        TactileCalibration.load(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(DataFileError, match="JSON"):
        TactileCalibration.load(tmp_path / "broken.json")
    thumb = TaxelLayout.load("thumb")
    with pytest.raises(CalibrationError, match="not 'thumb'"):
        calibration.estimator(thumb)


def test_dataset_round_trip_and_bad_folders(data: CalibrationDataset, tmp_path: Path) -> None:
    data.save(tmp_path / "d")
    back = CalibrationDataset.load(tmp_path / "d")
    assert back.finger == "index" and back.n_samples == data.n_samples
    np.testing.assert_array_equal(back.counts, data.counts)
    np.testing.assert_array_equal(back.branch, data.branch)
    assert back.metadata["sensor"]["seed"] == 0
    with pytest.raises(DataFileError, match="does not exist"):
        CalibrationDataset.load(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataFileError, match="calibrate collect"):
        CalibrationDataset.load(tmp_path / "empty")
    meta = json.loads((tmp_path / "d" / "calibration_data.json").read_text())
    (tmp_path / "d" / "calibration_data.json").write_text(json.dumps({**meta, "format": "x"}))
    with pytest.raises(CalibrationError, match="not a calibration data set"):
        CalibrationDataset.load(tmp_path / "d")
    with pytest.raises(CalibrationError, match="shape"):
        CalibrationDataset(**{**_fields(data), "tau": np.zeros((3, 4))})


def _fields(d: CalibrationDataset) -> dict[str, object]:
    return {k: getattr(d, k) for k in d.__dataclass_fields__}


def test_degenerate_data_sets_are_refused_with_the_reason(
    data: CalibrationDataset, layout: TaxelLayout, hand_model: HandModel
) -> None:
    with pytest.raises(CalibrationError, match=r"usable contacts .* at least 200"):
        fit_calibration(data.subset(np.arange(150)), "reference", layout, hand_model)
    with pytest.raises(CalibrationError, match="contact spots; at least 8"):
        check_dataset(data.subset(data.spot < 6), data.force_E[data.spot < 6])
    # all forces along the contact normal: the shear gains are unknown
    n = data.normal_E
    normal_only = np.einsum("ij,ij->i", data.force_E, n)[:, None] * n
    with pytest.raises(CalibrationError, match=r"within .* deg of the contact normal"):
        check_dataset(data, normal_only)
    # tangential forces along one line of the contact plane only
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    one_line = normal_only + 0.3 * np.linalg.norm(normal_only, axis=1)[:, None] * e1
    with pytest.raises(CalibrationError, match="along one line"):
        check_dataset(data, one_line)
    # one magnitude only
    unit = data.force_E / np.linalg.norm(data.force_E, axis=1)[:, None]
    with pytest.raises(CalibrationError, match="magnitudes span only"):
        check_dataset(data, 0.8 * unit)
    with pytest.raises(CalibrationError, match="labels must have shape"):
        check_dataset(data, data.force_E[:10])
    with pytest.raises(UnknownNameError):
        fit_calibration(data, "oracle", layout, hand_model)
    # and the data set itself passes
    assert check_dataset(data, data.force_E).sum() > 1800


def test_several_alphas_are_chosen_on_held_out_spots(
    data: CalibrationDataset, layout: TaxelLayout, hand_model: HandModel
) -> None:
    fit = replace(FitSettings(), alphas=(0.3, 1000.0), robust=False)
    cal = fit_calibration(data, "reference", layout, hand_model, fit)
    assert set(cal.fit["stats"]["validation"]) == {"0.3", "1000"}
    assert cal.fit["alpha"] == 0.3  # a strong ridge (the nominal gains) is worse


def test_the_in_situ_calibration_reads_held_out_contacts() -> None:
    """The in-situ calibration (fitted from the hand's own torques, no reference sensor) on
    40 held-out contacts of the index (objects, spots and magnitudes not in the calibration
    set, 60 s of drift later): measured 1.05 deg median and 5.6 deg p95 direction error, 4.2 %
    median magnitude error (the raw pseudo-force: 7.1 deg, 10.4 %). Bounds: the project's
    targets for the median (3 deg, 10 %), 8 deg for the p95, and at most half the raw
    reading's median direction error."""
    from qpfinger.experiments.calibration_evaluation import (
        TARGETS,
        CalibrationEvaluationSettings,
        evaluate,
    )

    summary, _ = evaluate(CalibrationEvaluationSettings(fingers=("index",), contacts_per_finger=40))
    situ, raw = summary["in_situ"], summary["raw"]
    assert situ["direction_error_deg"]["median"] <= TARGETS["in_situ.direction_error_deg.median"]
    assert situ["magnitude_rel_error"]["median"] <= TARGETS["in_situ.magnitude_rel_error.median"]
    assert situ["direction_error_deg"]["p95"] <= 8.0
    assert situ["direction_error_deg"]["median"] <= 0.5 * raw["direction_error_deg"]["median"]
