"""Tests of the QP controller: phases, clamped targets, solver failures, garbage inputs."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpfinger.control.qp import QPController, load_recipe
from qpfinger.control.qp.synthetic import SyntheticFinger, SyntheticTick, tilted
from qpfinger.types import (
    ContactEstimate,
    FingerKinematics,
    Observation,
    Stability,
    TactileFrame,
)

ALPHA_MAX = math.atan(0.8 - 0.1)  # friction estimate 0.8 minus the recipe's margin 0.1


@pytest.fixture(scope="module")
def finger() -> SyntheticFinger:
    return SyntheticFinger("index", seed=21)


def make_controller(recipe: str = "qp_direction.toml", settle: bool = False) -> QPController:
    """The controller of a shipped recipe; without ``settle`` the settle gate is off, so that
    the random joint velocities of the synthetic ticks do not delay the direction phase
    (the gate has its own test)."""
    r = load_recipe(recipe)
    if not settle:
        r.setdefault("contact", {})["settle_speed"] = 0.0
    return QPController.from_recipe(r)


@pytest.fixture()
def controller() -> QPController:
    return make_controller()


def observation(
    tick: SyntheticTick,
    t: float = 0.0,
    y: int = 1,
    desired: np.ndarray | str | None = "tick",
    valid: bool = True,
    normal_force: float | None = None,
    q_target: np.ndarray | None = None,
) -> Observation:
    kin = tick.kinematics
    contact = ContactEstimate(
        valid=valid,
        position_E=kin.point_E,
        R_EC=np.eye(3),
        force_C=np.array([0.0, 0.0, 1.0]),
        force_W=3.0 * tick.measured,  # pseudo-force: any scale
        normal_W=tick.normal,
        active_taxels=8,
        total_signal=3.0,
    )
    return Observation(
        t=t,
        finger=kin.finger,
        kinematics=kin,
        limits=tick.limits,
        tactile=TactileFrame(timestamp=t, finger=kin.finger, counts=np.zeros((30, 3))),
        contact=contact,
        stability=Stability(0.9 if y else 0.1, y),
        q_target=kin.q + 0.2 if q_target is None else q_target,
        desired_direction_W=tick.desired if isinstance(desired, str) else desired,
        normal_force_target=tick.normal_force if normal_force is None else normal_force,
        friction_estimate=tick.friction,
    )


def lam_of(controller: QPController) -> np.ndarray:
    assert controller.last_solution is not None
    return controller.last_solution.x[controller.force_slice]


def angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))


def test_approach_phase_is_pd_with_gravity_compensation(controller, finger) -> None:
    tick = finger.tick()
    kin = tick.kinematics
    cmd = controller.compute(observation(tick, y=0))
    assert cmd.info["phase"] == "approach"
    # touching (a valid contact estimate): the inertia-scaled PD with gravity compensation
    expected = kin.M @ (400.0 * 0.2 * np.ones(4) - 40.0 * kin.v) + kin.g
    np.testing.assert_allclose(
        cmd.tau, np.clip(expected, -tick.limits.tau_max, tick.limits.tau_max)
    )
    # a stable classification without a valid contact estimate does not start the QP; in free
    # motion the stiffness floor acts on the error capped at floor_error_limit (0.2 rad here:
    # 0.1) and the damping floor on the velocity
    cmd = controller.compute(observation(tick, y=1, valid=False))
    assert cmd.info["phase"] == "approach"
    free = expected + 0.2 * 0.1 * np.ones(4) - 0.005 * kin.v
    np.testing.assert_allclose(cmd.tau, np.clip(free, -tick.limits.tau_max, tick.limits.tau_max))


def test_direction_phase_starts_on_stable_contact_and_records_anchor(controller, finger) -> None:
    tick = finger.tick(measured_tilt=0.2, desired_tilt=0.3)
    cmd = controller.compute(observation(tick))
    assert cmd.info["phase"] == "direction" and cmd.info["phase_change"] == "direction"
    np.testing.assert_allclose(controller.contact.anchor, tick.kinematics.p_point)
    np.testing.assert_allclose(controller._first_direction, tick.measured)
    assert "fallback" not in cmd.info and cmd.info["target_clamped"] is False
    assert cmd.info["theta"] == pytest.approx(angle(tick.measured, tick.desired))


def test_feasible_target_is_tracked_by_the_force(controller, finger) -> None:
    for _ in range(20):
        controller.reset()
        tick = finger.tick(desired_tilt=float(finger.rng.uniform(0.0, ALPHA_MAX - 0.02)))
        tick = dataclasses.replace(tick, measured=tick.desired)  # no measured error
        cmd = controller.compute(observation(tick))
        assert "fallback" not in cmd.info and not cmd.info["target_clamped"]
        lam = lam_of(controller)
        assert angle(lam, tick.desired) < 1e-4
        assert lam @ tick.normal == pytest.approx(tick.normal_force, rel=1e-4)
        assert np.all(np.abs(cmd.tau) <= tick.limits.tau_max)


@pytest.mark.parametrize("name", ["index", "thumb"])
def test_infeasible_target_is_clamped_to_the_cone_boundary(name: str) -> None:
    controller = make_controller()
    f = SyntheticFinger(name, seed=22)
    for k in range(20):
        controller.reset()
        tilt = float(f.rng.uniform(ALPHA_MAX + 0.05, math.pi))
        tick = f.tick(desired_tilt=tilt, measured_tilt=0.1)
        cmd = controller.compute(observation(tick))
        assert cmd.info["target_clamped"] is True, k
        assert "fallback" not in cmd.info
        lam = lam_of(controller)
        n, d = tick.normal, tick.desired
        # the force sits on the boundary of the margin cone, in the plane of (n, desired),
        # on the desired side: the closest feasible direction
        assert angle(lam, n) == pytest.approx(ALPHA_MAX, abs=2e-3)
        assert abs(np.cross(n, d) @ lam) / np.linalg.norm(lam) < 2e-3
        assert (lam - (lam @ n) * n) @ (d - (d @ n) * n) > 0.0
        closest = tilted(n, ALPHA_MAX, 0.0)  # any boundary direction: compare to the best one
        best = max(
            (tilted(n, ALPHA_MAX, phi) for phi in np.linspace(0, 2 * math.pi, 361)),
            key=lambda c: float(c @ d),
        )
        assert angle(lam, best) < 0.02, closest
        assert lam @ n >= 0.5 * tick.normal_force - 1e-6  # the contact is kept
        assert np.all(np.abs(cmd.tau) <= tick.limits.tau_max)
        assert cmd.info["theta_desired"] >= cmd.info["theta"] - 1e-12


def test_no_solution_falls_back_safely_and_retries(controller, finger) -> None:
    tick = finger.tick(measured_tilt=0.1, desired_tilt=0.2)
    assert "fallback" not in controller.compute(observation(tick)).info
    # 100 N of normal force cannot be produced within the torque limits: no solution
    cmd = controller.compute(observation(tick, t=0.003, normal_force=100.0))
    assert cmd.info["fallback"].startswith("daqp_warm")
    assert cmd.info["fallback_count"] == 1 and cmd.info["solver_failures"] == 1
    kin = tick.kinematics
    push = kin.g + kin.J_v.T @ (0.3 * tick.normal)
    np.testing.assert_allclose(cmd.tau, np.clip(push, -tick.limits.tau_max, tick.limits.tau_max))
    assert np.all(np.isfinite(cmd.tau)) and np.all(np.abs(cmd.tau) <= tick.limits.tau_max)
    assert cmd.info["phase"] == "fallback" and cmd.info["solver_failure"] is True
    assert controller.phase == "direction"  # the contact is kept, the QP is tried again
    cmd = controller.compute(observation(tick, t=0.006, normal_force=100.0))
    assert cmd.info["fallback_count"] == 2
    cmd = controller.compute(observation(tick, t=0.009))
    assert "fallback" not in cmd.info
    assert cmd.info["fallback_count"] == 2 and cmd.info["solver_failures"] == 2
    assert lam_of(controller) @ tick.normal == pytest.approx(tick.normal_force, rel=1e-4)


def test_injected_solver_failure_takes_the_real_failure_path(controller, finger) -> None:
    """``inject_solver_failure`` (the closed loop's solver fault) behaves exactly as a solver
    that raised NoSolutionFound: counted, fallback command, ``info["solver_failure"]``."""
    assert controller.inject_solver_failure is False
    tick = finger.tick(measured_tilt=0.1, desired_tilt=0.2)
    assert "fallback" not in controller.compute(observation(tick)).info
    real = make_controller()
    real.compute(observation(tick))
    controller.inject_solver_failure = True
    cmds = [controller.compute(observation(tick, t=0.003 * (k + 1))) for k in range(3)]
    # the reference: a problem without solution (100 N cannot be reached within the limits)
    ref = real.compute(observation(tick, t=0.003, normal_force=100.0))
    for k, cmd in enumerate(cmds):
        assert cmd.info["phase"] == "fallback" and cmd.info["solver_failure"] is True
        assert cmd.info["fallback"] == "daqp_warm: injected"
        assert cmd.info["solver_status"] == "injected"
        assert cmd.info["solver_failures"] == k + 1 and cmd.info["fallback_count"] == k + 1
        assert cmd.info["fallback_torque"] == ref.info["fallback_torque"]
        np.testing.assert_allclose(cmd.tau, ref.tau)
        assert set(ref.info) - {"solver_status", "fallback"} <= set(cmd.info)
    assert controller.last_solution is None and controller.phase == "direction"
    controller.inject_solver_failure = False
    cmd = controller.compute(observation(tick, t=0.012))
    assert "fallback" not in cmd.info and cmd.info["solver_failures"] == 3
    assert lam_of(controller) @ tick.normal == pytest.approx(tick.normal_force, rel=1e-4)
    # in the approach phase there is no QP to fail
    fresh = make_controller()
    fresh.inject_solver_failure = True
    assert fresh.compute(observation(tick, y=0)).info["phase"] == "approach"


def test_direction_phase_waits_until_the_contact_stops_sliding(finger) -> None:
    """Stable but still sliding (the classifier lags an impact): the approach goes on until
    the contact point's tangential speed (J_c v, joint encoders) is below ``settle_speed``, or
    ``settle_timeout`` after the first stable classification."""
    c = make_controller(settle=True)
    assert c.settle_speed == pytest.approx(8e-4) and c.settle_timeout == pytest.approx(0.3)
    rest = finger.tick(v=np.zeros(16), measured_tilt=0.1, desired_tilt=0.2)
    kin = rest.kinematics
    # a joint velocity that slides the contact point along the surface at 5 mm/s
    n = rest.normal
    tangent = np.cross(n, [1.0, 0.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    v4 = np.linalg.lstsq(kin.J_v, 0.005 * tangent, rcond=None)[0]
    sliding = dataclasses.replace(rest, kinematics=dataclasses.replace(kin, v=v4))
    vc = sliding.kinematics.J_v @ sliding.kinematics.v
    assert np.linalg.norm(vc - (vc @ n) * n) > 1e-3
    cmd = c.compute(observation(sliding, t=0.0))
    assert cmd.info["phase"] == "approach" and cmd.info["settling"] > 8e-4
    cmd = c.compute(observation(sliding, t=0.1))
    assert cmd.info["phase"] == "approach"
    # an unstable tick does not restart the timeout, and y = 0 never starts the QP
    assert c.compute(observation(sliding, t=0.2, y=0)).info["phase"] == "approach"
    cmd = c.compute(observation(sliding, t=0.31))
    assert cmd.info["phase"] == "direction" and cmd.info["phase_change"] == "direction"
    # at rest: at once
    c2 = make_controller(settle=True)
    cmd = c2.compute(observation(rest, t=0.0))
    assert cmd.info["phase"] == "direction" and "settling" not in cmd.info


def test_contact_loss_returns_to_approach(controller, finger) -> None:
    tick = finger.tick()
    controller.compute(observation(tick))
    for k in range(5):  # lost_ticks = 5: the QP holds on with the last normal
        cmd = controller.compute(observation(tick, t=0.003 * (k + 1), valid=False))
        assert cmd.info["phase"] == "direction" and "fallback" not in cmd.info
    cmd = controller.compute(observation(tick, t=0.02, valid=False))
    assert cmd.info["phase"] == "approach" and cmd.info["phase_change"] == "approach"


def test_missing_desired_direction_holds_the_first_stable_direction(controller, finger) -> None:
    tick = finger.tick(measured_tilt=0.25)
    cmd = controller.compute(observation(tick, desired=None))
    assert cmd.info["theta"] == pytest.approx(0.0, abs=1e-12)
    assert angle(lam_of(controller), tick.measured) < 1e-4
    # a zero desired vector is also replaced (and reported)
    cmd = controller.compute(observation(tick, t=0.003, desired=np.zeros(3)))
    assert cmd.info["target_invalid"] is True and "fallback" not in cmd.info


def test_measured_error_is_integrated(controller, finger) -> None:
    """Closed on the MEASURED direction: a persistent error moves the QP's force target."""
    tick = finger.tick(measured_tilt=0.05, desired_tilt=0.35, azimuths=(1.0, 1.0))
    lam_angles = []
    for k in range(30):
        controller.compute(observation(tick, t=0.007 * k))  # a new tactile sample each tick
        lam_angles.append(angle(lam_of(controller), tick.normal))
    # the measurement says "not tilted enough": the commanded tilt grows beyond the target's
    assert lam_angles[0] > 0.35
    assert np.all(np.diff(lam_angles) > 0.0)
    assert lam_angles[-1] <= ALPHA_MAX + 1e-6  # ... but never beyond the cone


def test_reset_and_no_pivot_ablation(finger) -> None:
    for recipe in ("qp_direction.toml", "qp_no_pivot.toml"):
        c = make_controller(recipe)
        tick = finger.tick()
        c.compute(observation(tick))
        c.compute(observation(tick, normal_force=100.0))
        assert c.fallback_count == 1
        c.reset()
        assert c.phase == "approach" and c.fallback_count == 0 and c.last_solution is None
        cmd = c.compute(observation(tick))
        assert "fallback" not in cmd.info
    assert c.pivot is None and c.describe()["name"] == "qp_no_pivot"


# -- garbage never gives NaN -----------------------------------------------------------------

BAD = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0])
KIN_FIELDS = ["M", "h", "g", "J_v", "J_w", "dJv_v", "dJw_v", "q", "v", "p_point"]
OTHER_FIELDS = ["normal", "force", "desired", "friction", "force_target", "q_target", "tau_max"]
OTHER_FIELDS += ["timestamp", "none_contact", "none_tactile"]


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    field=st.sampled_from(KIN_FIELDS + OTHER_FIELDS),
    bad=BAD,
    index=st.integers(0, 15),
    y=st.sampled_from([0, 1]),
    warm=st.booleans(),
)
def test_garbage_observations_never_give_nan(field, bad, index, y, warm, finger) -> None:
    controller = make_controller()
    tick = finger.tick()
    if warm:  # garbage during the direction phase, not only before it
        controller.compute(observation(tick))
    obs = observation(tick, y=y, t=0.003)
    kin = obs.kinematics
    limits = obs.limits
    if field in KIN_FIELDS:
        arr = np.array(getattr(kin, field), dtype=float)
        arr.reshape(-1)[index % arr.size] = bad
        changes: dict[str, Any] = {field: arr}
        obs = dataclasses.replace(obs, kinematics=dataclasses.replace(kin, **changes))
    elif field in ("normal", "force"):
        c = obs.contact
        assert c is not None
        key = "normal_W" if field == "normal" else "force_W"
        arr = np.array(getattr(c, key))
        arr[index % 3] = bad
        changes = {key: arr}
        obs = dataclasses.replace(obs, contact=dataclasses.replace(c, **changes))
    elif field == "desired":
        arr = np.array(tick.desired)
        arr[index % 3] = bad
        obs = dataclasses.replace(obs, desired_direction_W=arr)
    elif field == "friction":
        obs = dataclasses.replace(obs, friction_estimate=bad)
    elif field == "force_target":
        obs = dataclasses.replace(obs, normal_force_target=bad)
    elif field == "q_target":
        arr = np.array(obs.q_target)
        arr[index % 4] = bad
        obs = dataclasses.replace(obs, q_target=arr)
    elif field == "tau_max":
        arr = np.array(limits.tau_max)
        arr[index % 4] = bad
        limits = dataclasses.replace(limits, tau_max=arr)
        obs = dataclasses.replace(obs, limits=limits)
    elif field == "timestamp":
        assert obs.tactile is not None
        obs = dataclasses.replace(obs, tactile=dataclasses.replace(obs.tactile, timestamp=bad))
    elif field == "none_contact":
        obs = dataclasses.replace(obs, contact=None)
    else:
        obs = dataclasses.replace(obs, tactile=None)
    for _ in range(2):  # and the tick after
        with np.errstate(over="ignore", invalid="ignore"):  # 1e300 inputs overflow on purpose
            cmd = controller.compute(obs)
        tau = cmd.tau
        assert tau.shape == (4,)
        assert np.all(np.isfinite(tau))
        tau_max = np.where(np.isfinite(limits.tau_max) & (limits.tau_max >= 0), limits.tau_max, 0.0)
        assert np.all(np.abs(tau) <= tau_max)
        assert "error" not in cmd.info, cmd.info.get("error")  # handled, not by the catch-all
        for value in cmd.info.values():
            assert isinstance(value, str | int | float | bool | list)


