"""The safety chain between a controller and the motors: guard_torques (control/safety.py) fed
NaN, infinities, wrong shapes, non-numbers and over-limit torques, and the runner's path for a
controller that raises, returns NaN or asks for more than the motors give, in the closed
loop."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from qpfinger.control import build_controller
from qpfinger.control.controller import Controller
from qpfinger.control.safety import guard_torques
from qpfinger.experiments.metrics import episode_metrics
from qpfinger.scenario import parse_suite
from qpfinger.simulation.runner import run_episode
from qpfinger.types import Command, FingerLimits, Observation

TAU_MAX = np.array([0.31, 0.56, 0.375, 0.24])  # the index finger's [N m]
LIMITS = FingerLimits(TAU_MAX, -np.ones(4), np.ones(4), 10 * np.ones(4))
GRAVITY = np.array([0.01, -0.05, 0.02, 0.004])


def test_a_command_within_the_limits_is_sent_unchanged() -> None:
    tau = np.array([0.3, -0.5, 0.1, 0.0])
    out, verdict = guard_torques(tau, LIMITS, GRAVITY)
    assert verdict == "ok"
    np.testing.assert_array_equal(out, tau)


def test_over_limit_torques_are_clipped_to_the_limit_per_joint() -> None:
    tau = np.array([1.0, -2.0, 0.2, 0.2400001])
    out, verdict = guard_torques(tau, LIMITS, GRAVITY)
    assert verdict == "clipped"
    np.testing.assert_array_equal(out, [0.31, -0.56, 0.2, 0.24])


@pytest.mark.parametrize(
    "tau",
    [
        np.array([np.nan, 0.0, 0.0, 0.0]),
        np.array([0.0, np.inf, 0.0, 0.0]),
        np.array([0.0, 0.0, -np.inf, np.nan]),
        np.full(4, np.nan),
        np.zeros(3),  # another finger's length
        np.zeros(16),  # the whole hand's
        np.array([]),
        None,
        "0.1, 0.2",
        [0.1, "x", 0.0, 0.0],
        object(),
    ],
    ids=lambda v: type(v).__name__ + str(getattr(v, "shape", "")),
)
def test_an_unusable_command_sends_the_fallback(tau: Any) -> None:
    out, verdict = guard_torques(tau, LIMITS, GRAVITY)
    assert verdict == "nonfinite"
    np.testing.assert_array_equal(out, GRAVITY)


def test_the_fallback_itself_is_guarded() -> None:
    out, verdict = guard_torques(np.full(4, np.nan), LIMITS, np.array([1.0, np.nan, -1.0, 0.1]))
    assert verdict == "nonfinite"
    np.testing.assert_array_equal(out, [0.31, 0.0, -0.375, 0.1])


def test_a_bad_limit_allows_no_torque_on_its_joint() -> None:
    limits = FingerLimits(
        np.array([0.3, np.nan, 0.0, -1.0]), LIMITS.q_min, LIMITS.q_max, LIMITS.v_max
    )
    out, _ = guard_torques(np.array([0.1, 0.1, 0.1, 0.1]), limits, GRAVITY)
    np.testing.assert_array_equal(out, [0.1, 0.0, 0.0, 0.0])


@settings(max_examples=300, deadline=None)
@given(
    tau=hnp.arrays(
        np.float64,
        st.sampled_from([(4,), (3,), (5,)]),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    ),
    fallback=hnp.arrays(np.float64, (4,), elements=st.floats(allow_nan=True, allow_infinity=True)),
)
def test_whatever_comes_in_the_torques_are_finite_and_within_the_limits(
    tau: np.ndarray, fallback: np.ndarray
) -> None:
    out, verdict = guard_torques(tau, LIMITS, fallback)
    assert out.shape == (4,) and np.all(np.isfinite(out))
    assert np.all(np.abs(out) <= TAU_MAX)
    usable = tau.shape == (4,) and bool(np.all(np.isfinite(tau)))
    assert (verdict == "nonfinite") == (not usable)
    if usable:
        np.testing.assert_array_equal(out, np.clip(tau, -TAU_MAX, TAU_MAX))
        assert (verdict == "clipped") == bool(np.any(np.abs(tau) > TAU_MAX))


class _Misbehaving(Controller):
    """The paper's law, except in three windows of the direction phase: it raises, returns
    NaN, then asks for 10 times the torque limits (counted, to check the runner's counts)."""

    name = "misbehaving"

    def __init__(self) -> None:
        self.inner = build_controller("paper_proportional.toml")
        self.ticks = {"raise": 0, "nan": 0, "over": 0}

    def reset(self) -> None:
        self.inner.reset()
        self.ticks = dict.fromkeys(self.ticks, 0)

    def compute(self, obs: Observation) -> Command:
        cmd = self.inner.compute(obs)
        if 0.6 <= obs.t < 0.65:
            self.ticks["raise"] += 1
            raise RuntimeError("controller bug")
        if 0.7 <= obs.t < 0.75:
            self.ticks["nan"] += 1
            return Command(np.full(4, np.nan), cmd.info)
        if 0.8 <= obs.t < 0.85:
            self.ticks["over"] += 1
            return Command(10.0 * obs.limits.tau_max, cmd.info)
        return cmd


def test_the_runner_never_sends_what_a_misbehaving_controller_returns() -> None:
    scenario = parse_suite(
        {
            "scenario": [
                {
                    "name": "bad", "finger": "index", "duration": 1.0, "seed": 3,
                    "object": {"shape": "box", "size": [0.02, 0.02, 0.01], "friction": 0.8},
                    "approach": {"q_contact": [0.0, 0.6, 0.6, 0.5]},
                    "target": {"frame": "normal", "angle": 0.3},
                }
            ]
        }
    ).scenarios[0]  # fmt: skip
    controller = _Misbehaving()
    log = run_episode(scenario, controller)
    bad = controller.ticks
    assert min(bad.values()) >= 15  # 50 ms at 333 Hz each
    tau = log["tau"]
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= TAU_MAX)
    counts = log.meta["counts"]
    assert counts["nonfinite_commands"] == bad["raise"] + bad["nan"]
    assert counts["clipped_commands"] >= bad["over"]
    t = log["t"]
    over = (t >= 0.8) & (t < 0.85)
    np.testing.assert_array_equal(np.abs(tau[over]), np.broadcast_to(TAU_MAX, tau[over].shape))
    whats = {e["what"] for e in log.meta["fault_events"]}
    assert "nonfinite_command" in whats
    m = episode_metrics(log)
    assert not m.success and "non-finite commands" in m.failure_reason
    assert m.nonfinite_commands == bad["raise"] + bad["nan"]
