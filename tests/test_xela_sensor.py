"""Tests of the simulated uSkin fingertip (qpfinger.tactile.xela_sensor)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from qpfinger.exceptions import ConfigError, InputError
from qpfinger.geometry import angle_between, rpy_to_matrix
from qpfinger.hand import HandDescription
from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor
from qpfinger.types import ContactPoint

QUIET = TactileSensorSettings(
    offset_std=0.0,
    drift_std=0.0,
    noise_std=0.0,
    quantisation=0.0,
    stiffening=0.0,
    hysteresis=0.0,
    temperature_std=0.0,
)
"""No baseline, no noise, no rounding, a linear silicone at a constant temperature: the
spreading and the gains of the model alone."""


@pytest.fixture(scope="module")
def layout(hand_description: HandDescription) -> TaxelLayout:
    return TaxelLayout.load("index", description=hand_description)


def contact_at(
    layout: TaxelLayout,
    phi: float,
    s: float,
    f_n: float,
    f_t: np.ndarray | None = None,
    depth: float = 3e-4,
) -> ContactPoint:
    """A contact at chart (phi, s) of the skin, {E} = {W}, pressing f_n plus a tangential f_t."""
    assert layout.surface is not None
    p, n = layout.surface.from_chart(np.array([phi]), np.array([s]))
    force = f_n * n[0] + (np.zeros(3) if f_t is None else f_t)
    return ContactPoint(position=p[0] - depth * n[0], normal=n[0], force=force, slip_speed=0.0)


def taxel_contact(
    layout: TaxelLayout, k: int, f_n: float = 1.0, f_t: np.ndarray | None = None
) -> ContactPoint:
    assert layout.surface is not None
    phi, s = layout.surface.to_chart(layout.positions[k])
    return contact_at(layout, float(phi[0]), float(s[0]), f_n, f_t)


I3, Z3 = np.eye(3), np.zeros(3)


def test_default_settings_are_the_paper_uskin() -> None:
    s = TactileSensorSettings()
    assert s.rate_hz == 150.0
    assert s.latency_s > 0.0
    assert not s.calibrated
    assert s.gain_shear != s.gain_normal  # anisotropic


@pytest.mark.parametrize(
    "field, value",
    [
        ("rate_hz", 0.0),
        ("latency_s", -1e-3),
        ("kernel_sigma", 0.0),
        ("noise_std", -1.0),
        ("full_scale", -5.0),
        ("gain_normal", float("nan")),
        ("seed", 1.5),
    ],
)
def test_bad_settings(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        kwargs: dict[str, Any] = {field: value}
        replace(TactileSensorSettings(), **kwargs)


def test_no_contact_reads_baseline_only(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout)
    frame = sensor.measure(0.0, [], Z3, I3)
    assert frame.counts.shape == (30, 3)
    assert frame.finger == "index"
    np.testing.assert_array_equal(frame.counts, np.round(frame.counts))  # integer counts
    s = sensor.settings
    assert np.abs(frame.counts).max() < 6 * math.hypot(s.offset_std, s.noise_std)


def test_press_on_a_taxel_reads_there_and_spreads_to_neighbours(layout: TaxelLayout) -> None:
    k = 11  # an interior taxel of the cylinder
    sensor = XelaSensor(layout, QUIET)
    counts = sensor.ideal_counts([taxel_contact(layout, k, 1.0)], Z3, I3)
    normal = counts[:, 2]
    assert int(np.argmax(normal)) == k
    d = np.linalg.norm(layout.positions - layout.positions[k], axis=1)
    near = (d > 0) & (d < 6e-3)
    far = d > 12e-3
    assert np.all(normal[near] > 0.05 * normal[k])  # the silicone spreads the load
    assert np.all(normal[near] < normal[k])
    assert np.abs(counts[far]).max() < 1e-3 * normal[k]


def test_readings_are_linear_in_the_force(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, QUIET)
    shear = np.array([0.0, 0.1, 0.3])
    a = sensor.ideal_counts([taxel_contact(layout, 12, 0.5, shear)], Z3, I3)
    b = sensor.ideal_counts([taxel_contact(layout, 12, 1.0, 2 * shear)], Z3, I3)
    np.testing.assert_allclose(b, 2 * a, rtol=1e-12, atol=1e-9)


def test_shear_reads_while_the_contact_sticks(layout: TaxelLayout) -> None:
    """A tangential force at zero slip speed gives shear readings (MuJoCo's tactile does not)."""
    sensor = XelaSensor(layout, replace(QUIET, calibrated=True))
    k = 11
    up = np.array([0.0, 0.0, 0.4])  # towards the fingertip pole: +y_k on the cylinder
    c = taxel_contact(layout, k, 1.0, up)
    assert c.slip_speed == 0.0
    counts = sensor.ideal_counts([c], Z3, I3)
    g = sensor.settings.gain_normal
    np.testing.assert_allclose(counts[k] / counts[k, 2], [0.0, 0.4, 1.0], atol=1e-9)
    assert counts[k, 1] == pytest.approx(0.4 / 1.0 * counts[k, 2])
    assert counts[k, 2] > 0.2 * g  # the pressed taxel reads a good part of 1 N
    no_shear = sensor.ideal_counts([taxel_contact(layout, k, 1.0)], Z3, I3)
    assert abs(no_shear[k, 1]) < 1e-6 * no_shear[k, 2]


def test_calibrated_sensor_gives_newtons(layout: TaxelLayout) -> None:
    """Summed over the taxels, a calibrated sensor returns an interior contact's force."""
    sensor = XelaSensor(layout, replace(QUIET, calibrated=True))
    F = np.array([0.0, 0.3, 0.2])
    for k in (11, 16, 20):
        c = taxel_contact(layout, k, 1.5, F)
        counts = sensor.ideal_counts([c], Z3, I3) / sensor.settings.gain_normal
        total = np.einsum("kij,kj->i", layout.rotations, counts)
        np.testing.assert_allclose(total, c.force, rtol=0.15, atol=0.05)
        assert math.degrees(angle_between(total, c.force)) < 0.5


def test_uncalibrated_gains_are_anisotropic_and_vary(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout)
    s = sensor.settings
    G = sensor.gain_matrices
    diag = np.diagonal(G, axis1=1, axis2=2)
    assert np.median(diag[:, :2]) / np.median(diag[:, 2]) == pytest.approx(
        s.gain_shear / s.gain_normal, rel=0.1
    )
    spread = np.std(np.log(diag / np.array([s.gain_shear, s.gain_shear, s.gain_normal])))
    assert 0.5 * s.gain_spread < spread < 1.5 * s.gain_spread
    off = G[:, [0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] / diag[:, [0, 0, 1, 1, 2, 2]]
    assert 0.3 * s.crosstalk < np.std(off) < 2.0 * s.crosstalk
    cal = XelaSensor(layout, replace(s, calibrated=True)).gain_matrices
    np.testing.assert_array_equal(cal, np.broadcast_to(s.gain_normal * np.eye(3), (30, 3, 3)))


def test_reading_is_in_the_taxel_frame_and_pose_invariant(layout: TaxelLayout) -> None:
    """Moving the fingertip and its contact together in {W} leaves the counts unchanged."""
    sensor = XelaSensor(layout, QUIET)
    c = taxel_contact(layout, 20, 0.8, np.array([0.0, 0.2, -0.1]))
    ref = sensor.ideal_counts([c], Z3, I3)
    R = rpy_to_matrix(0.3, -1.1, 2.0)
    p = np.array([0.1, -0.05, 0.2])
    moved = ContactPoint(
        position=p + R @ c.position, normal=R @ c.normal, force=R @ c.force, slip_speed=0.0
    )
    np.testing.assert_allclose(sensor.ideal_counts([moved], p, R), ref, atol=1e-9)


def test_contact_on_the_back_is_not_sensed(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, QUIET)
    back = contact_at(layout, math.pi, 0.03, 2.0)  # dorsal side (-x of {E})
    assert np.abs(sensor.ideal_counts([back], Z3, I3)).max() < 1.0


def test_two_contacts_superpose(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, QUIET)
    a, b = taxel_contact(layout, 2, 0.5), taxel_contact(layout, 25, 1.0)
    both = sensor.ideal_counts([a, b], Z3, I3)
    np.testing.assert_allclose(
        both, sensor.ideal_counts([a], Z3, I3) + sensor.ideal_counts([b], Z3, I3), atol=1e-9
    )


def test_saturation_and_quantisation(layout: TaxelLayout) -> None:
    s = replace(TactileSensorSettings(), quantisation=5.0)
    sensor = XelaSensor(layout, s)
    frame = sensor.measure(0.0, [taxel_contact(layout, 11, 40.0)], Z3, I3)
    assert np.abs(frame.counts).max() == s.full_scale
    np.testing.assert_allclose(frame.counts / 5.0, np.round(frame.counts / 5.0))


def test_noise_level(layout: TaxelLayout) -> None:
    s = replace(QUIET, noise_std=2.0)
    sensor = XelaSensor(layout, s)
    x = np.array([sensor.measure(0.01 * i, [], Z3, I3).counts for i in range(300)])
    assert np.std(x) == pytest.approx(2.0, rel=0.1)
    assert abs(np.mean(x)) < 0.1


def test_drift_is_a_slow_random_walk_and_tare_removes_it(layout: TaxelLayout) -> None:
    s = replace(QUIET, drift_std=1.0)
    sensor = XelaSensor(layout, s)
    sensor.measure(0.0, [], Z3, I3)
    early = sensor.measure(0.01, [], Z3, I3).counts
    assert np.std(early) < 0.3  # 1 count/sqrt(s) over 10 ms
    late = sensor.measure(100.0, [], Z3, I3).counts
    assert np.std(late) == pytest.approx(10.0, rel=0.3)  # sqrt(100 s) counts
    sensor.tare()
    np.testing.assert_allclose(sensor.measure(100.0, [], Z3, I3).counts, 0.0, atol=1e-12)


def test_seeded_and_reproducible(layout: TaxelLayout) -> None:
    c = [taxel_contact(layout, 14, 1.0, np.array([0.0, 0.1, 0.1]))]

    def run(seed: int) -> np.ndarray:
        sensor = XelaSensor(layout, replace(TactileSensorSettings(), seed=seed))
        return np.array([sensor.measure(0.01 * i, c, Z3, I3).counts for i in range(5)])

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))
    sensor = XelaSensor(layout)
    first = [sensor.measure(0.01 * i, c, Z3, I3).counts for i in range(3)]
    sensor.reset()
    again = [sensor.measure(0.01 * i, c, Z3, I3).counts for i in range(3)]
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_rate_and_latency_at_1khz(layout: TaxelLayout) -> None:
    s = TactileSensorSettings()
    sensor = XelaSensor(layout, s)
    frames = []
    for i in range(1001):
        t = i * 1e-3
        frame = sensor.update(t, [], Z3, I3)
        if t < s.latency_s - 1e-9:
            assert frame is None  # nothing has arrived yet
        else:
            assert frame is not None
            assert frame.received <= t + 1e-9
            # the latest one: the next sample in flight has not arrived yet
            assert t - frame.received < 1.0 / s.rate_hz + 1e-3
            frames.append(frame)
    assert sensor.samples_taken == pytest.approx(150, abs=1)
    stamps = sorted({f.timestamp for f in frames})
    gaps = np.diff(stamps)
    assert np.all(gaps >= 6e-3 - 1e-9) and np.all(gaps <= 7e-3 + 1e-9)  # 150 Hz on a 1 ms grid
    assert all(f.received == pytest.approx(f.timestamp + s.latency_s) for f in frames)


