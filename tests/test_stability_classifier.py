"""StabilityClassifier and its model file: numpy equals scikit-learn, bad models, bad frames."""

from __future__ import annotations

import itertools
import json
import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from qpfinger.exceptions import DataFileError, InputError, UnknownNameError
from qpfinger.stability import (
    FEATURE_SCHEMA,
    FeatureExtractor,
    FeatureSettings,
    StabilityClassifier,
    StabilityModel,
)
from qpfinger.stability.classifier import (
    DEFAULT_MODEL_PATH,
    REASON_GAP,
    REASON_NAN,
    REASON_NO_FRAME,
    REASON_ORDER,
    REASON_SHORT,
    REASON_STALE,
)
from qpfinger.stability.training import TrainSettings, fit_pipeline, model_from_pipeline
from qpfinger.tactile import TaxelLayout
from qpfinger.types import TactileFrame

PERIOD = 1.0 / 150.0
LATENCY = 0.005


@pytest.fixture(scope="module")
def layout() -> TaxelLayout:
    return TaxelLayout.load("index")


def _frames(layout: TaxelLayout, n: int, seed: int = 0, t0: float = 0.0) -> list[TactileFrame]:
    """A press that loads, shears and moves a little: frames of varied features."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        k = 12 + (i // 7) % 3
        p = layout.positions[k] + rng.normal(0, 0.0005, 3)
        f = layout.normals[k] * rng.uniform(0.2, 2.0) + rng.normal(0, 0.3, 3)
        d = np.linalg.norm(layout.positions - p, axis=1)
        share = np.exp(-(d**2) / (2 * 0.0025**2))[:, None] * f[None, :]
        counts = 1000.0 * np.einsum("kji,kj->ki", layout.rotations, share)
        counts += rng.normal(0, 2.0, counts.shape)
        if i % 23 > 17:  # now and then an empty pad
            counts = rng.normal(0, 2.0, counts.shape)
        ts = t0 + i * PERIOD
        out.append(TactileFrame(ts, "index", counts, ts + LATENCY))
    return out


def _features(
    layout: TaxelLayout, frames: list[TactileFrame], settings: FeatureSettings
) -> np.ndarray:
    fx = FeatureExtractor(layout.positions, layout.rotations, settings)
    rows = []
    for fr in frames:
        fx.push(fr.counts, fr.timestamp)
        if fx.ready:
            rows.append(fx.features())
    return np.array(rows)


@pytest.fixture(scope="module")
def fitted(layout: TaxelLayout) -> tuple[object, StabilityModel]:
    settings = FeatureSettings()
    X = _features(layout, _frames(layout, 400, seed=1), settings)
    rng = np.random.default_rng(2)
    logit = 1.5 * X[:, 2] - 2.0 * X[:, 4] - X[:, 6] + 0.3 * rng.standard_normal(len(X))
    y = (logit > np.median(logit)).astype(int)
    pipe = fit_pipeline(X, y, TrainSettings())
    return pipe, model_from_pipeline(pipe, settings, {"versions": {"test": "1"}})


def test_numpy_probability_equals_scikit_learn(layout: TaxelLayout, fitted) -> None:
    pipe, model = fitted
    frames = _frames(layout, 200, seed=5)
    X = _features(layout, frames, model.features)
    ref = pipe.predict_proba(X)[:, 1]
    np.testing.assert_allclose(model.probability(X), ref, rtol=0, atol=1e-9)
    # and the streaming classifier, frame by frame, after a round trip through the file
    clf = StabilityClassifier(StabilityModel.from_json(json.loads(json.dumps(model.to_json()))))
    ps = []
    for fr in frames:
        s = clf.update(fr, fr.received)
        if not s.reason:
            ps.append(s.p)
            assert s.y == int(s.p >= 0.5)
    assert len(ps) == len(ref)
    np.testing.assert_allclose(ps, ref, rtol=0, atol=1e-9)
    assert 0.05 < np.mean(np.array(ps) >= 0.5) < 0.95  # both classes occur


def test_a_restarted_window_keeps_nothing_of_the_frames_before(layout: TaxelLayout, fitted) -> None:
    """After a NaN frame, a gap or a frame out of order, the outputs are those of a fresh
    classifier fed only the frames since (no ring, run or average of the earlier frames leaks
    into the new window), and every p is the batch probability of the window's features."""
    _, model = fitted
    frames = _frames(layout, 150, seed=7)
    bad = frames[40].counts.copy()
    bad[7, 2] = np.inf
    stream = [*frames[:40], TactileFrame(frames[40].timestamp, "index", bad, frames[40].received)]
    restarts = [41]
    stream += frames[41:80]
    restarts.append(len(stream))
    stream += [
        TactileFrame(f.timestamp + 0.1, "index", f.counts, f.received + 0.1) for f in frames[80:115]
    ]
    restarts.append(len(stream))
    stream += [
        TactileFrame(f.timestamp - 0.5, "index", f.counts, f.received - 0.5) for f in frames[115:]
    ]
    clf = StabilityClassifier(model, "index")
    outs = [clf.update(fr, fr.received) for fr in stream]
    assert outs[40].reason == REASON_NAN
    assert outs[restarts[1]].reason.startswith(REASON_GAP)
    assert outs[restarts[2]].reason == REASON_ORDER
    bounds = [*restarts, len(stream)]
    full = 0
    for a, b in itertools.pairwise(bounds):
        fresh = StabilityClassifier(model, "index")
        for k in range(a, b):
            s = fresh.update(stream[k], stream[k].received)
            if k == a and a != restarts[0]:
                continue  # the first frame of a gap or out of order: reported as such
            assert outs[k].y == s.y and outs[k].reason.split(":")[1:] == s.reason.split(":")[1:]
            assert outs[k].p == pytest.approx(s.p, rel=1e-12, abs=1e-15), k
            if not s.reason:
                p_batch = float(model.probability(fresh.features()))
                assert s.p == pytest.approx(p_batch, rel=1e-9, abs=1e-12)
                assert s.y == int(s.p >= model.threshold)
                full += 1
    assert full > 60


