"""Property tests of qpfinger.geometry: rpy, skew, axis-angle, rotation between two vectors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from qpfinger.exceptions import InputError
from qpfinger.geometry import (
    angle_between,
    any_perpendicular,
    axis_angle_to_matrix,
    frame_from_normal,
    matrix_to_axis_angle,
    matrix_to_rpy,
    rotation_between,
    rpy_to_matrix,
    skew,
    unit,
)

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(lambda t: np.array(t, dtype=float))
angle = st.floats(-math.pi, math.pi, allow_nan=False)
# lengths from tiny to large: "near-zero" vectors above the zero threshold must still work
scale = st.floats(1e-8, 1e4, allow_nan=False)
unit_vec = vec3.filter(lambda v: np.linalg.norm(v) > 1e-3).map(lambda v: v / np.linalg.norm(v))


def assert_rotation(R: np.ndarray, atol: float = 1e-9) -> None:
    assert R.shape == (3, 3)
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=atol)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=atol)


@given(vec3, vec3)
def test_skew_is_the_cross_product(w: np.ndarray, x: np.ndarray) -> None:
    S = skew(w)
    np.testing.assert_allclose(S @ x, np.cross(w, x), atol=1e-9 * (1 + np.abs(w).max() ** 2))
    np.testing.assert_array_equal(S, -S.T)


@given(angle, st.floats(-1.55, 1.55), angle)
def test_rpy_round_trip(roll: float, pitch: float, yaw: float) -> None:
    R = rpy_to_matrix(roll, pitch, yaw)
    assert_rotation(R)
    np.testing.assert_allclose(rpy_to_matrix(*matrix_to_rpy(R)), R, atol=1e-9)


def test_rpy_is_urdf_fixed_axis_convention() -> None:
    def rx(a: float) -> np.ndarray:
        return axis_angle_to_matrix(np.array([1.0, 0, 0]), a)

    def ry(a: float) -> np.ndarray:
        return axis_angle_to_matrix(np.array([0, 1.0, 0]), a)

    def rz(a: float) -> np.ndarray:
        return axis_angle_to_matrix(np.array([0, 0, 1.0]), a)

    np.testing.assert_allclose(
        rpy_to_matrix(0.1, -0.7, 2.0), rz(2.0) @ ry(-0.7) @ rx(0.1), atol=1e-12
    )


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
@given(roll=angle, yaw=angle)
def test_rpy_round_trip_at_gimbal_lock(pitch: float, roll: float, yaw: float) -> None:
    R = rpy_to_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(rpy_to_matrix(*matrix_to_rpy(R)), R, atol=1e-9)


@given(unit_vec, st.floats(0.0, math.pi))
def test_axis_angle_round_trip(r: np.ndarray, theta: float) -> None:
    R = axis_angle_to_matrix(r, theta)
    assert_rotation(R)
    r2, theta2 = matrix_to_axis_angle(R)
    assert 0.0 <= theta2 <= math.pi
    assert np.linalg.norm(r2) == pytest.approx(1.0, abs=1e-12)
    assert theta2 == pytest.approx(theta, abs=1e-9)
    np.testing.assert_allclose(axis_angle_to_matrix(r2, theta2), R, atol=1e-9)


@given(unit_vec, st.floats(0.0, 1e-3))
def test_axis_angle_round_trip_near_pi(r: np.ndarray, delta: float) -> None:
    """Near theta = pi the axis comes from the symmetric part; its sign must still be right."""
    R = axis_angle_to_matrix(r, math.pi - delta)
    r2, theta2 = matrix_to_axis_angle(R)
    np.testing.assert_allclose(axis_angle_to_matrix(r2, theta2), R, atol=1e-9)


@given(unit_vec, st.floats(-20.0, 20.0))
def test_axis_angle_of_any_angle_is_a_rotation(r: np.ndarray, a: float) -> None:
    R = axis_angle_to_matrix(r, a)
    assert_rotation(R)
    np.testing.assert_allclose(R @ r, r, atol=1e-9)  # the axis is fixed


def test_axis_angle_of_zero_axis_is_identity() -> None:
    np.testing.assert_array_equal(axis_angle_to_matrix(np.zeros(3), 1.0), np.eye(3))
    r, theta = matrix_to_axis_angle(np.eye(3))
    assert theta == 0.0
    assert np.linalg.norm(r) == pytest.approx(1.0)


def _check_rotation_between(f: np.ndarray, f_d: np.ndarray) -> None:
    R, theta, r = rotation_between(f, f_d)
    assert_rotation(R)
    assert 0.0 <= theta <= math.pi
    assert np.linalg.norm(r) == pytest.approx(1.0, abs=1e-12)
    u = f / np.linalg.norm(f)
    ud = f_d / np.linalg.norm(f_d)
    np.testing.assert_allclose(R @ u, ud, atol=1e-9)
    # (r, theta) is the axis-angle of R, and theta the angle between f and f_d
    np.testing.assert_allclose(axis_angle_to_matrix(r, theta), R, atol=1e-9)
    assert theta == pytest.approx(angle_between(f, f_d), abs=1e-9)
    # r is perpendicular to both directions (rotation in the plane of f and f_d)
    assert abs(r @ u) < 1e-9
    assert abs(r @ ud) < 1e-9 or theta < 1e-9 or math.pi - theta < 1e-9


@given(unit_vec, unit_vec, scale, scale)
def test_rotation_between_maps_f_onto_f_d(
    u: np.ndarray, ud: np.ndarray, a: float, b: float
) -> None:
    _check_rotation_between(a * u, b * ud)


@given(unit_vec, scale, scale, st.sampled_from([1.0, -1.0]), st.floats(0.0, 1e-6))
def test_rotation_between_parallel_and_anti_parallel(
    u: np.ndarray, a: float, b: float, sign: float, tilt: float
) -> None:
    """Exactly and nearly (anti-)parallel vectors, where s_theta ~ 0."""
    ud = sign * u + tilt * any_perpendicular(u)
    _check_rotation_between(a * u, b * ud)


def test_rotation_between_exact_cases() -> None:
    x = np.array([1.0, 0.0, 0.0])
    R, theta, r = rotation_between(x, 3.0 * x)
    np.testing.assert_array_equal(R, np.eye(3))
    assert theta == 0.0
    R, theta, r = rotation_between(x, -2.0 * x)
    assert theta == pytest.approx(math.pi)
    np.testing.assert_allclose(R @ x, -x, atol=1e-12)
    assert abs(r @ x) < 1e-12
    R, theta, r = rotation_between(x, np.array([0.0, 1.0, 0.0]))
    assert theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(r, [0.0, 0.0, 1.0], atol=1e-12)


@given(unit_vec, st.floats(0.0, 1e-10))
def test_rotation_between_zero_measured_force_is_identity(ud: np.ndarray, a: float) -> None:
    R, theta, r = rotation_between(a * np.array([0.3, -0.2, 0.9]), ud)
    np.testing.assert_array_equal(R, np.eye(3))
    assert theta == 0.0
    assert np.linalg.norm(r) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "f, f_d",
    [
        ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        ([1.0, 0.0, 0.0], [float("nan"), 0.0, 1.0]),
        ([float("inf"), 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([float("nan"), 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([1.0, 0.0], [0.0, 0.0, 1.0]),
    ],
)
def test_rotation_between_rejects_bad_input(f: list[float], f_d: list[float]) -> None:
    with pytest.raises(InputError) as info:
        rotation_between(np.array(f), np.array(f_d))
    assert "f_d" in str(info.value)


@given(vec3)
def test_any_perpendicular(v: np.ndarray) -> None:
    p = any_perpendicular(v)
    assert np.linalg.norm(p) == pytest.approx(1.0)
    assert abs(p @ v) <= 1e-9 * max(1.0, float(np.linalg.norm(v)))


@given(unit_vec, st.one_of(st.none(), vec3))
def test_frame_from_normal(n: np.ndarray, hint: np.ndarray | None) -> None:
    R = frame_from_normal(3.0 * n, hint)
    assert_rotation(R)
    np.testing.assert_allclose(R[:, 2], n, atol=1e-12)
    if hint is not None:
        h = hint - (hint @ n) * n
        assume(np.linalg.norm(h) > 1e-6)
        assert R[:, 0] @ h > 0.0  # o follows the hint's tangential part


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0], [float("nan"), 1.0, 0.0]])
def test_unit_and_frame_reject_zero_or_nan(bad: list[float]) -> None:
    with pytest.raises(InputError):
        unit(np.array(bad))
    with pytest.raises(InputError):
        frame_from_normal(np.array(bad))


@settings(max_examples=50)
@given(vec3, vec3)
def test_angle_between_symmetric_and_bounded(a: np.ndarray, b: np.ndarray) -> None:
    assume(np.linalg.norm(a) > 1e-6 and np.linalg.norm(b) > 1e-6)
    t = angle_between(a, b)
    assert 0.0 <= t <= math.pi
    assert t == pytest.approx(angle_between(b, a), abs=1e-12)
    assert math.isnan(angle_between(a, np.zeros(3)))
