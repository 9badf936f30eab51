"""The paper's law (qpfinger.control.paper_controller) against its equations, on ticks of the
real hand model (pinocchio through SyntheticFinger):

    y = 0:  tau = M(q) [Kp (q_target - q) - Kd qdot] + g(q)
    y = 1:  tau = g(q) + J_w^T K_theta theta r + J_n^T K_s n_W,   J_n = J_v ("linear") or J_w

with (theta, r) the angle and unit axis taking the measured direction onto the desired one,
recomputed here independently (atan2 of the cross and dot products), and its config errors.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from qpfinger.control.paper_controller import PaperController, PaperGains
from qpfinger.control.qp.synthetic import SyntheticFinger, SyntheticTick
from qpfinger.exceptions import ConfigError, UnknownNameError
from qpfinger.types import (
    FINGERS,
    ContactEstimate,
    FingerLimits,
    Observation,
    Stability,
    TactileFrame,
)

GAINS = PaperGains(kp=400.0, kd=40.0, k_theta=0.01, k_s=0.5)
THUMB = PaperGains(kp=300.0, kd=30.0, k_theta=0.02, k_s=0.7)


def _observation(
    tick: SyntheticTick, y: int, valid: bool = True, limits: FingerLimits | None = None
) -> Observation:
    kin = tick.kinematics
    contact = ContactEstimate(
        valid=valid,
        position_E=kin.point_E,
        R_EC=np.eye(3),
        force_C=np.array([0.0, 0.0, 1.0]),
        force_W=250.0 * tick.measured,  # counts: the law uses the direction only
        normal_W=tick.normal,
        active_taxels=8,
        total_signal=250.0,
    )
    return Observation(
        t=0.1,
        finger=kin.finger,
        kinematics=kin,
        limits=limits or tick.limits,
        tactile=TactileFrame(timestamp=0.1, finger=kin.finger, counts=np.zeros((30, 3))),
        contact=contact,
        stability=Stability(0.9 if y else 0.1, y),
        q_target=kin.q + np.array([0.1, -0.2, 0.15, 0.05]),
        desired_direction_W=tick.desired,
    )


def _wide(tick: SyntheticTick) -> FingerLimits:
    """The tick's limits with torque limits no command reaches (the law unclipped)."""
    lim = tick.limits
    return FingerLimits(np.full(4, 1e3), lim.q_min, lim.q_max, lim.v_max)


def _rotation(f: np.ndarray, f_d: np.ndarray) -> tuple[float, np.ndarray]:
    """theta [rad] and unit axis r of the rotation taking f's direction onto f_d's."""
    a, b = f / np.linalg.norm(f), f_d / np.linalg.norm(f_d)
    cross = np.cross(a, b)
    s = float(np.linalg.norm(cross))
    return math.atan2(s, float(a @ b)), cross / s


def _controller(normal_jacobian: str = "linear") -> PaperController:
    gains = {f: GAINS for f in FINGERS} | {"thumb": THUMB}
    return PaperController(gains, normal_jacobian)  # type: ignore[arg-type]


@pytest.mark.parametrize("finger", ["index", "thumb"])
@pytest.mark.parametrize("normal_jacobian", ["linear", "angular"])
def test_direction_phase_is_the_papers_equation(finger: str, normal_jacobian: str) -> None:
    synth = SyntheticFinger(finger, seed=5)
    c = _controller(normal_jacobian)
    gains = THUMB if finger == "thumb" else GAINS
    for _ in range(20):
        tick = synth.tick(measured_tilt=0.3, desired_tilt=0.05)
        kin = tick.kinematics
        cmd = c.compute(_observation(tick, y=1, limits=_wide(tick)))
        theta, r = _rotation(tick.measured, tick.desired)
        J_n = kin.J_v if normal_jacobian == "linear" else kin.J_w
        expected = (
            kin.g + kin.J_w.T @ (gains.k_theta * theta * r) + J_n.T @ (gains.k_s * tick.normal)
        )
        scale = float(np.abs(expected).max())
        assert cmd.info["phase"] == "direction"
        assert cmd.info["theta"] == pytest.approx(theta, rel=1e-9)
        np.testing.assert_allclose(cmd.tau, expected, rtol=1e-9, atol=1e-12 * scale)
    # the two normal Jacobians do give different torques (the option is not a no-op)
    tick = synth.tick(measured_tilt=0.3, desired_tilt=0.05)
    lin = _controller("linear").compute(_observation(tick, 1, limits=_wide(tick))).tau
    ang = _controller("angular").compute(_observation(tick, 1, limits=_wide(tick))).tau
    assert np.abs(lin - ang).max() > 1e-3 * np.abs(lin).max()