def test_coarse_calls_take_one_sample_each(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, replace(TactileSensorSettings(), latency_s=0.0))
    for i in range(10):
        frame = sensor.update(0.05 * i, [], Z3, I3)
        assert frame is not None and frame.timestamp == pytest.approx(0.05 * i)
    assert sensor.samples_taken == 10


def test_latency_longer_than_the_period(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, replace(TactileSensorSettings(), latency_s=0.02))
    seen = []
    for i in range(100):
        t = i * 1e-3
        frame = sensor.update(t, [], Z3, I3)
        seen.append(frame)
        if frame is not None:
            assert t - frame.timestamp >= 0.02 - 1e-9
    assert all(f is None for f in seen[:20]) and seen[20] is not None


def test_bad_input(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout)
    sensor.update(0.1, [], Z3, I3)
    with pytest.raises(InputError, match="backwards"):
        sensor.update(0.05, [], Z3, I3)
    with pytest.raises(InputError, match="finite"):
        sensor.update(float("nan"), [], Z3, I3)
    bad = ContactPoint(
        position=np.array([np.nan, 0, 0]),
        normal=np.array([1.0, 0, 0]),
        force=np.ones(3),
        slip_speed=0.0,
    )
    with pytest.raises(InputError, match="finite"):
        sensor.measure(0.2, [bad], Z3, I3)
    with pytest.raises(InputError, match="ContactPoints"):
        sensor.measure(0.2, [{"position": Z3}], Z3, I3)  # type: ignore[list-item]
    with pytest.raises(InputError, match="shape"):
        sensor.measure(0.2, [], np.zeros(2), I3)
    with pytest.raises(InputError, match="NaN"):
        sensor.measure(0.2, [], Z3, np.full((3, 3), np.nan))


