"""Tactile stability features: schema, streaming window, what each feature responds to."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpfinger.exceptions import ConfigError, InputError
from qpfinger.stability.features import (
    FEATURE_SCHEMA,
    N_FEATURES,
    FeatureExtractor,
    FeatureSettings,
)
from qpfinger.tactile import TaxelLayout

PERIOD = 1.0 / 150.0


@pytest.fixture(scope="module")
def layout() -> TaxelLayout:
    return TaxelLayout.load("index")


def _press(
    layout: TaxelLayout, centre_E: np.ndarray, force_E: np.ndarray, sigma: float = 0.0025
) -> np.ndarray:
    """Counts of a point load (Gaussian share over the taxels), in each taxel's frame."""
    d = np.linalg.norm(layout.positions - centre_E, axis=1)
    w = np.exp(-(d**2) / (2 * sigma**2))
    share = w[:, None] * force_E[None, :]  # [N] in {E}
    local = np.einsum("kji,kj->ki", layout.rotations, share)
    return 1000.0 * local


def _fill(fx: FeatureExtractor, frames: list[np.ndarray], t0: float = 0.0) -> np.ndarray:
    for i, c in enumerate(frames):
        assert fx.push(c, t0 + i * PERIOD)
    return fx.features()


def test_schema_is_named_and_complete() -> None:
    assert len(FEATURE_SCHEMA) == N_FEATURES == len(set(FEATURE_SCHEMA))
    assert "shear_ratio" in FEATURE_SCHEMA and "centroid_speed" in FEATURE_SCHEMA


def test_window_fills_and_slides(layout: TaxelLayout) -> None:
    fx = FeatureExtractor(layout.positions, layout.rotations, FeatureSettings(window=5))
    c = np.zeros((30, 3))
    for i in range(4):
        fx.push(c, i * PERIOD)
        assert not fx.ready and fx.filled == i + 1
        with pytest.raises(InputError, match="needs 5 frames"):
            fx.features()
    fx.push(c, 4 * PERIOD)
    assert fx.ready and fx.filled == 5
    for i in range(5, 20):
        fx.push(c, i * PERIOD)
        assert fx.filled == 5
    assert fx.last_timestamp == pytest.approx(19 * PERIOD)
    fx.reset()
    assert fx.filled == 0 and not fx.ready


def test_empty_pad_has_no_contact_features(layout: TaxelLayout) -> None:
    fx = FeatureExtractor.for_finger("index")
    rng = np.random.default_rng(0)
    x = _fill(fx, [rng.normal(0.0, 2.0, (30, 3)) for _ in range(fx.window)])
    named = dict(zip(FEATURE_SCHEMA, x, strict=True))
    assert named["contact_frames"] == 0.0
    for k in (
        "shear_ratio",
        "centroid_speed",
        "shear_vibration",
        "shear_vibration_now",
        "shear_vs_normal_vibration",
    ):
        assert named[k] == 0.0
    assert named["log_signal"] < 0.5


def test_a_still_press_against_a_sliding_one(layout: TaxelLayout) -> None:
    """A contact that moves across the pad raises the centroid speed; a still one does not;
    a sheared one raises the shear ratio."""
    fx = FeatureExtractor(layout.positions, layout.rotations)
    p0 = layout.positions[12]
    n0 = layout.normals[12]
    still = [_press(layout, p0, n0) for _ in range(fx.window)]
    x_still = dict(zip(FEATURE_SCHEMA, _fill(fx, still), strict=True))
    fx.reset()
    t_dir = np.cross(n0, [0.0, 0.0, 1.0])
    t_dir /= np.linalg.norm(t_dir)
    moving = [_press(layout, p0 + t_dir * 0.0005 * i, n0) for i in range(fx.window)]
    x_move = dict(zip(FEATURE_SCHEMA, _fill(fx, moving), strict=True))
    fx.reset()
    sheared = [_press(layout, p0, n0 + 0.5 * t_dir) for _ in range(fx.window)]
    x_shear = dict(zip(FEATURE_SCHEMA, _fill(fx, sheared), strict=True))
    assert x_still["contact_frames"] == x_move["contact_frames"] == 1.0
    assert x_shear["contact_frames"] == 1.0
    assert x_still["centroid_speed"] < 0.05 and x_shear["centroid_speed"] < 0.05
    assert x_move["centroid_speed"] > 3.0  # ~75 mm/s of centroid motion: log(1 + 75) = 4.3
    assert x_still["shear_ratio"] < 0.01
    assert x_shear["shear_ratio"] == pytest.approx(0.5, abs=0.06)


