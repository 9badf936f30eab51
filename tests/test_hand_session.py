"""The shared loop of a real fingertip (``hand_loop``): raw counts, or a calibration file as
``qpfinger calibrate`` writes it, applied as in simulation."""

from __future__ import annotations

import numpy as np

from qpfinger.calibration import TactileCalibration
from qpfinger.control.factory import build_controller
from qpfinger.hand.hand_model import HandModel
from qpfinger.hardware.hand_session import hand_loop, warm_up
from qpfinger.loop import TargetSpec
from qpfinger.tactile import TaxelForceMap
from qpfinger.types import JointState, TactileFrame


def _pressed_frame(t: float) -> TactileFrame:
    counts = np.zeros((30, 3))
    counts[10:14, 2] = 400.0  # four taxels pressed along their normals
    return TactileFrame(t, "index", counts, t)


def test_hand_loop_applies_a_calibration_file(tmp_path):
    hand = HandModel()
    # a linear map, 1000 counts per newton on every axis (features 1, x, y, z; x = counts/1000)
    w = np.zeros((30, 3, 4))
    w[:, 0, 1] = w[:, 1, 2] = w[:, 2, 3] = 1.0
    path = TactileCalibration(TaxelForceMap("index", w, 1, 1000.0), "reference").save(
        tmp_path / "index.json"
    )
    q = hand.neutral()
    raw = hand_loop(hand, "index", build_controller("qp_direction"), TargetSpec(), q)
    cal = hand_loop(hand, "index", build_controller("qp_direction"), TargetSpec(), q,
                    calibration=path)  # fmt: skip
    assert not raw.finger("index").perception.estimator.in_newtons
    assert cal.finger("index").perception.estimator.in_newtons
    for loop in (raw, cal):
        warm_up(loop)
        tau = loop.tick(0.0, JointState(q, np.zeros(16), 0.0), {"index": _pressed_frame(0.0)})
        assert tau.shape == (16,) and np.all(np.isfinite(tau))
    f_raw = raw.observation["index"].contact.force_C  # type: ignore[index, union-attr]
    f_cal = cal.observation["index"].contact.force_C  # type: ignore[index, union-attr]
    np.testing.assert_allclose(np.linalg.norm(f_cal), np.linalg.norm(f_raw) / 1000.0, rtol=1e-9)