def test_a_sliding_contact_vibrates_in_shear_a_sticking_one_does_not() -> None:
    """Slip vibration: the shear of a sliding contact fluctuates far above the noise."""
    from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor
    from qpfinger.types import ContactPoint

    layout = TaxelLayout.load("index")
    p, n = layout.pad_centre()
    force = 0.5 * n + np.array([0.0, 0.0, 0.2])  # pressing (along the outward normal) + shear

    def shear_spread(slip_speed: float) -> float:
        sensor = XelaSensor(layout, TactileSensorSettings(noise_std=0.0, drift_std=0.0, seed=1))
        contact = ContactPoint(position=p, normal=n, force=force, slip_speed=slip_speed)
        frames = [
            sensor.measure(0.01 * i, [contact], np.zeros(3), np.eye(3)).counts for i in range(40)
        ]
        return float(np.std(np.array(frames)[:, :, :2], axis=0).max())

    assert shear_spread(0.0) <= 1.0  # quantisation only
    assert shear_spread(0.01) > 20.0
    # the simulator's creep of a sticking contact (about 0.2 mm/s) does not vibrate; a slow
    # slide (1.5 mm/s) already shows most of the stick-slip amplitude of a fast one
    assert shear_spread(0.0003) <= 1.0
    assert shear_spread(0.0015) > 0.5 * shear_spread(0.01)


