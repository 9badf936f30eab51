"""HandModel: per-finger terms, Jacobians against finite differences, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpfinger.exceptions import DataFileError, InputError, ModelError, UnknownNameError
from qpfinger.hand import HandDescription, HandModel
from qpfinger.types import FINGERS


def test_finger_blocks_match_full_model(hand_model: HandModel) -> None:
    rng = np.random.default_rng(1)
    q = hand_model.random_configuration(rng)
    v = rng.uniform(-1, 1, 16)
    hand_model.update(q, v)
    M = hand_model.mass_matrix()
    for f in FINGERS:
        s = hand_model.description.finger_slice(f)
        kin = hand_model.finger_kinematics(f)
        np.testing.assert_allclose(kin.M, M[s, s], rtol=1e-12, atol=1e-12 * np.abs(M).max())
        h = hand_model.nonlinear_torques()
        np.testing.assert_allclose(kin.h, h[s], rtol=1e-12, atol=1e-12 * np.abs(h).max())
        g = hand_model.gravity_torques()
        np.testing.assert_allclose(kin.g, g[s], rtol=1e-12, atol=1e-12 * np.abs(g).max())
        # fingers are independent chains on a fixed palm: M is block diagonal
        other = np.delete(np.arange(16), np.arange(16)[s])
        assert np.abs(M[np.ix_(np.arange(16)[s], other)]).max() < 1e-12 * np.abs(M).max()
        assert np.all(np.linalg.eigvalsh(kin.M) > 0)


def test_armature_is_on_the_diagonal(hand_model: HandModel) -> None:
    hand_model.update(hand_model.neutral(), np.zeros(16))
    model = pin.buildModelFromUrdf(str(hand_model.description.urdf_path))
    data = model.createData()
    M0 = pin.crba(model, data, hand_model.to_pinocchio(hand_model.neutral()))
    M0 = np.triu(M0) + np.triu(M0, 1).T
    diff = hand_model.mass_matrix() - M0[np.ix_(hand_model.idx_v, hand_model.idx_v)]
    np.testing.assert_allclose(np.diag(diff), hand_model.description.armature, rtol=1e-9)


@pytest.mark.parametrize("finger", FINGERS)
def test_point_jacobian_and_drift_against_finite_differences(
    hand_model: HandModel, finger: str
) -> None:
    rng = np.random.default_rng(FINGERS.index(finger))
    q = hand_model.random_configuration(rng)
    v = np.zeros(16)
    s = hand_model.description.finger_slice(finger)
    v[s] = rng.uniform(-1, 1, 4)
    point = np.array([0.012, 0.003, -0.006])
    hand_model.update(q, v)
    kin = hand_model.finger_kinematics(finger, point)

    def point_at(qq: np.ndarray) -> np.ndarray:
        hand_model.update(qq, np.zeros(16))
        p, R = hand_model.tip_pose(finger)
        return p + R @ point

    eps = 1e-7
    J_fd = np.zeros((3, 4))
    for i in range(4):
        dq = np.zeros(16)
        dq[s.start + i] = eps
        J_fd[:, i] = (point_at(q + dq) - point_at(q - dq)) / (2 * eps)
    np.testing.assert_allclose(kin.J_v, J_fd, atol=1e-7)
    np.testing.assert_allclose(kin.p_point, point_at(q), atol=1e-12)
    # drift: d/dt (J v) at constant v equals the second derivative of the point along q + t v
    h = 1e-4
    acc_fd = (point_at(q + h * v) - 2 * point_at(q) + point_at(q - h * v)) / h**2
    np.testing.assert_allclose(kin.dJv_v, acc_fd, atol=1e-5)


def test_bad_inputs_raise_clear_errors(hand_model: HandModel, tmp_path) -> None:
    with pytest.raises(InputError, match="shape"):
        hand_model.update(np.zeros(15), np.zeros(16))
    with pytest.raises(InputError, match="NaN"):
        hand_model.update(np.full(16, np.nan), np.zeros(16))
    with pytest.raises(UnknownNameError, match="index, middle, ring, thumb"):
        hand_model.finger_kinematics("pinky")
    with pytest.raises(InputError, match="joint limits"):
        hand_model.check_configuration(np.full(16, 3.0))
    with pytest.raises(DataFileError):
        HandDescription.load(tmp_path / "missing.toml")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot>")
    toml = tmp_path / "hand.toml"
    src = (hand_model.description.urdf_path.parent / "allegro_right_xela.toml").read_text()
    toml.write_text(src.replace('urdf = "allegro_right_xela.urdf"', 'urdf = "broken.urdf"'))
    with pytest.raises(ModelError, match="URDF"):
        HandModel.load(toml)


def test_finger_models_match_the_whole_hand_model(hand_model: HandModel) -> None:
    """The per-finger 4-joint models give the 16-joint model's frame, Jacobian and drift."""
    rng = np.random.default_rng(7)
    model = hand_model.model
    data = model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for _ in range(20):
        q = hand_model.random_configuration(rng)
        v = rng.uniform(-2, 2, 16)
        hand_model.update(q, v)
        qp = hand_model.to_pinocchio(q)
        vp = np.zeros(model.nv)
        vp[hand_model.idx_v] = v
        pin.forwardKinematics(model, data, qp, vp, np.zeros(model.nv))
        pin.computeJointJacobians(model, data, qp)
        pin.updateFramePlacements(model, data)
        for f in FINGERS:
            fid = hand_model.tip_frame_id[f]
            cols = hand_model.idx_v[hand_model.description.finger_slice(f)]
            kin = hand_model.finger_kinematics(f)
            J6 = pin.getFrameJacobian(model, data, fid, lwa)[:, cols]
            acc = pin.getFrameClassicalAcceleration(model, data, fid, lwa)
            # the finger's own model against the whole hand's: two computations, compared at
            # 1e-12 of each quantity's scale (what their rounding can guarantee on any CPU)
            for got, want in (
                (kin.p_tip, data.oMf[fid].translation),
                (kin.R_WE, data.oMf[fid].rotation),
                (kin.J_v, J6[:3]),
                (kin.J_w, J6[3:]),
                (kin.dJv_v, acc.linear),
                (kin.dJw_v, acc.angular),
            ):
                scale = max(float(np.abs(want).max()), 1e-3)
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale)
            p, _ = hand_model.tip_pose(f)
            np.testing.assert_array_equal(p, kin.p_tip)


