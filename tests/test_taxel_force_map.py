"""The per-taxel force map (qpfinger.tactile.taxel_force_map) and its use by the estimator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from qpfinger.exceptions import InputError, UnknownNameError
from qpfinger.hand import HandDescription
from qpfinger.tactile import (
    ContactEstimator,
    TactileSensorSettings,
    TaxelForceMap,
    TaxelLayout,
    XelaSensor,
)
from qpfinger.tactile.taxel_force_map import features, monomial_exponents, n_features
from qpfinger.types import ContactPoint, TactileFrame

I3, Z3 = np.eye(3), np.zeros(3)


@pytest.fixture(scope="module")
def layout(hand_description: HandDescription) -> TaxelLayout:
    return TaxelLayout.load("index", description=hand_description)


def _frame(layout: TaxelLayout, sensor: XelaSensor, f_n: float = 1.0) -> TactileFrame:
    assert layout.surface is not None
    p, n = layout.surface.from_chart(np.array([0.15]), np.array([0.024]))
    c = ContactPoint(p[0], n[0], f_n * n[0] + np.array([0.0, 0.1, 0.25]) * f_n, 0.0)
    return sensor.measure(0.0, [c], Z3, I3)


def _inverse_gain_map(sensor: XelaSensor, degree: int, scale: float = 1000.0) -> TaxelForceMap:
    W = np.zeros((sensor.layout.n_taxels, 3, n_features(degree)))
    W[:, :, 1:4] = np.linalg.inv(sensor.gain_matrices) * scale
    return TaxelForceMap(sensor.finger, W, degree, scale)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_features_are_the_monomials_in_their_documented_order(degree: int) -> None:
    rng = np.random.default_rng(degree)
    counts = rng.normal(0.0, 800.0, (4, 5, 3))
    phi = features(counts, degree, 1000.0)
    assert phi.shape == (4, 5, n_features(degree)) == (4, 5, len(monomial_exponents(degree)))
    x = counts / 1000.0
    want = np.stack([np.prod(x ** np.array(e), axis=-1) for e in monomial_exponents(degree)], -1)
    np.testing.assert_allclose(phi, want, rtol=1e-12, atol=1e-15)
    assert monomial_exponents(degree)[:4] == [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_a_map_of_the_inverse_gains_reads_like_the_gain_matrices(
    layout: TaxelLayout, degree: int
) -> None:
    """The compiled per-frame map equals the estimator's matrix-gain path when its weights
    are the inverse gains, and :meth:`TaxelForceMap.shares` equals G^-1 counts."""
    sensor = XelaSensor(layout, TactileSensorSettings(seed=3))
    frame = _frame(layout, sensor)
    fmap = _inverse_gain_map(sensor, degree)
    a = ContactEstimator(layout, force_map=fmap).estimate(frame, I3)
    b = ContactEstimator.from_sensor(sensor).estimate(frame, I3)
    assert a.valid and b.valid
    np.testing.assert_allclose(a.force_W, b.force_W, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.position_E, b.position_E, rtol=1e-12, atol=1e-15)
    shares = fmap.shares(frame.counts)
    want = np.linalg.solve(sensor.gain_matrices, frame.counts[:, :, None])[:, :, 0]
    np.testing.assert_allclose(shares, want, rtol=1e-10, atol=1e-12)
    assert ContactEstimator(layout, force_map=fmap).in_newtons


def test_the_map_applies_its_higher_terms(layout: TaxelLayout) -> None:
    """A quadratic term changes the force as the formula says (the kernel uses them all)."""
    sensor = XelaSensor(layout, TactileSensorSettings(seed=3))
    frame = _frame(layout, sensor)
    fmap = _inverse_gain_map(sensor, 2)
    W = fmap.weights.copy()
    W[:, 2, 9] = 0.05  # f_z += 0.05 x2^2 on every taxel
    est = ContactEstimator(layout, force_map=TaxelForceMap("index", W, 2, 1000.0))
    active = np.linalg.norm(frame.counts, axis=1) > est.activity_threshold
    extra = (0.05 * (frame.counts[active, 2] / 1000.0) ** 2)[:, None] * layout.normals[active]
    base = ContactEstimator(layout, force_map=fmap).estimate(frame, I3).force_W
    np.testing.assert_allclose(est.estimate(frame, I3).force_W, base + extra.sum(0), rtol=1e-10)


def test_a_map_that_predicts_non_finite_forces_gives_an_invalid_estimate(
    layout: TaxelLayout,
) -> None:
    sensor = XelaSensor(layout, TactileSensorSettings(seed=3))
    frame = _frame(layout, sensor)
    for W in (np.full((30, 3, 20), 1e300), np.full((30, 3, 20), 1e200)):
        est = ContactEstimator(layout, force_map=TaxelForceMap("index", W, 3, 1.0))
        e = est.estimate(frame, I3)
        assert not e.valid and est.last_reason == "calibration gave a non-finite force"
        for v in (e.force_W, e.force_C, e.position_E, e.normal_W, e.R_EC):
            assert np.isfinite(v).all()
        good = ContactEstimator(layout, force_map=_inverse_gain_map(sensor, 3))
        assert good.estimate(frame, I3).valid and good.last_reason == ""
    # NaN counts are still the frame's fault, not the map's
    bad = frame.counts.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InputError, match="NaN or Inf"):
        est.estimate(TactileFrame(0.0, "index", bad), I3)


def test_bad_maps(layout: TaxelLayout) -> None:
    W = np.zeros((30, 3, 10))
    with pytest.raises(InputError, match="degree"):
        TaxelForceMap("index", W, 4, 1000.0)
    with pytest.raises(InputError, match="shape"):
        TaxelForceMap("index", W, 3, 1000.0)
    with pytest.raises(InputError, match="scale"):
        TaxelForceMap("index", W, 2, 0.0)
    with pytest.raises(InputError, match="finite"):
        TaxelForceMap("index", np.full((30, 3, 10), np.nan), 2, 1000.0)
    with pytest.raises(UnknownNameError):
        TaxelForceMap("pinky", W, 2, 1000.0)
    with pytest.raises(InputError, match="finger 'ring'"):
        ContactEstimator(layout, force_map=TaxelForceMap("ring", W, 2, 1000.0))
    with pytest.raises(InputError, match="24 taxels"):
        ContactEstimator(layout, force_map=TaxelForceMap("index", W[:24], 2, 1000.0))
    with pytest.raises(InputError, match="not both"):
        ContactEstimator(layout, gains=1000.0, force_map=TaxelForceMap("index", W, 2, 1000.0))
    with pytest.raises(InputError, match="counts must end"):
        TaxelForceMap("index", W, 2, 1000.0).shares(np.zeros((29, 3)))


def test_the_ideal_sensor_is_unchanged_by_a_linear_map(layout: TaxelLayout) -> None:
    """A degree-1 map 1/g_n on the ideal sensor reads as its scalar gain (Newtons)."""
    s = replace(TactileSensorSettings(), calibrated=True, seed=2)
    sensor = XelaSensor(layout, s)
    frame = _frame(layout, sensor, 0.7)
    W = np.zeros((30, 3, 4))
    W[:, [0, 1, 2], [1, 2, 3]] = 1000.0 / s.gain_normal
    a = ContactEstimator(layout, force_map=TaxelForceMap("index", W, 1, 1000.0)).estimate(frame, I3)
    b = ContactEstimator(layout, s.gain_normal).estimate(frame, I3)
    np.testing.assert_allclose(a.force_W, b.force_W, rtol=1e-12)