def test_non_finite_kinematics_fall_back(controller, finger) -> None:
    tick = finger.tick()
    kin = tick.kinematics
    bad = dataclasses.replace(kin, M=np.full((4, 4), np.nan))
    obs = dataclasses.replace(observation(tick), kinematics=bad)
    cmd = controller.compute(obs)
    assert cmd.info["fallback"] == "non-finite kinematics"
    np.testing.assert_allclose(cmd.tau, np.clip(kin.g, -tick.limits.tau_max, tick.limits.tau_max))
    both = dataclasses.replace(kin, M=np.full((4, 4), np.nan), g=np.full(4, np.nan))
    cmd = controller.compute(dataclasses.replace(obs, kinematics=both))
    assert cmd.info["fallback_torque"] == "zero" and not cmd.tau.any()
    assert isinstance(kin, FingerKinematics)


def test_solver_fault_of_the_closed_loop_goes_through_the_failure_path() -> None:
    """The fault suite's solver failure: the runner sets ``inject_solver_failure`` during
    the window; every tick there is a counted failure with a safe fallback, and the QP
    resumes after it."""
    from qpfinger.scenario import load_suite
    from qpfinger.simulation.runner import run_episode

    scenario = load_suite("faults.toml").get("fault_solver_failure")
    scenario = scenario.model_copy(update={"duration": 2.4})
    controller = make_controller(settle=True)
    log = run_episode(scenario, controller)
    s = log.series
    t, failed, phase = s["t"], s["solver_failure"] > 0, s["phase"]
    start, end = scenario.faults.solver_fail_at, scenario.faults.solver_fail_at
    end += scenario.faults.solver_fail_duration
    window = (t >= start) & (t < end)
    assert failed.any() and np.all(window[failed])  # failures only inside the window ...
    assert np.all(failed[window & (phase > 0)])  # ... and at every QP tick of it
    assert np.all(phase[failed] == 2)  # fallback ticks
    assert log.meta["counts"]["solver_failures"] == int(failed.sum())
    assert log.meta["counts"]["nonfinite_commands"] == 0
    assert np.all(np.abs(s["tau"]) <= np.asarray(log.meta["limits_tau_max"]) + 1e-12)
    assert np.all(phase[t >= end + 0.01] == 1)  # the QP is back
    assert controller.inject_solver_failure is False