def test_shear_vibration_stands_out_of_the_noise(layout: TaxelLayout) -> None:
    """A sheared press whose loaded taxels vibrate in shear (slip) against the same press with
    white noise only: the vibration features rise; with noise only the shear-vs-normal one
    stays near log 2 (white noise on two shear axes against one normal axis)."""
    p0, n0 = layout.positions[12], layout.normals[12]
    t_dir = np.cross(n0, [0.0, 0.0, 1.0])
    t_dir /= np.linalg.norm(t_dir)
    base = _press(layout, p0, n0 + 0.3 * t_dir)
    loaded = base[:, 2] > 50.0
    rng = np.random.default_rng(3)
    out = {}
    for name, vib in (("noise", 0.0), ("slip", 15.0)):
        fx = FeatureExtractor(layout.positions, layout.rotations)
        x = np.zeros(N_FEATURES)
        for i in range(40):  # long enough for the smoothed features to settle
            c = base + rng.normal(0.0, 2.0, base.shape)
            c[loaded, :2] += rng.normal(0.0, vib, (int(loaded.sum()), 2))
            assert fx.push(c, i * PERIOD)
            if fx.ready:
                x = fx.features()
        out[name] = dict(zip(FEATURE_SCHEMA, x, strict=True))
    noise, slip = out["noise"], out["slip"]
    assert noise["shear_vs_normal_vibration"] == pytest.approx(math.log(2.0), abs=0.6)
    assert noise["shear_vs_normal_vibration_slow"] == pytest.approx(math.log(2.0), abs=0.4)
    assert slip["shear_vs_normal_vibration"] > noise["shear_vs_normal_vibration"] + 1.5
    assert slip["shear_vs_normal_vibration_slow"] > noise["shear_vs_normal_vibration_slow"] + 1.5
    # the excess over the white noise (2 E_n): about 0 with noise only, well up with slip
    for k in ("shear_excess_vibration_slow", "shear_excess_vibration_long"):
        assert noise[k] < 0.5 and slip[k] > noise[k] + 1.5, (k, noise[k], slip[k])
    for k in ("shear_vibration", "shear_vibration_now", "shear_vibration_slow"):
        assert slip[k] > noise[k] + 0.5, k
    # the load itself is the same: only the vibration features tell them apart
    assert slip["shear_ratio"] == pytest.approx(noise["shear_ratio"], abs=0.05)


def test_unloading_gives_a_negative_signal_rate(layout: TaxelLayout) -> None:
    fx = FeatureExtractor(layout.positions, layout.rotations)
    p0, n0 = layout.positions[12], layout.normals[12]
    frames = [_press(layout, p0, n0 * (1.5 - 0.15 * i)) for i in range(fx.window)]
    x = dict(zip(FEATURE_SCHEMA, _fill(fx, frames), strict=True))
    assert x["signal_rate"] < -5.0  # [1/s]


def test_slopes_use_timestamps(layout: TaxelLayout) -> None:
    """The same motion sampled twice as fast gives twice the centroid speed."""
    p0, n0 = layout.positions[12], layout.normals[12]
    t_dir = np.cross(n0, [0.0, 0.0, 1.0])
    frames = [_press(layout, p0 + t_dir * 0.0003 * i, n0) for i in range(8)]
    speeds = []
    for dt in (PERIOD, PERIOD / 2):
        fx = FeatureExtractor(layout.positions, layout.rotations)
        for i, c in enumerate(frames):
            fx.push(c, i * dt)
        speeds.append(
            math.expm1(dict(zip(FEATURE_SCHEMA, fx.features(), strict=True))["centroid_speed"])
        )
    assert speeds[1] == pytest.approx(2 * speeds[0], rel=1e-6)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_entries_anywhere_are_caught(layout: TaxelLayout, bad: float) -> None:
    """NaN or Inf at ANY taxel and axis is detected (and empties the window)."""
    fx = FeatureExtractor(layout.positions, layout.rotations)
    base = _press(layout, layout.positions[12], layout.normals[12])
    for k in range(30):
        for a in range(3):
            fx.push(base, 0.0)
            c = base.copy()
            c[k, a] = bad
            assert fx.push(c, PERIOD) is False, (k, a)
            assert fx.filled == 0
    assert fx.push(base, float("nan")) is False