def test_approach_phase_is_the_pd_law_and_y_needs_a_valid_contact() -> None:
    synth = SyntheticFinger("index", seed=6)
    c = _controller()
    for y, valid in ((0, True), (1, False)):
        tick = synth.tick()
        kin = tick.kinematics
        obs = _observation(tick, y=y, valid=valid, limits=_wide(tick))
        cmd = c.compute(obs)
        expected = kin.M @ (GAINS.kp * (obs.q_target - kin.q) - GAINS.kd * kin.v) + kin.g
        assert cmd.info["phase"] == "approach"
        np.testing.assert_allclose(
            cmd.tau, expected, rtol=1e-12, atol=1e-12 * float(np.abs(expected).max())
        )


def test_the_command_is_clipped_to_the_torque_limits() -> None:
    synth = SyntheticFinger("index", seed=7)
    strong = PaperController({f: PaperGains(400.0, 40.0, 5.0, 50.0) for f in FINGERS})
    tick = synth.tick(measured_tilt=0.5, desired_tilt=0.0)
    unclipped = strong.compute(_observation(tick, 1, limits=_wide(tick))).tau
    lim = tick.limits.tau_max
    assert np.any(np.abs(unclipped) > lim)  # the law asks for more than the motors give
    cmd = strong.compute(_observation(tick, 1))
    assert cmd.info["clipped"] is True
    np.testing.assert_array_equal(cmd.tau, np.clip(unclipped, -lim, lim))


def _recipe(**over: Any) -> dict[str, Any]:
    r: dict[str, Any] = {
        "controller": "paper_proportional",
        "name": "p",
        "gains": {"default": {"kp": 400.0, "kd": 40.0, "k_theta": 0.01, "k_s": 0.5}},
    }
    r.update(over)
    return r


def test_recipe_gains_per_finger() -> None:
    r = _recipe()
    r["gains"]["thumb"] = {"k_theta": 0.02}  # per finger, the rest from default
    c = PaperController.from_recipe(r)
    assert c.gains["thumb"] == PaperGains(400.0, 40.0, 0.02, 0.5)
    assert c.gains["index"] == PaperGains(400.0, 40.0, 0.01, 0.5)
    assert c.describe()["normal_jacobian"] == "linear"
    assert PaperController.from_recipe(_recipe(normal_jacobian="angular")).normal_jacobian == (
        "angular"
    )


@pytest.mark.parametrize(
    ("change", "error", "message"),
    [
        ({"normal_jacobian": "diagonal"}, UnknownNameError, "valid: linear, angular"),
        ({"gain": 1.0}, ConfigError, "unknown keys ['gain']"),
        ({"gains": {"default": {"kp": 1.0, "kd": 1.0, "k_theta": 1.0}}}, ConfigError, "lack 'k_s'"),
        ({"gains": {"default": {"kp": 1, "kd": 1, "k_theta": 1, "k_s": 1, "ki": 1}}}, ConfigError,
         "unknown gains ['ki']"),
        ({"gains": {"default": {"kp": -1, "kd": 1, "k_theta": 1, "k_s": 1}}}, ConfigError,
         "finite and >= 0"),
        ({"gains": {"default": {"kp": math.nan, "kd": 1, "k_theta": 1, "k_s": 1}}}, ConfigError,
         "finite and >= 0"),
    ],
)  # fmt: skip
def test_recipe_errors_name_the_problem(change: dict, error: type, message: str) -> None:
    with pytest.raises(error) as exc:
        PaperController.from_recipe(_recipe(**change))
    assert message in str(exc.value)


def test_missing_fingers_and_garbage_observations() -> None:
    with pytest.raises(ConfigError, match="missing \\['thumb'\\]"):
        PaperController({f: GAINS for f in FINGERS if f != "thumb"})
    synth = SyntheticFinger("index", seed=8)
    tick = synth.tick()
    obs = _observation(tick, 1)
    bad = Observation(**{**obs.__dict__, "desired_direction_W": np.array([np.nan, 0.0, 1.0])})
    cmd = _controller().compute(bad)  # no target direction: the approach law, finite
    assert cmd.info["phase"] == "approach" and np.all(np.isfinite(cmd.tau))
    assert np.all(np.abs(cmd.tau) <= tick.limits.tau_max)