def test_kinematics_of_a_tick_do_not_change_at_the_next_update(hand_model: HandModel) -> None:
    rng = np.random.default_rng(3)
    hand_model.update(hand_model.random_configuration(rng), rng.uniform(-1, 1, 16))
    kin = hand_model.finger_kinematics("index", np.array([0.0, 0.002, 0.012]))
    before = {
        k: np.array(getattr(kin, k), copy=True) for k in kin.__dataclass_fields__ if k != "finger"
    }
    hand_model.update(hand_model.random_configuration(rng), rng.uniform(-1, 1, 16))
    hand_model.finger_kinematics("index", np.array([0.001, 0.0, 0.01]))
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(kin, name), value, err_msg=name)


def test_finger_models_follow_a_custom_gravity() -> None:
    """The per-finger models inherit the hand's gravity (a hand mounted sideways)."""
    sideways = HandModel(gravity=np.array([9.81, 0.0, 0.0]))
    sideways.update(sideways.neutral(), np.zeros(16))
    upright = HandModel()
    upright.update(upright.neutral(), np.zeros(16))
    for f in FINGERS:
        s = sideways.description.finger_slice(f)
        g = sideways.finger_kinematics(f).g
        want = sideways.gravity_torques()[s]
        np.testing.assert_allclose(g, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        assert np.abs(g - upright.finger_kinematics(f).g).max() > 1e-4