def test_bad_shapes_and_settings(layout: TaxelLayout) -> None:
    fx = FeatureExtractor(layout.positions, layout.rotations)
    with pytest.raises(InputError, match=r"\(30, 3\)"):
        fx.push(np.zeros((29, 3)), 0.0)
    with pytest.raises(InputError):
        FeatureExtractor(layout.positions[:, :2], layout.rotations)
    with pytest.raises(ConfigError, match="window"):
        FeatureSettings(window=2)
    with pytest.raises(ConfigError, match="signal_scale"):
        FeatureSettings(signal_scale=0.0)
    with pytest.raises(ConfigError, match="vibration_scale"):
        FeatureSettings(vibration_scale=0.0)
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="vibration_smoothing"):
            FeatureSettings(vibration_smoothing=bad)
        with pytest.raises(ConfigError, match="vibration_smoothing_long"):
            FeatureSettings(vibration_smoothing_long=bad)


def test_features_equal_on_any_input_dtype(layout: TaxelLayout) -> None:
    rng = np.random.default_rng(1)
    frames = [
        _press(layout, layout.positions[8], layout.normals[8]) + rng.normal(0, 2, (30, 3))
        for _ in range(8)
    ]
    a = FeatureExtractor(layout.positions, layout.rotations)
    b = FeatureExtractor(layout.positions, layout.rotations)
    xa = _fill(a, frames)
    xb = _fill(b, [f.astype(np.float32).astype(np.float64) for f in frames])
    np.testing.assert_allclose(xa, xb, rtol=1e-4, atol=1e-6)
    assert np.all(np.isfinite(xa))


def test_a_new_contact_is_judged_on_its_own_frames(layout: TaxelLayout) -> None:
    """After an empty pad, the contact features use only the trailing frames in contact: the
    same as a window of just those frames."""
    rng = np.random.default_rng(4)
    p0, n0 = layout.positions[12], layout.normals[12]
    t_dir = np.cross(n0, [0.0, 0.0, 1.0])
    press = [
        _press(layout, p0 + t_dir * 0.0002 * i, n0 * (1.0 + 0.1 * i) + 0.3 * t_dir)
        + rng.normal(0, 2, (30, 3))
        for i in range(5)
    ]
    empty = [rng.normal(0, 2, (30, 3)) for _ in range(3)]
    long = FeatureExtractor(layout.positions, layout.rotations, FeatureSettings(window=8))
    x_long = dict(zip(FEATURE_SCHEMA, _fill(long, empty + press), strict=True))
    short = FeatureExtractor(layout.positions, layout.rotations, FeatureSettings(window=5))
    x_short = dict(zip(FEATURE_SCHEMA, _fill(short, press, t0=3 * PERIOD), strict=True))
    assert x_long["contact_frames"] == pytest.approx(5 / 8)
    assert x_short["contact_frames"] == 1.0
    # the contact features but the exponential averages (they remember the frames before)
    for name in FEATURE_SCHEMA[4 : FEATURE_SCHEMA.index("shear_vibration_slow")]:
        assert x_long[name] == pytest.approx(x_short[name], rel=1e-9, abs=1e-12), name
    assert x_long["centroid_speed"] > 0.5 and x_long["shear_ratio"] > 0.1