def test_slip_vibration_onset_must_be_below_full_speed() -> None:
    from qpfinger.tactile import TactileSensorSettings

    with pytest.raises(ConfigError, match="slip_speed_ref"):
        TactileSensorSettings(slip_speed_stick=0.002, slip_speed_ref=0.002)
    with pytest.raises(ConfigError, match="slip_speed_stick"):
        TactileSensorSettings(slip_speed_stick=-0.001)


def _reference_sample(
    sensor: XelaSensor,
    contacts: list[ContactPoint],
    p_tip: np.ndarray,
    R_WE: np.ndarray,
    rng: np.random.Generator,
    play: np.ndarray | None = None,
    beta: np.ndarray | None = None,
) -> np.ndarray:
    """Noise-free counts G_k R_Ek^T s_k h_k plus the slip vibration of one sample, recomputed
    with numpy from the model's formulas (module docstring, ``slip_vibration``); the
    vibration's draws come from ``rng``. With ``play`` (the hysteresis state, updated in
    place) and ``beta``, h_k = (p_k / c_k) / (1 + beta_k p_k); else h_k = 1."""
    layout, s = sensor.layout, sensor.settings
    surf = layout.surface
    assert surf is not None
    P = layout.positions
    inv = 1.0 / (2.0 * s.kernel_sigma**2)
    d_taxels = surf.surface_distance(P[:, None, :], P[None, :, :])
    amplitude = 1.0 / np.median(np.exp(-(d_taxels**2) * inv).sum(axis=1))
    share = np.zeros((len(P), 3))
    std = np.zeros(len(P))
    for c in contacts:
        point, _ = surf.closest_point(R_WE.T @ (c.position - p_tip))
        f = R_WE.T @ c.force
        w = amplitude * np.exp(-(surf.surface_distance(point, P) ** 2) * inv)
        share += w[:, None] * f
        ramp = np.clip(
            (c.slip_speed - s.slip_speed_stick) / (s.slip_speed_ref - s.slip_speed_stick), 0, 1
        )
        n = layout.normals.T @ w
        f_t = f - (f @ n) * n / (n @ n)
        std += w * s.slip_vibration * np.linalg.norm(f_t) * ramp
    counts = np.einsum(
        "kij,kj->ki", sensor.gain_matrices, np.einsum("kji,kj->ki", layout.rotations, share)
    )
    if play is not None and beta is not None:
        c = np.maximum(np.einsum("kj,kj->k", layout.normals, share), 0.0)
        eta = s.hysteresis
        play[:] = np.clip(play, (1 - eta) * c, (1 + eta) * c)
        with np.errstate(invalid="ignore", divide="ignore"):
            h = np.where(c > 0, play / c / (1 + beta * play), 1.0)
        counts *= h[:, None]
    if std.any():
        gain = s.gain_normal if s.calibrated else s.gain_shear
        counts[:, :2] += (gain * std)[:, None] * rng.standard_normal((len(P), 2))
    return np.asarray(counts)


