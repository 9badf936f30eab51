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


QP_EXAMPLES = 1000
ROTATION_CORRUPTIONS = ("scaled", "reflected", "random", "nan")
GROUPS = ("none", "R_WE", "R_EC", "limits", "kinematics", "contact", "target", "scalars")


def _corrupt_rotation(R: np.ndarray, mode: str, rng: np.random.Generator) -> np.ndarray:
    if mode == "scaled":
        return R * rng.uniform(0.5, 2.0)
    if mode == "reflected":
        return R @ np.diag([1.0, 1.0, -1.0])
    if mode == "random":
        return rng.normal(size=(3, 3))
    return np.full((3, 3), np.nan)


@st.composite
def direction_phase_observations(draw: st.DrawFn, synth: object) -> tuple[Observation, str]:
    """Observations of the real hand model (SyntheticFinger: pinocchio's M, h, g, J at a
    contact on the fingertip) in stable contact, still (the settle gate open), with a valid
    contact and a target, so that the QP is in its direction phase; in most examples one
    group of fields is corrupted: the rotations R_WE or R_EC, the limits (torque, position,
    velocity), the kinematics, the contact, the target or the scalars."""
    from qpfinger.control.qp.synthetic import SyntheticFinger

    assert isinstance(synth, SyntheticFinger)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    synth.rng = np.random.default_rng(seed)
    group = draw(st.sampled_from(GROUPS))
    mode = draw(st.sampled_from(CORRUPTIONS[1:]))
    share = draw(st.sampled_from([0.05, 0.3, 1.0]))
    q = synth.model.neutral()
    lo, hi = synth.q_min[synth.slice], synth.q_max[synth.slice]
    q[synth.slice] = lo + (hi - lo) * rng.uniform(0.2, 0.8, 4)
    v = np.zeros(16)
    v[synth.slice] = rng.normal(0.0, 1e-3, 4)  # still: the contact point moves < 0.1 mm/s
    tick = synth.tick(q=q, v=v, measured_tilt=rng.uniform(0.0, 0.4), desired_tilt=0.1)
    kin, lim = tick.kinematics, tick.limits

    def c(x: np.ndarray, key: str) -> np.ndarray:
        return _corrupt(np.asarray(x, dtype=float), mode if group == key else "none", rng, share)

    R_WE = _corrupt_rotation(kin.R_WE, draw(st.sampled_from(ROTATION_CORRUPTIONS)), rng)
    kin = FingerKinematics(
        finger=kin.finger, q=c(kin.q, "kinematics"), v=c(kin.v, "kinematics"),
        M=c(kin.M, "kinematics"), h=c(kin.h, "kinematics"), g=c(kin.g, "kinematics"),
        p_tip=kin.p_tip, R_WE=R_WE if group == "R_WE" else kin.R_WE, point_E=kin.point_E,
        p_point=c(kin.p_point, "kinematics"), J_v=c(kin.J_v, "kinematics"),
        J_w=c(kin.J_w, "kinematics"), dJv_v=c(kin.dJv_v, "kinematics"),
        dJw_v=c(kin.dJw_v, "kinematics"),
    )  # fmt: skip
    lim = FingerLimits(
        c(lim.tau_max, "limits"), c(lim.q_min, "limits"), c(lim.q_max, "limits"),
        c(lim.v_max, "limits"),
    )  # fmt: skip
    R_EC = np.eye(3)
    if group == "R_EC":
        R_EC = _corrupt_rotation(R_EC, draw(st.sampled_from(ROTATION_CORRUPTIONS)), rng)
    contact = ContactEstimate(
        valid=True,
        position_E=kin.point_E,
        R_EC=R_EC,
        force_C=c(np.array([0.0, 0.0, 1.0]), "contact"),
        force_W=c(0.5 * tick.measured, "contact"),
        normal_W=c(tick.normal, "contact"),
        active_taxels=8,
        total_signal=3.0,
        in_newtons=True,
    )
    scalars = c(np.array([tick.normal_force, tick.friction]), "scalars")
    obs = Observation(
        t=0.0,  # set by the test: time runs on from example to example
        finger=kin.finger,
        kinematics=kin,
        limits=lim,
        tactile=TactileFrame(0.0, kin.finger, np.zeros((30, 3))),
        contact=contact,
        stability=Stability(0.9, 1),
        q_target=tick.kinematics.q + 0.1,
        desired_direction_W=c(tick.desired, "target"),
        normal_force_target=float(scalars[0]),
        friction_estimate=float(scalars[1]),
    )
    return obs, group


def test_the_qp_is_safe_in_its_direction_phase_whatever_is_corrupted(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Most examples reach the QP's direction phase (measured: the count is printed and
    asserted), and there every corruption of one group of fields, rotations and limits
    included, still gives finite torques within the limits."""
    import dataclasses

    from qpfinger.control.qp.synthetic import SyntheticFinger

    controller = build_controller("qp_direction.toml")
    synth = SyntheticFinger("index", seed=0)
    phases: dict[str, dict[str, int]] = {g: {} for g in GROUPS}
    clock = [0.0]

    @settings(
        max_examples=QP_EXAMPLES,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(example=direction_phase_observations(synth))
    def check(example: tuple[Observation, str]) -> None:
        obs, group = example
        clock[0] += 0.003
        obs = dataclasses.replace(obs, t=clock[0])
        try:
            cmd = controller.compute(obs)
        except QPFingerError:
            phase = "exception"
        else:
            tau = np.asarray(cmd.tau, dtype=float)
            assert tau.shape == (4,) and np.all(np.isfinite(tau))
            lim = np.asarray(obs.limits.tau_max, dtype=float)
            lim = np.where(np.isfinite(lim) & (lim > 0), lim, 0.0)
            assert np.all(np.abs(tau) <= lim + 1e-12)
            phase = str(cmd.info.get("phase"))
        phases[group][phase] = phases[group].get(phase, 0) + 1

    with np.errstate(all="ignore"):
        check()
    total = sum(sum(p.values()) for p in phases.values())
    direction = sum(p.get("direction", 0) for p in phases.values())
    with capsys.disabled():
        print(f"\nQP direction phase in {direction} of {total} examples; by corrupted group:")
        for g, p in phases.items():
            print(f"  {g:<10} {dict(sorted(p.items()))}")
    assert total >= 0.9 * QP_EXAMPLES
    assert direction >= 0.5 * total, phases
    for g in ("none", "R_WE", "R_EC", "limits"):
        assert phases[g].get("direction", 0) >= 20, (g, phases[g])
