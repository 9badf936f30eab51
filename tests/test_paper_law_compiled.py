"""The paper's law as compiled (:func:`qpfinger.control.paper_controller._paper_torques`)
against the formula written out in numpy, on random observations of both branches."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpfinger.control import build_controller
from qpfinger.control.controller import safe_torque
from qpfinger.geometry import rotation_between
from qpfinger.types import ContactEstimate, FingerKinematics, FingerLimits, Observation, Stability

LIMITS = FingerLimits(np.array([0.31, 0.56, 0.375, 0.24]), np.full(4, -0.5), np.full(4, 1.6),
                      np.full(4, 7.0))  # fmt: skip


def _observation(rng: np.random.Generator, y: int, valid: bool, target: bool) -> Observation:
    A = rng.normal(size=(4, 4))
    kin = FingerKinematics(
        "index", rng.uniform(-0.5, 1.6, 4), rng.normal(size=4), A @ A.T * 1e-4 + 1e-5 * np.eye(4),
        rng.normal(size=4) * 0.05, rng.normal(size=4) * 0.05, rng.normal(size=3) * 0.1, np.eye(3),
        rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.1, rng.normal(size=(3, 4)) * 0.05,
        rng.normal(size=(3, 4)), rng.normal(size=3), rng.normal(size=3),
    )  # fmt: skip
    n = rng.normal(size=3)
    contact = ContactEstimate(
        valid=valid, position_E=rng.normal(size=3) * 0.01, R_EC=np.eye(3),
        force_C=rng.normal(size=3), force_W=rng.normal(size=3), normal_W=n / np.linalg.norm(n),
    )  # fmt: skip
    return Observation(
        t=0.0, finger="index", kinematics=kin, limits=LIMITS, tactile=None, contact=contact,
        stability=Stability(float(y), y), q_target=rng.uniform(-0.5, 1.6, 4),
        desired_direction_W=rng.normal(size=3) if target else None,
        normal_force_target=1.0, friction_estimate=0.8,
    )  # fmt: skip


def _reference(obs: Observation, kp: float, kd: float, k_theta: float, k_s: float,
               jacobian: str) -> tuple[np.ndarray, str]:  # fmt: skip
    """tau = (1 - y) M (Kp e - Kd v) + g + y (J_w^T K_theta theta r + J_n^T K_s n)."""
    kin, c, f_d = obs.kinematics, obs.contact, obs.desired_direction_W
    if obs.stability.y == 1 and c is not None and c.valid and f_d is not None:
        _, theta, r = rotation_between(c.force_W, f_d)
        J_n = kin.J_v if jacobian == "linear" else kin.J_w
        tau = kin.g + kin.J_w.T @ (k_theta * theta * r) + J_n.T @ (k_s * c.normal_W)
        return tau, "direction"
    return kin.g + kin.M @ (kp * (obs.q_target - kin.q) - kd * kin.v), "approach"


@pytest.mark.parametrize("jacobian", ["linear", "angular"])
def test_compiled_law_is_the_formula(jacobian: str) -> None:
    controller = build_controller("paper_proportional.toml")
    controller.normal_jacobian = jacobian
    rng = np.random.default_rng(3)
    phases = set()
    for k in range(400):
        obs = _observation(rng, y=k % 2, valid=k % 3 != 0, target=k % 5 != 0)
        g = controller.gains["index"]
        tau_ref, phase = _reference(obs, g.kp, g.kd, g.k_theta, g.k_s, jacobian)
        cmd = controller.compute(obs)
        assert cmd.info["phase"] == phase
        expected, _ = safe_torque(tau_ref, LIMITS)
        scale = max(1.0, float(np.abs(tau_ref).max()))
        np.testing.assert_allclose(cmd.tau, expected, rtol=0, atol=1e-12 * scale)
        phases.add(phase)
    assert phases == {"approach", "direction"}


def test_non_finite_state_falls_back_and_a_wrong_shape_is_named() -> None:
    controller = build_controller("paper_proportional.toml")
    rng = np.random.default_rng(4)
    obs = _observation(rng, 1, True, True)
    obs.kinematics.M[1, 2] = np.nan
    cmd = controller.compute(obs)
    assert cmd.info == {"phase": "fallback", "fallback": "non-finite state"}
    assert np.all(cmd.tau == 0.0)
    obs = _observation(rng, 1, True, True)
    cmd = controller.compute(dataclasses.replace(obs, q_target=np.zeros(3)))
    assert cmd.info["phase"] == "fallback"
    assert "q_target must have shape (4,)" in cmd.info["fallback"]
    assert np.all(np.isfinite(cmd.tau))