def test_samples_match_a_numpy_recomputation_of_the_model(layout: TaxelLayout) -> None:
    """Two contacts (one sliding) under a rotated fingertip, then a sample with drift: the
    counts of the ideal sensor equal the linear model recomputed with numpy and a Generator
    replaying the sensor's random stream (construction: offsets; per sample: vibration,
    drift, noise), those of the uncalibrated one the full model (construction: gains,
    cross-talk, offsets, stiffening, temperature coefficients and the first temperature; per
    sample: vibration, drift, noise, temperature; a load that grows, then falls)."""
    s = replace(TactileSensorSettings(), quantisation=0.0, full_scale=1e9, seed=13)
    cal = replace(s, calibrated=True)
    sensor = XelaSensor(layout, cal)
    R = rpy_to_matrix(0.4, -0.7, 1.9)
    p = np.array([0.05, -0.02, 0.11])
    a, b = taxel_contact(layout, 11, 1.2, np.array([0.0, 0.1, 0.3])), taxel_contact(layout, 23, 0.6)
    contacts = [
        ContactPoint(p + R @ a.position, R @ a.normal, R @ a.force, slip_speed=0.0012),
        ContactPoint(p + R @ b.position, R @ b.normal, R @ b.force, slip_speed=0.0),
    ]
    n = layout.n_taxels
    rng = np.random.default_rng(s.seed)
    offset = s.offset_std * rng.standard_normal((n, 3))
    first = _reference_sample(sensor, contacts, p, R, rng)
    first += offset + s.noise_std * rng.standard_normal((n, 3))
    got = sensor.measure(1.0, contacts, p, R).counts
    np.testing.assert_allclose(got, first, rtol=1e-12, atol=1e-12 * np.abs(first).max())

    sensor = XelaSensor(layout, s)
    rng = np.random.default_rng(s.seed)
    rng.standard_normal((n, 3))  # gain spread
    rng.standard_normal((n, 3, 3))  # cross-talk
    offset = s.offset_std * rng.standard_normal((n, 3))
    beta = s.stiffening * np.exp(s.stiffening_spread * rng.standard_normal(n))
    tempco = s.offset_tempco * rng.standard_normal((n, 3))
    temp0 = float(np.clip(s.temperature_std * rng.standard_normal(), -4.5, 4.5))
    np.testing.assert_allclose(sensor.stiffening, beta, rtol=1e-12)  # exp: a few ulp on any libm
    assert sensor.temperature == temp0
    play = np.zeros(n)
    t_prev, temp, drift = 1.0, temp0, np.zeros((n, 3))
    for i, scale in enumerate([1.0, 2.5, 1.5, 0.4]):  # loading, then unloading
        t = 1.0 + 7.0 * i
        loads = [
            ContactPoint(c.position, c.normal, scale * c.force, c.slip_speed) for c in contacts
        ]
        want = _reference_sample(sensor, loads, p, R, rng, play, beta)
        if i:
            drift += s.drift_std * math.sqrt(t - t_prev) * rng.standard_normal((n, 3))
        noise = s.noise_std * rng.standard_normal((n, 3))
        if i:
            decay = math.exp(-(t - t_prev) / s.temperature_time_constant)
            step = s.temperature_std * math.sqrt(1 - decay**2) * rng.standard_normal()
            temp = float(np.clip(temp * decay + step, -4.5, 4.5))
        want = (1 + s.gain_tempco * temp) * want + tempco * (temp - temp0)
        want += offset + drift + noise
        got = sensor.measure(t, loads, p, R).counts
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        # the play state is a running sum of the loads: compared at 1e-12 of its own scale (a
        # CPU's fused multiply-adds move its last bits, not its digits)
        play_scale = max(float(np.abs(play).max()), 1e-300)
        np.testing.assert_allclose(
            sensor.hysteresis_state, play, rtol=1e-12, atol=1e-12 * play_scale
        )
        t_prev = t
    assert sensor.temperature == temp