def test_short_window_gives_y0_with_reason(layout: TaxelLayout, fitted) -> None:
    _, model = fitted
    clf = StabilityClassifier(model, "index")
    assert clf.update(None, 0.0) == clf.last
    assert clf.last.reason == REASON_NO_FRAME and clf.last.y == 0
    frames = _frames(layout, clf.window + 2)
    for i, fr in enumerate(frames[: clf.window - 1]):
        s = clf.update(fr, fr.received)
        assert s.y == 0 and s.p == 0.0
        assert s.reason == f"{REASON_SHORT}: {i + 1} of {clf.window} frames"
    s = clf.update(frames[clf.window - 1], frames[clf.window - 1].received)
    assert s.reason == ""
    # the same frame again (a control tick without a new sample) is not added twice
    again = clf.update(frames[clf.window - 1], frames[clf.window - 1].received + 0.003)
    assert again == s


def test_nan_frame_restarts_the_window(layout: TaxelLayout, fitted) -> None:
    _, model = fitted
    clf = StabilityClassifier(model, "index")
    frames = _frames(layout, 3 * clf.window)
    for fr in frames[:10]:
        clf.update(fr, fr.received)
    assert clf.last.reason == ""
    bad = frames[10].counts.copy()
    bad[3, 1] = np.nan
    nan_frame = TactileFrame(frames[10].timestamp, "index", bad, frames[10].received)
    s = clf.update(nan_frame, nan_frame.received)
    assert (s.y, s.p, s.reason) == (0, 0.0, REASON_NAN)
    s = clf.update(frames[11], frames[11].received)
    assert s.y == 0 and s.reason.startswith(REASON_SHORT) and "1 of" in s.reason
    for fr in frames[12 : 11 + clf.window]:
        s = clf.update(fr, fr.received)
    assert s.reason == "" and math.isfinite(s.p)


def test_out_of_order_gap_and_stale(layout: TaxelLayout, fitted) -> None:
    _, model = fitted
    clf = StabilityClassifier(model, "index")
    frames = _frames(layout, 40)
    for fr in frames[:12]:
        clf.update(fr, fr.received)
    assert clf.last.reason == ""
    # a frame older than the last one
    s = clf.update(frames[5], frames[11].received + 0.001)
    assert s.y == 0 and s.reason == REASON_ORDER
    # a gap of 5 periods restarts the window
    clf.reset()
    for fr in frames[:10]:
        clf.update(fr, fr.received)
    s = clf.update(frames[15], frames[15].received)
    assert s.y == 0 and s.reason.startswith(REASON_GAP)
    # no new frame for longer than stale_after
    clf.reset()
    for fr in frames[:10]:
        s = clf.update(fr, fr.received)
    assert s.reason == ""
    assert clf.update(None, frames[9].received + 0.5 * model.stale_after) == s
    late = clf.update(frames[9], frames[9].received + 2 * model.stale_after)
    assert late.y == 0 and late.reason == REASON_STALE