def test_kinematics_of_the_wrong_shape_or_type_fall_back_safely(controller, finger) -> None:
    """Arrays of the wrong shape or type anywhere in the kinematics, in the direction phase:
    the command is a safe fallback within the limits (the compiled blocks never see them)."""
    tick = finger.tick()
    assert controller.compute(observation(tick)).info["phase"] == "direction"
    kin = tick.kinematics
    bad_fields = [
        ("h", np.zeros(3)), ("dJv_v", np.zeros(2)), ("J_w", np.zeros((3, 3))),
        ("R_WE", np.eye(2)), ("dJw_v", [0.0, 0.0, 0.0]), ("h", "zeros"),
        ("v", np.zeros(4, dtype=np.float32)), ("M", np.zeros((4, 4, 1))),
        ("h", np.zeros((4, 1))), ("dJv_v", np.zeros((3, 1))), ("R_WE", np.eye(3)[None]),
    ]  # fmt: skip
    for field, value in bad_fields:
        obs = dataclasses.replace(
            observation(tick), kinematics=dataclasses.replace(kin, **{field: value})
        )
        cmd = controller.compute(obs)
        assert "fallback" in cmd.info, field
        assert np.isfinite(cmd.tau).all() and np.all(np.abs(cmd.tau) <= tick.limits.tau_max), field
    # malformed limits: no torque where the torque limit is malformed, no joint limit where
    # a position or velocity limit is (never a crash, never a torque beyond a valid limit)
    for field, value in (("tau_max", np.ones(3)), ("q_min", 0.0), ("v_max", "fast"),
                         ("q_max", np.ones((4, 2)))):  # fmt: skip
        lim = dataclasses.replace(tick.limits, **{field: value})
        obs = dataclasses.replace(observation(tick), limits=lim)
        cmd = controller.compute(obs)
        assert np.isfinite(cmd.tau).all(), field
        if field == "tau_max":
            assert not cmd.tau.any()
        else:
            assert np.all(np.abs(cmd.tau) <= tick.limits.tau_max), field
    # the controller is still fine afterwards
    cmd = controller.compute(observation(tick, t=0.01))
    assert cmd.info["phase"] == "direction" and "fallback" not in cmd.info