def _reference_features(
    layout: TaxelLayout, st: FeatureSettings, counts: list[np.ndarray], ts: list[float]
) -> dict[str, float]:
    """Some features of the window made of the frames since the last non-finite one, in plain
    numpy from the definitions of the module docstring (independent of the extractor)."""
    P, R = layout.positions, layout.rotations
    rows = []
    for c in counts:
        z = c[:, 2]
        w = np.maximum(z - st.activity_threshold, 0.0)
        W = w.sum()
        cen = (w @ P) / W if W > 0 else P.mean(axis=0)
        r2 = (w @ np.sum(P * P, axis=1)) / W - cen @ cen if W > 0 else 0.0
        n = w @ R[:, :, 2]
        n = n / np.linalg.norm(n) if np.linalg.norm(n) > 0 else n
        F = np.einsum("kij,kj->i", R, c)
        Ft = F - (F @ n) * n
        ratio = np.linalg.norm(Ft) / (max(F @ n, 0.0) + st.signal_scale)
        rows.append((z.sum(), W, cen, math.sqrt(r2) if r2 > 0 else 0.0, ratio, np.count_nonzero(w)))
    N = st.window
    win = rows[-N:]
    t = np.array(ts[-N:])
    S = np.array([r[0] for r in win])
    Sp = np.maximum(S, 0.0)
    tc = t - t.mean()
    run = 0
    for r in reversed(rows):
        if r[1] <= st.min_contact_weight:
            break
        run += 1
    L = min(run, N)
    out = {
        "log_signal": math.log1p(Sp[-1] / st.signal_scale),
        "log_signal_min": math.log1p(Sp.min() / st.signal_scale),
        "contact_frames": L / N,
        "signal_rate": float(
            np.clip((tc @ S) / (tc @ tc) / (Sp.mean() + st.signal_scale), -20, 20)
        ),
        "active_taxels": win[-1][5] / 10.0,
    }
    if L >= 3:
        tL = t[N - L :] - t[N - L :].mean()
        C = np.array([r[2] for r in win[N - L :]])
        out["shear_ratio"] = min(win[-1][4], 3.0)
        out["centroid_speed"] = math.log1p(np.linalg.norm(tL @ C) / (tL @ tL) * 1e3)
        out["spread_change"] = math.log1p(abs(win[-1][3] - win[N - L][3]) * 1e4)
        # E_s over the run's L - 2 second differences, each weighted by its newest frame's w
        es = []
        for i in range(len(counts) - L + 2, len(counts)):
            d = counts[i] - 2 * counts[i - 1] + counts[i - 2]
            w = np.maximum(counts[i][:, 2] - st.activity_threshold, 0.0)
            es.append(w @ (d[:, 0] ** 2 + d[:, 1] ** 2) / w.sum())
        c_last = counts[-1]
        F = np.einsum("kij,kj->i", R, c_last)
        w = np.maximum(c_last[:, 2] - st.activity_threshold, 0.0)
        n = w @ R[:, :, 2]
        n = n / np.linalg.norm(n)
        T = np.linalg.norm(F - (F @ n) * n) / max(win[-1][5], 1) + st.vibration_scale
        out["shear_vibration"] = math.log1p(10.0 * math.sqrt(np.mean(es)) / T)
    return out


def test_online_features_match_a_plain_recomputation_over_many_windows(
    layout: TaxelLayout,
) -> None:
    """A long stream through a short window (the ring buffers wrap many times, a NaN frame
    restarts them, the timestamps are irregular, the contact comes and goes): the features
    after every frame equal a plain numpy recomputation from the frames themselves."""
    rng = np.random.default_rng(11)
    st = FeatureSettings(window=5)
    fx = FeatureExtractor(layout.positions, layout.rotations, st)
    p0, n0 = layout.positions[12], layout.normals[12]
    t_dir = np.cross(n0, [0.0, 0.0, 1.0])
    counts: list[np.ndarray] = []
    ts: list[float] = []
    t = 0.0
    checked = {"contact": 0, "no contact": 0}
    for i in range(240):
        t += PERIOD * rng.uniform(0.5, 1.5)
        phase = i % 40
        if phase < 28:
            c = _press(layout, p0 + t_dir * 0.0003 * phase, n0 * (1.0 + 0.05 * phase) + 0.4 * t_dir)
        else:
            c = np.zeros((30, 3))
        c = np.round(c + rng.normal(0, 3, (30, 3)))
        if i in (77, 151):
            c[4, 0] = np.nan
            assert not fx.push(c, t)
            counts, ts = [], []
            assert fx.filled == 0 and fx.last_timestamp == -math.inf
            continue
        assert fx.push(c, t)
        counts.append(c)
        ts.append(t)
        assert fx.filled == min(len(counts), st.window) and fx.last_timestamp == t
        if not fx.ready:
            continue
        got = dict(zip(FEATURE_SCHEMA, fx.features(), strict=True))
        ref = _reference_features(layout, st, counts, ts)
        for name, v in ref.items():
            assert got[name] == pytest.approx(v, rel=1e-9, abs=1e-9), (i, name)
        checked["contact" if "shear_ratio" in ref else "no contact"] += 1
        if "shear_ratio" not in ref:
            assert all(got[n] == 0.0 for n in FEATURE_SCHEMA[4:8] + FEATURE_SCHEMA[9:])
    assert min(checked.values()) > 20, checked
