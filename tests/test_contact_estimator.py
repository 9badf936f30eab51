"""Tests of qpfinger.tactile.contact_estimator: contact frame and pseudo-force from a frame."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from qpfinger.exceptions import InputError, UnknownNameError
from qpfinger.geometry import angle_between, rpy_to_matrix
from qpfinger.hand import HandDescription
from qpfinger.tactile import ContactEstimator, TactileSensorSettings, TaxelLayout, XelaSensor
from qpfinger.types import ContactEstimate, ContactPoint, TactileFrame

QUIET = TactileSensorSettings(offset_std=0.0, drift_std=0.0, noise_std=0.0, quantisation=0.0)


@pytest.fixture(scope="module")
def layout(hand_description: HandDescription) -> TaxelLayout:
    return TaxelLayout.load("index", description=hand_description)


@pytest.fixture(scope="module")
def thumb_layout(hand_description: HandDescription) -> TaxelLayout:
    return TaxelLayout.load("thumb", description=hand_description)


def frame_of(counts: np.ndarray, finger: str = "index") -> TactileFrame:
    return TactileFrame(timestamp=0.0, finger=finger, counts=counts, received=0.0)


def contact(layout: TaxelLayout, phi: float, s: float, f_n: float, f_t: np.ndarray) -> ContactPoint:
    assert layout.surface is not None
    p, n = layout.surface.from_chart(np.array([phi]), np.array([s]))
    t = f_t - (f_t @ n[0]) * n[0]
    return ContactPoint(
        position=p[0] - 3e-4 * n[0], normal=n[0], force=f_n * n[0] + t, slip_speed=0.0
    )


def check_estimate(e: ContactEstimate, R_WE: np.ndarray) -> None:
    """Invariants of every estimate, valid or not: finite, a rotation, consistent frames."""
    for a in (e.position_E, e.R_EC, e.force_C, e.force_W, e.normal_W):
        assert np.all(np.isfinite(a))
    np.testing.assert_allclose(e.R_EC.T @ e.R_EC, np.eye(3), atol=1e-9)
    assert np.linalg.det(e.R_EC) == pytest.approx(1.0)
    np.testing.assert_allclose(e.normal_W, R_WE @ e.R_EC[:, 2], atol=1e-9)
    np.testing.assert_allclose(e.force_W, R_WE @ e.R_EC @ e.force_C, atol=1e-9)


def test_all_zero_frame_is_invalid_not_nan(layout: TaxelLayout) -> None:
    est = ContactEstimator(layout)
    R = rpy_to_matrix(0.2, 0.4, -1.0)
    e = est.estimate(frame_of(np.zeros((30, 3))), R)
    assert not e.valid
    check_estimate(e, R)
    np.testing.assert_array_equal(e.force_W, 0.0)
    assert layout.surface is not None
    closest, _ = layout.surface.closest_point(e.position_E)
    np.testing.assert_allclose(closest, e.position_E, atol=1e-12)  # the pad centre, on the skin
    assert est.last_reason == "too little signal"


def test_saturated_frame_is_invalid(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout)
    est = ContactEstimator.from_sensor(sensor)
    k = 11
    assert layout.surface is not None
    phi, s = layout.surface.to_chart(layout.positions[k])
    frame = sensor.measure(
        0.0, [contact(layout, phi[0], s[0], 50.0, np.zeros(3))], np.zeros(3), np.eye(3)
    )
    assert np.abs(frame.counts).max() == sensor.settings.full_scale
    e = est.estimate(frame, np.eye(3))
    assert not e.valid
    check_estimate(e, np.eye(3))
    assert est.last_reason == "saturated"
    saturated = np.zeros((30, 3))
    saturated[:, 2] = 5000.0
    assert not est.estimate(frame_of(saturated), np.eye(3)).valid


def test_noise_only_frame_is_invalid(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout)
    est = ContactEstimator.from_sensor(sensor, calibrated=False)
    for i in range(50):
        e = est.estimate(sensor.measure(0.01 * i, [], np.zeros(3), np.eye(3)), np.eye(3))
        assert not e.valid
        check_estimate(e, np.eye(3))


def test_opposite_taxels_cancelling_is_invalid(layout: TaxelLayout) -> None:
    """Readings whose weighted normals cancel have no contact normal: invalid, not NaN."""
    lay = TaxelLayout(
        "index",
        np.array([[0, 0, 0.01], [0, 0, -0.01], [0.01, 0, 0]]),
        np.stack([np.eye(3), rpy_to_matrix(math.pi, 0, 0), np.eye(3)]),
    )
    est = ContactEstimator(lay, full_scale=None)
    counts = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 100.0], [0.0, 0.0, 0.0]])
    e = est.estimate(TactileFrame(0.0, "index", counts), np.eye(3))
    assert not e.valid
    check_estimate(e, np.eye(3))


def test_normalised_by_the_sum_of_weights(layout: TaxelLayout) -> None:
    """Two equal taxels: c is their midpoint (on the skin), not 30/2 times it (paper's mean)."""
    est = ContactEstimator(layout, project_to_surface=False)
    counts = np.zeros((30, 3))
    counts[[11, 12], 2] = 300.0
    e = est.estimate(frame_of(counts), np.eye(3))
    assert e.valid and e.active_taxels == 2
    np.testing.assert_allclose(e.position_E, layout.positions[[11, 12]].mean(axis=0), atol=1e-12)
    n = layout.normals[[11, 12]].sum(axis=0)
    np.testing.assert_allclose(e.R_EC[:, 2], n / np.linalg.norm(n), atol=1e-12)
    # pseudo-force: R_C^T sum_k R_k f_k, here along the mean normal
    np.testing.assert_allclose(e.force_C, [0.0, 0.0, float(np.linalg.norm(300 * n))], atol=1e-9)
    projected = ContactEstimator(layout).estimate(frame_of(counts), np.eye(3))
    assert layout.surface is not None
    np.testing.assert_allclose(
        layout.surface.closest_point(projected.position_E)[0], projected.position_E, atol=1e-12
    )
    assert np.linalg.norm(projected.position_E - e.position_E) < 0.5e-3


def test_scale_invariance_of_the_pose(layout: TaxelLayout) -> None:
    """Without the activity threshold, the pose does not depend on the force's magnitude."""
    sensor = XelaSensor(layout, QUIET)
    est = ContactEstimator(layout, activity_threshold=0.0)
    c = contact(layout, 0.2, 0.025, 1.0, np.array([0.0, 0.2, 0.3]))
    counts = sensor.ideal_counts([c], np.zeros(3), np.eye(3))
    a = est.estimate(frame_of(counts), np.eye(3))
    b = est.estimate(frame_of(3.0 * counts), np.eye(3))
    np.testing.assert_allclose(b.position_E, a.position_E, atol=1e-9)
    np.testing.assert_allclose(b.R_EC, a.R_EC, atol=1e-9)
    np.testing.assert_allclose(b.force_C, 3.0 * a.force_C, rtol=1e-9)


def _errors(
    layout: TaxelLayout,
    sensor_settings: TactileSensorSettings,
    phi: float,
    s: float,
    f_n: float,
    f_t: np.ndarray,
    R_WE: np.ndarray,
    calibrated: bool,
) -> tuple[float, float, float, ContactEstimate]:
    sensor = XelaSensor(layout, sensor_settings)
    est = ContactEstimator.from_sensor(sensor, calibrated=calibrated)
    c = contact(layout, phi, s, f_n, f_t)
    p_tip = np.array([0.05, -0.02, 0.1])
    cw = ContactPoint(p_tip + R_WE @ c.position, R_WE @ c.normal, R_WE @ c.force, 0.0)
    e = est.estimate(sensor.measure(0.0, [cw], p_tip, R_WE), R_WE)
    check_estimate(e, R_WE)
    assert layout.surface is not None
    truth, _ = layout.surface.closest_point(c.position)
    loc = float(np.linalg.norm(e.position_E - truth))
    return (
        loc,
        math.degrees(angle_between(e.normal_W, cw.normal)),
        math.degrees(angle_between(e.force_W, cw.force)),
        e,
    )


angles = st.floats(-math.pi, math.pi)


@settings(max_examples=60, deadline=None)
@given(
    phi=st.floats(-0.6, 0.6),
    s=st.floats(0.010, 0.034),
    f_n=st.floats(0.2, 2.0),
    t=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    rpy=st.tuples(angles, angles, angles),
)
def test_interior_contacts_are_located(
    layout: TaxelLayout,
    phi: float,
    s: float,
    f_n: float,
    t: tuple[float, float, float],
    rpy: tuple[float, float, float],
) -> None:
    """Inside the taxel array (|phi| <= 34 deg, one taxel pitch from the outer columns at
    48 deg; noise-free, calibrated): c within 1 mm, normal within 5 deg, force direction within
    1 deg, for any fingertip pose. The edges are measured by test_tactile_accuracy."""
    R = rpy_to_matrix(*rpy)
    loc, nrm, frc, e = _errors(
        layout, replace(QUIET, calibrated=True), phi, s, f_n, f_n * np.array(t), R, True
    )
    assert e.valid
    assert loc < 1.0e-3
    assert nrm < 5.0
    assert frc < 1.0


def thumb_bounds(f_n: float) -> tuple[float, float, float]:
    """The errors the thumb's estimate meets with the default noisy sensor and its true gains:
    (location [m], normal [deg], force direction [deg]) at normal force ``f_n`` [N].

    Measured over 2 x 40,000 uniform draws of the test's ranges (sensor seed 0, and 40 seeds)
    and a grid of the ranges' edges (phi 0, +-0.3, +-0.45, +-0.6 rad; s from 8 to 30 mm; every
    tangential corner of +-0.5 f_n; 6 sensor seeds; 31,500 estimates per load): noise-free,
    the location is within 1.2 mm and the normal within 5.6 deg at any load and the force
    direction is exact; the sensor's noise (2 counts per sample) and residual offsets
    (3 counts) add errors that scale with 1/f_n, as a fixed count error does against a
    signal of about 1000 counts/N. The largest errors found, at f_n = 0.2 / 0.5 / 1.2 / 2 N:
    location 2.78 / 1.71 / 1.46 / 1.31 mm, normal 13.3 / 8.2 / 7.0 / 6.3 deg, force direction
    9.45 / 3.76 / 1.41 / 0.99 deg (largest force error times f_n over all draws: 1.98 deg N).
    The bounds add about 25 % to that envelope: 1.4 mm + 0.4 mm N / f_n, 6.5 deg + 2 deg N /
    f_n and 2.5 deg N / f_n (at 0.2 N: 3.4 mm, 16.5 deg, 12.5 deg; at 2 N: 1.6 mm, 7.5 deg,
    1.25 deg). The former fixed bounds (1.5 mm, 8 deg, 5 deg) hold from about 1 N only.
    """
    return 1.4e-3 + 0.4e-3 / f_n, 6.5 + 2.0 / f_n, 2.5 / f_n


@settings(max_examples=30, deadline=None)
@given(
    phi=st.floats(-0.6, 0.6),
    s=st.floats(0.008, 0.030),
    f_n=st.floats(0.2, 2.0),
    t=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
)
# the light load of the report that found the fixed 5 deg bound too tight (5.15 deg)
@example(phi=-0.375, s=0.012360354620784015, f_n=0.203125, t=(0.4375, -0.25, 0.0))
# the largest location and normal errors of this sensor on the grid of the ranges' edges
@example(phi=0.6, s=0.008, f_n=0.2, t=(-0.5, -0.25, -0.25))
def test_thumb_with_default_noisy_sensor(
    thumb_layout: TaxelLayout, phi: float, s: float, f_n: float, t: tuple[float, float, float]
) -> None:
    """The thumb with the default noisy sensor and its true gains: location, normal and force
    direction within the load-dependent bounds of :func:`thumb_bounds`."""
    loc, nrm, frc, e = _errors(
        thumb_layout, TactileSensorSettings(), phi, s, f_n, f_n * np.array(t), np.eye(3), True
    )
    assert e.valid
    loc_bound, nrm_bound, frc_bound = thumb_bounds(f_n)
    assert loc < loc_bound and nrm < nrm_bound and frc < frc_bound, (loc, nrm, frc, f_n)


def test_uncalibrated_counts_bias_the_force_towards_the_tangent(layout: TaxelLayout) -> None:
    """Shear reads 1.5x more than normal: raw counts tilt the direction, the true gains fix it.

    With G_k = diag(g_s, g_s, g_n) and shares s_k = w_k F, the raw pseudo-force is
    sum_k R_k G_k R_k^T s_k = sum_k w_k (g_s F - (g_s - g_n) n_k (n_k . F)).
    """
    quiet = replace(
        QUIET, gain_spread=0.0, crosstalk=0.0, stiffening=0.0, hysteresis=0.0, temperature_std=0.0
    )  # the linear model, whose raw sum is the formula above
    f_t = np.array([0.0, 0.0, 0.5])
    _, _, raw, e_raw = _errors(layout, quiet, 0.0, 0.025, 1.0, f_t, np.eye(3), False)
    _, _, cal, _ = _errors(layout, quiet, 0.0, 0.025, 1.0, f_t, np.eye(3), True)
    assert cal < 0.2
    single_taxel = math.degrees(math.atan(1.5 * 0.5) - math.atan(0.5))  # 10.3 deg
    assert 0.8 * single_taxel < raw < 1.2 * single_taxel
    c = contact(layout, 0.0, 0.025, 1.0, f_t)
    sensor = XelaSensor(layout, quiet)
    w = sensor.force_shares([c], np.zeros(3), np.eye(3)) @ c.force / (c.force @ c.force)
    n = layout.normals
    g_s, g_n = quiet.gain_shear, quiet.gain_normal
    active = np.linalg.norm(sensor.ideal_counts([c], np.zeros(3), np.eye(3)), axis=1) > 15.0
    expected = (
        w[active, None] * (g_s * c.force - (g_s - g_n) * n[active] * (n[active] @ c.force)[:, None])
    ).sum(axis=0)
    np.testing.assert_allclose(e_raw.force_W, expected, rtol=1e-9, atol=1e-6)


def test_gain_forms_agree(layout: TaxelLayout) -> None:
    sensor = XelaSensor(layout, replace(QUIET, calibrated=True))
    c = contact(layout, -0.3, 0.02, 1.2, np.array([0.1, 0.0, 0.2]))
    frame = sensor.measure(0.0, [c], np.zeros(3), np.eye(3))
    g = sensor.settings.gain_normal
    a = ContactEstimator(layout, g).estimate(frame, np.eye(3))
    b = ContactEstimator(layout, np.full((30, 3), g)).estimate(frame, np.eye(3))
    m = ContactEstimator(layout, sensor.calibration_gains()).estimate(frame, np.eye(3))
    for x in (b, m):
        np.testing.assert_allclose(x.force_W, a.force_W, rtol=1e-9)
        np.testing.assert_allclose(x.position_E, a.position_E, atol=1e-12)
    # in Newtons: an interior contact's force is recovered
    np.testing.assert_allclose(a.force_W, c.force, rtol=0.15, atol=0.05)


def test_matrix_gains_match_an_independent_computation(layout: TaxelLayout) -> None:
    """The compiled estimate of an uncalibrated sensor with its true gain matrices equals the
    design's formulas written out with numpy, and an estimate does not change when the next
    one is computed (the estimator reuses its buffers, the estimates own their arrays)."""
    sensor = XelaSensor(layout)
    est = ContactEstimator.from_sensor(sensor)
    assert layout.surface is not None
    R = rpy_to_matrix(0.3, -0.7, 2.0)
    p_tip = np.array([0.02, 0.01, -0.03])
    estimates = []
    for i, (phi, s, f_n) in enumerate([(0.3, 0.022, 1.5), (-0.4, 0.012, 0.8), (0.0, 0.03, 2.5)]):
        c = contact(layout, phi, s, f_n, np.array([0.2, -0.3, 0.1]))
        cw = ContactPoint(p_tip + R @ c.position, R @ c.normal, R @ c.force, 0.0)
        frame = sensor.measure(0.01 * i, [cw], p_tip, R)
        e = est.estimate(frame, R)
        assert e.valid and est.last_reason == ""
        check_estimate(e, R)
        counts = frame.counts
        f = np.linalg.solve(sensor.gain_matrices, counts[:, :, None])[:, :, 0]
        active = np.linalg.norm(counts, axis=1) > est.activity_threshold
        w = np.linalg.norm(f, axis=1) * active
        centroid = w @ layout.positions / w.sum()
        mean_n = w @ layout.normals
        mean_n /= np.linalg.norm(mean_n)
        closest, skin_n = layout.surface.closest_point(centroid)
        n = skin_n if skin_n @ mean_n > 0.5 else mean_n
        hint = w @ layout.rotations[:, :, 0]
        o = hint - (hint @ n) * n
        o /= np.linalg.norm(o)
        R_EC = np.column_stack([o, np.cross(n, o), n])
        f_E = np.einsum("kij,kj->i", layout.rotations[active], f[active])
        assert e.active_taxels == int(active.sum())
        assert e.total_signal == pytest.approx(w.sum(), rel=1e-12)
        np.testing.assert_allclose(e.position_E, closest, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(e.R_EC, R_EC, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(e.force_C, R_EC.T @ f_E, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(e.force_W, R @ f_E, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(e.normal_W, R @ n, rtol=1e-12, atol=1e-12)
        estimates.append((e, [a.copy() for a in (e.position_E, e.R_EC, e.force_C, e.force_W)]))
    for e, kept in estimates:  # unchanged by the later estimates
        for a, b in zip((e.position_E, e.R_EC, e.force_C, e.force_W), kept, strict=True):
            np.testing.assert_array_equal(a, b)
    first, last = estimates[0][0], estimates[-1][0]
    assert not np.shares_memory(first.force_W, last.force_W)
    assert not np.allclose(first.position_E, last.position_E)


@pytest.mark.parametrize(
    "gains", [0.0, -1.0, np.ones((29, 3)), np.zeros((30, 3, 3)), np.full((30, 3), np.nan)]
)
def test_bad_gains(layout: TaxelLayout, gains: object) -> None:
    with pytest.raises(InputError, match="gain"):
        ContactEstimator(layout, gains)  # type: ignore[arg-type]


def test_bad_thresholds(layout: TaxelLayout) -> None:
    with pytest.raises(InputError):
        ContactEstimator(layout, min_active_taxels=0)
    with pytest.raises(InputError):
        ContactEstimator(layout, full_scale=0.0)


def test_bad_frames(layout: TaxelLayout) -> None:
    est = ContactEstimator(layout)
    with pytest.raises(InputError, match=r"shape \(30, 3\)"):
        est.estimate(frame_of(np.zeros((30, 2))), np.eye(3))
    with pytest.raises(InputError, match=r"shape \(30, 3\)"):
        est.estimate(frame_of(np.zeros(90)), np.eye(3))
    bad = np.zeros((30, 3))
    bad[4, 1] = np.nan
    bad[7, 2] = np.inf
    with pytest.raises(InputError, match=r"NaN or Inf \(taxels \[4, 7\]\)"):
        est.estimate(frame_of(bad), np.eye(3))
    with pytest.raises(UnknownNameError, match="valid: index, middle, ring, thumb"):
        est.estimate(frame_of(np.zeros((30, 3)), finger="pinky"), np.eye(3))
    with pytest.raises(InputError, match="thumb"):
        est.estimate(frame_of(np.zeros((30, 3)), finger="thumb"), np.eye(3))
    with pytest.raises(InputError, match="TactileFrame"):
        est.estimate(np.zeros((30, 3)), np.eye(3))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="R_WE"):
        est.estimate(frame_of(np.zeros((30, 3))), np.eye(2))
    with pytest.raises(InputError, match="R_WE"):
        est.estimate(frame_of(np.zeros((30, 3))), np.full((3, 3), np.nan))


def test_edge_share_tells_a_contact_beside_the_array(layout: TaxelLayout) -> None:
    """Along the pad's axis, from the centre past the proximal row: the edge share is 0 inside
    the array and rises to 1 as the load moves beyond its last row, where the magnitude reads
    ever lower (the load falls beside the taxels) - what the controller's force loop checks."""
    assert layout.surface is not None
    z_last = float(layout.positions[:, 2].min())
    shares, ratios = [], []
    for dz in (-0.012, -0.004, 0.0, 0.0015, 0.0025, 0.0035):  # past the last row: dz > 0
        sensor = XelaSensor(layout, replace(QUIET, calibrated=True))
        estimator = ContactEstimator.from_sensor(sensor)
        pos, nrm = layout.surface.closest_point(np.array([[0.012, 0.0, z_last - dz]]))
        force = -0.8 * nrm[0]
        point = ContactPoint(position=pos[0], normal=nrm[0], force=force, slip_speed=0.0)
        e = estimator.estimate(sensor.measure(0.0, [point], np.zeros(3), np.eye(3)), np.eye(3))
        assert e.valid
        shares.append(e.edge_share)
        ratios.append(np.linalg.norm(e.force_W) / 0.8)
    assert shares[0] == 0.0 and shares[1] < 0.5
    assert np.all(np.diff(shares) >= -1e-9) and shares[-1] > 0.95
    assert ratios[0] == pytest.approx(1.0, abs=0.05) and ratios[-1] < 0.6
    # an invalid estimate says nothing about the edge
    nothing = ContactEstimator(layout).estimate(frame_of(np.zeros((30, 3))), np.eye(3))
    assert not nothing.valid and nothing.edge_share == 0.0