def test_normal_force_is_closed_on_the_measured_force_in_newtons(finger) -> None:
    """With an estimate in newtons and gains on the normal-force task, a measured normal force
    below the target raises what the QP asks of its model (P at once, I with every new
    sample), within max_fraction of the target; once the contact reads at the array's edge
    (edge share above max_edge_share) the measurement is not used and the learnt correction is
    held; raw counts (not newtons) leave the target as it is."""
    r = load_recipe("qp_direction.toml")
    r["contact"]["settle_speed"] = 0.0
    r["tasks"]["normal_force"].update(kp=0.5, ki=4.0, max_fraction=0.375)  # 0.3 N of 0.8
    controller = QPController.from_recipe(r)
    tick = finger.tick(measured_tilt=0.1, desired_tilt=0.15, normal_force=0.8)
    commands = []
    for k in range(12):
        obs = observation(tick, t=0.007 * k)
        assert obs.contact is not None
        # the sensor measures 0.6 N along the normal: 0.2 N short of the target
        force = 0.6 * tick.measured / float(tick.measured @ tick.normal)
        obs = dataclasses.replace(
            obs, contact=dataclasses.replace(obs.contact, force_W=force, in_newtons=True)
        )
        cmd = controller.compute(obs)
        assert "fallback" not in cmd.info
        assert cmd.info["normal_force_measured"] == pytest.approx(0.6)
        commands.append(cmd.info["normal_force_command"])
        # the QP's model force follows the command, within the bounds that follow it too
        assert lam_of(controller) @ tick.normal == pytest.approx(commands[-1], rel=1e-3)
    assert commands[0] == pytest.approx(0.8 + 0.5 * 0.2, rel=1e-9)  # P only: no sample yet
    assert np.all(np.diff(commands) > 0.0) or commands[-1] == pytest.approx(0.8 + 0.3)
    assert max(commands) <= 0.8 + 0.3 + 1e-12  # max_fraction
    # the contact moves to the edge of the array: the magnitude reads low, it is not trusted
    held = controller.contact.normal_force - 0.8 - 0.5 * 0.2  # the integral's share
    for k in range(12, 16):
        obs = observation(tick, t=0.007 * k)
        assert obs.contact is not None
        force = 0.3 * tick.measured / float(tick.measured @ tick.normal)
        edge = dataclasses.replace(obs.contact, force_W=force, in_newtons=True, edge_share=0.95)
        cmd = controller.compute(dataclasses.replace(obs, contact=edge))
        assert "normal_force_measured" not in cmd.info and "fallback" not in cmd.info
        assert controller.contact.normal_force == pytest.approx(0.8 + held, rel=1e-9)
    # ... but a reading at the edge ABOVE the target proves the force too high: it is used
    obs = observation(tick, t=0.007 * 16)
    assert obs.contact is not None
    force = 1.0 * tick.measured / float(tick.measured @ tick.normal)
    edge = dataclasses.replace(obs.contact, force_W=force, in_newtons=True, edge_share=0.95)
    cmd = controller.compute(dataclasses.replace(obs, contact=edge))
    assert cmd.info["normal_force_measured"] == pytest.approx(1.0)
    assert controller.contact.normal_force < 0.8 + held
    # pseudo-force in counts: no force loop, the target is asked as it is
    plain = QPController.from_recipe(r)
    cmd = plain.compute(observation(tick))
    assert "normal_force_command" not in cmd.info
    assert lam_of(plain) @ tick.normal == pytest.approx(0.8, rel=1e-4)
