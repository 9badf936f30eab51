"""Property tests on every controller's compute(): arbitrary observations, garbage included,
give finite torques within the limits (or a clear qpfinger exception), never NaN."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpfinger.control import build_controller
from qpfinger.exceptions import QPFingerError
from qpfinger.types import (
    ContactEstimate,
    FingerKinematics,
    FingerLimits,
    Observation,
    Stability,
    TactileFrame,
)

EXAMPLES_PER_CONTROLLER = 5000  # x 2 controllers: >= 10,000 examples per run

CORRUPTIONS = ("none", "nan", "inf", "huge", "tiny", "zero", "negative")


def _corrupt(x: np.ndarray, mode: str, rng: np.random.Generator, share: float) -> np.ndarray:
    """Replace a random share of the entries of ``x`` by garbage of the given kind."""
    if mode == "none":
        return x
    mask = rng.random(x.shape) < share
    value = {
        "nan": np.nan,
        "inf": np.inf,
        "huge": 1e300,
        "tiny": 1e-300,
        "zero": 0.0,
        "negative": -1e3,
    }[mode]
    out = x.copy()
    out[mask] = value * rng.choice([-1.0, 1.0], size=int(mask.sum()))
    return out


@st.composite
def observations(draw: st.DrawFn) -> Observation:
    """Random observations: sane ones, and ones with NaN, Inf, absurd or zero entries in any
    field (numpy draws the numbers from a hypothesis seed: fast enough for 10,000 examples)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    modes = {
        k: draw(st.sampled_from(CORRUPTIONS))
        for k in ("kin", "lim", "contact", "target", "scalars", "frame")
    }
    share = draw(st.sampled_from([0.05, 0.3, 1.0]))

    def c(x: np.ndarray, key: str) -> np.ndarray:
        return _corrupt(x, modes[key], rng, share)

    A = rng.normal(size=(4, 4))
    kin = FingerKinematics(
        finger="index",
        q=c(rng.uniform(-0.5, 1.6, 4), "kin"),
        v=c(rng.normal(size=4), "kin"),
        M=c(A @ A.T * 1e-4 + 1e-5 * np.eye(4), "kin"),
        h=c(rng.normal(size=4) * 0.05, "kin"),
        g=c(rng.normal(size=4) * 0.05, "kin"),
        p_tip=c(rng.normal(size=3) * 0.1, "kin"),
        R_WE=np.eye(3),
        point_E=c(rng.normal(size=3) * 0.01, "kin"),
        p_point=c(rng.normal(size=3) * 0.1, "kin"),
        J_v=c(rng.normal(size=(3, 4)) * 0.05, "kin"),
        J_w=c(rng.normal(size=(3, 4)), "kin"),
        dJv_v=c(rng.normal(size=3), "kin"),
        dJw_v=c(rng.normal(size=3), "kin"),
    )
    lim = FingerLimits(
        tau_max=c(np.array([0.31, 0.56, 0.375, 0.24]), "lim"),
        q_min=np.full(4, -0.5),
        q_max=np.full(4, 1.6),
        v_max=np.full(4, 7.0),
    )
    contact = None
    if draw(st.booleans()):
        n = rng.normal(size=3)
        contact = ContactEstimate(
            valid=draw(st.booleans()),
            position_E=c(rng.normal(size=3) * 0.01, "contact"),
            R_EC=np.eye(3),
            force_C=c(rng.normal(size=3), "contact"),
            force_W=c(rng.normal(size=3), "contact"),
            normal_W=c(n / np.linalg.norm(n), "contact"),
        )
    frame = TactileFrame(
        float(rng.uniform(0, 10)), "index", c(rng.normal(size=(30, 3)) * 100, "frame")
    )
    y = int(draw(st.sampled_from([0, 1])))
    target = None if draw(st.booleans()) else c(rng.normal(size=3), "target")
    scalars = c(np.array([rng.uniform(0.1, 2.0), rng.uniform(0.2, 1.2)]), "scalars")
    return Observation(
        t=float(rng.uniform(0, 10)),
        finger="index",
        kinematics=kin,
        limits=lim,
        tactile=frame,
        contact=contact,
        stability=Stability(float(y), y),
        q_target=c(rng.uniform(-0.5, 1.6, 4), "kin"),
        desired_direction_W=target,
        normal_force_target=float(scalars[0]),
        friction_estimate=float(scalars[1]),
    )


@pytest.mark.parametrize("recipe", ["paper_proportional.toml", "qp_direction.toml"])
def test_compute_is_always_safe(recipe: str) -> None:
    controller = build_controller(recipe)

    @settings(
        max_examples=EXAMPLES_PER_CONTROLLER,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(obs=observations())
    def check(obs: Observation) -> None:
        try:
            cmd = controller.compute(obs)
        except QPFingerError:
            return  # a clear exception is allowed
        tau = np.asarray(cmd.tau, dtype=float)
        assert tau.shape == (4,)
        assert np.all(np.isfinite(tau))
        lim = np.asarray(obs.limits.tau_max, dtype=float)
        lim = np.where(np.isfinite(lim) & (lim > 0), lim, 0.0)
        assert np.all(np.abs(tau) <= lim + 1e-12)

    with np.errstate(all="ignore"):
        check()


def test_safe_torque_clips_replaces_and_reports() -> None:
    """Every kind of bad torque or limit gives finite torques within the limits."""
    from qpfinger.control.controller import safe_torque
    from qpfinger.types import FingerLimits

    lim = FingerLimits(np.array([0.5, 0.5, np.nan, -1.0]), np.zeros(4), np.ones(4), np.ones(4))
    tau, modified = safe_torque(np.array([0.2, -0.9, 0.1, 0.3]), lim)
    np.testing.assert_array_equal(tau, [0.2, -0.5, 0.0, 0.0])  # a bad limit allows nothing
    assert modified
    good = FingerLimits(np.full(4, 0.5), np.zeros(4), np.ones(4), np.ones(4))
    tau, modified = safe_torque(np.array([0.2, -0.1, 0.0, 0.5]), good)
    np.testing.assert_array_equal(tau, [0.2, -0.1, 0.0, 0.5])
    assert not modified
    tau, modified = safe_torque(np.array([np.nan, np.inf, -np.inf, 1e300]), good)
    np.testing.assert_array_equal(tau, [0.0, 0.0, 0.0, 0.5])
    assert modified
    for bad in (np.zeros(3), "torques", None, np.zeros(5)):
        tau, modified = safe_torque(bad, good)  # type: ignore[arg-type]
        np.testing.assert_array_equal(tau, np.zeros(4))
        assert modified
    # lists and strided views are accepted and converted
    tau, modified = safe_torque([0.1, 0.2, 0.3, 0.9], good)  # type: ignore[arg-type]
    np.testing.assert_array_equal(tau, [0.1, 0.2, 0.3, 0.5])
    assert modified
    tau, modified = safe_torque(np.arange(8.0)[::2] * 0.1, good)
    np.testing.assert_allclose(tau, [0.0, 0.2, 0.4, 0.5])
    assert modified