def test_samples_of_the_linear_model_match_a_numpy_recomputation(layout: TaxelLayout) -> None:
    """The same check as above for the linear uncalibrated model (no stiffening, hysteresis
    or temperature): gains and cross-talk, vibration, drift, noise."""
    s = replace(QUIET, offset_std=3.0, drift_std=1.0, noise_std=2.0, full_scale=1e9, seed=13)
    sensor = XelaSensor(layout, s)
    R = rpy_to_matrix(0.4, -0.7, 1.9)
    p = np.array([0.05, -0.02, 0.11])
    a, b = taxel_contact(layout, 11, 1.2, np.array([0.0, 0.1, 0.3])), taxel_contact(layout, 23, 0.6)
    contacts = [
        ContactPoint(p + R @ a.position, R @ a.normal, R @ a.force, slip_speed=0.0012),
        ContactPoint(p + R @ b.position, R @ b.normal, R @ b.force, slip_speed=0.0),
    ]
    n = layout.n_taxels
    rng = np.random.default_rng(s.seed)
    rng.standard_normal((n, 3))  # gain spread
    rng.standard_normal((n, 3, 3))  # cross-talk
    offset = s.offset_std * rng.standard_normal((n, 3))
    rng.standard_normal(n)  # stiffening spread (drawn whatever the stiffening)
    rng.standard_normal((n, 3))  # offset temperature coefficients
    rng.standard_normal()  # first temperature
    first = _reference_sample(sensor, contacts, p, R, rng)
    first += offset + s.noise_std * rng.standard_normal((n, 3))
    dt = 0.25
    second = _reference_sample(sensor, contacts, p, R, rng)
    drift = s.drift_std * math.sqrt(dt) * rng.standard_normal((n, 3))
    second += offset + drift + s.noise_std * rng.standard_normal((n, 3))
    got1 = sensor.measure(1.0, contacts, p, R).counts
    got2 = sensor.measure(1.0 + dt, contacts, p, R).counts
    assert (
        np.abs(first[:, :2] - sensor.ideal_counts(contacts, p, R)[:, :2] - offset[:, :2]).max()
        > 10.0
    )
    scale = np.abs(first).max()
    np.testing.assert_allclose(got1, first, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(got2, second, rtol=1e-12, atol=1e-12 * scale)


def test_same_seed_same_frames_in_independent_arrays(layout: TaxelLayout) -> None:
    """Two sensors with one seed give identical frames (empty, sliding and saturating
    contacts); every frame owns its counts, and overwriting a delivered frame changes nothing
    that follows."""
    s = replace(TactileSensorSettings(), seed=21, full_scale=1500.0)
    one, two = XelaSensor(layout, s), XelaSensor(layout, s)
    c = taxel_contact(layout, 14, 1.0, np.array([0.0, 0.2, 0.1]))
    sliding = ContactPoint(c.position, c.normal, c.force, slip_speed=0.01)
    heavy = taxel_contact(layout, 5, 8.0)
    kept: list[np.ndarray] = []
    for i in range(60):
        contacts = [[], [sliding], [c, heavy]][i % 3]
        a = one.measure(i / 150.0, contacts, Z3, I3).counts
        b = two.measure(i / 150.0, contacts, Z3, I3).counts
        np.testing.assert_array_equal(a, b)
        assert not np.shares_memory(a, b)
        assert not any(np.shares_memory(a, k) for k in kept)
        if i % 3 == 2:
            assert np.abs(a).max() == s.full_scale
        kept.append(b)
        a[:] = 1e6  # the caller's array: must not leak into the next sample
    assert len({k.tobytes() for k in kept}) == len(kept)


# -- the silicone's non-linearity, hysteresis and the temperature drift -------------------
def _normal_reading(sensor: XelaSensor, layout: TaxelLayout, loads: np.ndarray) -> np.ndarray:
    """Noise-free normal reading of taxel 11 along a sequence of normal loads [N] (the
    sensor's state carried from one sample to the next)."""
    out = []
    for i, f in enumerate(loads):
        out.append(sensor.measure(0.01 * i, [taxel_contact(layout, 11, float(f))], Z3, I3).counts)
    return np.array(out)[:, 11, 2]


SILICONE = replace(QUIET, stiffening=0.2, hysteresis=0.02)
"""The quiet sensor with the default silicone."""


def test_the_reading_grows_monotonically_and_sub_linearly_with_load(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, replace(SILICONE, hysteresis=0.0))
    loads = np.linspace(0.0, 6.0, 200)
    r = _normal_reading(sensor, layout, loads)
    assert np.all(np.diff(r) > 0)  # monotonic
    assert np.all(np.diff(r, 2) < 1e-9)  # concave: each newton adds less
    linear = XelaSensor(layout, QUIET)
    lin = _normal_reading(linear, layout, loads)
    np.testing.assert_allclose(lin[1:] / loads[1:], lin[-1] / loads[-1], rtol=1e-9)
    ratio = r[1:] / lin[1:]
    assert ratio[0] > 0.99 and 0.5 < ratio[-1] < 0.8  # linear at small loads, not at 6 N


def test_hysteresis_loop_has_positive_area_and_closes(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, SILICONE)
    up = np.linspace(0.0, 3.0, 61)
    loads = np.concatenate([up, up[::-1][1:]])
    r = _normal_reading(sensor, layout, loads)
    rising, falling = r[: len(up)], r[len(up) - 1 :][::-1]
    # the unloading branch reads above the loading branch at every inner load
    assert np.all(falling[1:-1] > rising[1:-1])
    area = float(np.sum(np.diff(up) * 0.5 * ((falling - rising)[1:] + (falling - rising)[:-1])))
    assert area > 0.01 * float(np.trapezoid(rising, up))  # about 2 eta of the work
    assert r[-1] == pytest.approx(0.0, abs=1e-9)  # back to rest: no reading left
    # rate-independent: the same path sampled at other times reads the same
    again = XelaSensor(layout, SILICONE)
    slow = [again.measure(1.0 * i, [taxel_contact(layout, 11, float(f))], Z3, I3).counts[11, 2]
            for i, f in enumerate(loads)]  # fmt: skip
    np.testing.assert_allclose(slow, r, rtol=1e-12)


def test_hysteresis_width_is_the_setting(layout: TaxelLayout) -> None:
    """At the turning point the branches differ by the factor (1 + eta) / (1 - eta)."""
    s = replace(SILICONE, stiffening=0.0, hysteresis=0.05)
    sensor = XelaSensor(layout, s)
    r = _normal_reading(sensor, layout, np.array([2.0, 1.0]))
    loading = XelaSensor(layout, s)
    r_up = _normal_reading(loading, layout, np.array([1.0]))
    # unloading from 2 N to 1 N: the play stays at 0.95 x 2 N = 1.9 N, clipped to 1.05 N
    assert r[1] / r_up[0] == pytest.approx(1.05 / 0.95, rel=1e-12)


def test_temperature_drift_is_slow_and_bounded(layout: TaxelLayout) -> None:
    s = replace(QUIET, temperature_std=1.5, temperature_time_constant=300.0, seed=4)
    sensor = XelaSensor(layout, s)
    temps = []
    for i in range(3000):  # 50 min at 1 sample/s
        sensor.measure(float(i), [], Z3, I3)
        temps.append(sensor.temperature)
    T = np.array(temps)
    assert np.all(np.abs(T) <= 3.0 * s.temperature_std + 1e-12)  # bounded
    # slow: about 0.12 K per second, correlated over minutes
    step = s.temperature_std * math.sqrt(1.0 - math.exp(-2.0 / s.temperature_time_constant))
    assert np.std(np.diff(T)) == pytest.approx(step, rel=0.1)
    assert np.corrcoef(T[:-60], T[60:])[0, 1] > 0.6
    assert 0.5 < np.std(T) < 3.0  # it does move
    # a large standard deviation hits the bound and stays within it
    wild = XelaSensor(layout, replace(s, temperature_std=2.0, temperature_time_constant=1.0))
    for i in range(500):
        wild.measure(float(i), [], Z3, I3)
        assert abs(wild.temperature) <= 6.0 + 1e-12


def test_temperature_changes_gain_and_offset_and_tare_removes_the_offset(
    layout: TaxelLayout,
) -> None:
    s = replace(QUIET, temperature_std=1.5, temperature_time_constant=5.0, seed=2)
    sensor = XelaSensor(layout, s)
    c = [taxel_contact(layout, 11, 1.0)]
    first = sensor.measure(0.0, c, Z3, I3).counts
    later = sensor.measure(20.0, c, Z3, I3).counts
    dT = sensor.temperature
    assert abs(dT - XelaSensor(layout, s).temperature) > 0.1  # it has moved
    assert not np.allclose(first, later)
    sensor.tare()
    empty = sensor.measure(20.0, [], Z3, I3).counts
    np.testing.assert_allclose(empty, 0.0, atol=1e-9)  # tared at this temperature
    ratio = (
        sensor.measure(20.0, c, Z3, I3).counts[11, 2]
        / XelaSensor(layout, replace(s, temperature_std=0.0)).measure(0.0, c, Z3, I3).counts[11, 2]
    )
    assert ratio == pytest.approx(1.0 + s.gain_tempco * dT, rel=1e-9)


def test_the_ideal_sensor_stays_linear_without_hysteresis_or_temperature(
    layout: TaxelLayout,
) -> None:
    """calibrated = True: unit gains, linear, no hysteresis, no temperature, whatever the
    silicone settings; its frames are those of the linear model with unit gains."""
    s = replace(TactileSensorSettings(), calibrated=True, seed=5)
    sensor = XelaSensor(layout, s)
    assert sensor.temperature == 0.0 and not sensor.stiffening.any()
    linear = XelaSensor(
        layout, replace(s, stiffening=0.0, hysteresis=0.0, temperature_std=0.0, gain_tempco=0.0)
    )
    for i, f in enumerate([0.5, 3.0, 1.0, 4.0, 0.2]):
        c = [taxel_contact(layout, 11, f, np.array([0.0, 0.1 * f, 0.0]))]
        np.testing.assert_array_equal(
            sensor.measure(0.1 * i, c, Z3, I3).counts, linear.measure(0.1 * i, c, Z3, I3).counts
        )
    quiet = XelaSensor(layout, replace(QUIET, calibrated=True, stiffening=0.2, hysteresis=0.1))
    a = quiet.ideal_counts([taxel_contact(layout, 12, 0.5)], Z3, I3)
    b = quiet.ideal_counts([taxel_contact(layout, 12, 2.0)], Z3, I3)
    np.testing.assert_allclose(b, 4 * a, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "field, value",
    [
        ("stiffening", -0.1),
        ("hysteresis", 0.5),
        ("hysteresis", -0.01),
        ("temperature_std", -1.0),
        ("temperature_time_constant", 0.0),
        ("offset_tempco", -1.0),
        ("gain_tempco", 1.0),
    ],
)
def test_bad_silicone_and_temperature_settings(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        kwargs: dict[str, Any] = {field: value}
        replace(TactileSensorSettings(), **kwargs)