def test_bad_use_raises(layout: TaxelLayout, fitted) -> None:
    _, model = fitted
    clf = StabilityClassifier(model, "index")
    fr = _frames(layout, 1)[0]
    with pytest.raises(InputError, match="finger 'thumb'"):
        clf.update(TactileFrame(0.0, "thumb", fr.counts, LATENCY), LATENCY)
    with pytest.raises(InputError, match=r"\(30, 3\)"):
        clf.update(TactileFrame(0.0, "index", np.zeros((30, 2)), LATENCY), LATENCY)
    with pytest.raises(UnknownNameError, match="index, middle, ring, thumb"):
        StabilityClassifier(model, "pinky")
    # a classifier without a finger takes the first frame's
    free = StabilityClassifier(model)
    free.update(fr, fr.received)
    assert free.finger == "index"


def _write(tmp_path: Path, d: dict) -> Path:
    p = tmp_path / "model.json"
    p.write_text(json.dumps(d))
    return p


def test_model_file_of_another_schema_is_refused(tmp_path: Path, fitted) -> None:
    _, model = fitted
    d = model.to_json()
    old = os.umask(0o022)
    try:
        p = model.save(tmp_path / "ok.json")
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    assert StabilityModel.load(p).feature_names == FEATURE_SCHEMA
    other = json.loads(json.dumps(d))
    other["feature_schema"]["version"] = 99
    with pytest.raises(DataFileError, match=r"feature schema .* retrain"):
        StabilityModel.load(_write(tmp_path, other))
    other = json.loads(json.dumps(d))
    other["feature_schema"]["features"] = [*FEATURE_SCHEMA[:-1], "mystery"]
    with pytest.raises(DataFileError, match="feature schema"):
        StabilityClassifier.from_file(_write(tmp_path, other))
    other = json.loads(json.dumps(d))
    other["feature_schema"]["features"] = list(FEATURE_SCHEMA[:-1])
    with pytest.raises(DataFileError, match=rf"schema .*\({len(FEATURE_SCHEMA) - 1} features\)"):
        StabilityModel.load(_write(tmp_path, other))
    other = json.loads(json.dumps(d))
    other["scaler"]["mean"] = other["scaler"]["mean"][:-1]
    with pytest.raises(DataFileError, match=f"{len(FEATURE_SCHEMA)} finite numbers"):
        StabilityModel.load(_write(tmp_path, other))


def test_malformed_model_files(tmp_path: Path, fitted) -> None:
    _, model = fitted
    d = model.to_json()
    with pytest.raises(DataFileError, match="does not exist"):
        StabilityModel.load(tmp_path / "missing.json")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(DataFileError, match="JSON"):
        StabilityModel.load(tmp_path / "junk.json")
    with pytest.raises(DataFileError, match="not a qpfinger-stability-model"):
        StabilityModel.load(_write(tmp_path, {"format": "pickle"}))
    bad = json.loads(json.dumps(d))
    bad["format_version"] = 7
    with pytest.raises(DataFileError, match="format version"):
        StabilityModel.load(_write(tmp_path, bad))
    bad = json.loads(json.dumps(d))
    bad["scaler"]["scale"][0] = 0.0
    with pytest.raises(DataFileError, match="scale must be > 0"):
        StabilityModel.load(_write(tmp_path, bad))
    bad = json.loads(json.dumps(d))
    bad["logistic"]["coef"][1] = None
    with pytest.raises(DataFileError):
        StabilityModel.load(_write(tmp_path, bad))
    bad = json.loads(json.dumps(d))
    del bad["scaler"]
    with pytest.raises(DataFileError, match="malformed"):
        StabilityModel.load(_write(tmp_path, bad))
    bad = json.loads(json.dumps(d))
    bad["features"]["colour"] = 3
    with pytest.raises(DataFileError, match="unknown feature settings"):
        StabilityModel.load(_write(tmp_path, bad))


def test_bundled_model_loads_and_classifies(layout: TaxelLayout) -> None:
    assert DEFAULT_MODEL_PATH.is_file()
    clf = StabilityClassifier.default("index")
    assert clf.model.feature_names == FEATURE_SCHEMA
    assert {"qpfinger", "scikit-learn", "numpy"} <= set(clf.model.metadata["versions"])
    # an empty pad is never "stable"
    rng = np.random.default_rng(0)
    for i in range(20):
        ts = i * PERIOD
        s = clf.update(
            TactileFrame(ts, "index", rng.normal(0, 2, (30, 3)), ts + LATENCY), ts + LATENCY
        )
    assert s.reason == "" and s.y == 0
