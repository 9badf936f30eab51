"""The closed loop: ``run_episode(scenario, controller) -> EpisodeLog``.

Per physics step (1 kHz by default) the simulated sensor is offered the ground truth and
samples when due (150 Hz, with latency); per control tick (333 Hz) the runner:

1. reads the joint state and updates the controller's model (pinocchio) once;
2. estimates the contact from the latest tactile frame that has ARRIVED, and updates the
   stability classifier when a new frame arrived;
3. fixes the desired direction the first time the contact is stable (relative targets);
4. builds the :class:`~qpfinger.types.Observation` and calls ``controller.compute``;
5. checks the command (finite, within limits; else sanitised and counted) and holds it until
   the next tick. The fingers the scenario does not use are held by a joint PD plus gravity.

The ground truth (true contact force, slip) is logged beside what the controller saw.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from qpfinger.control.controller import Controller, safe_torque
from qpfinger.exceptions import EpisodeError
from qpfinger.geometry import angle_between, any_perpendicular, axis_angle_to_matrix, unit
from qpfinger.hand.hand_model import HandModel
from qpfinger.perception.model_monitor import ModelResidualMonitor
from qpfinger.scenario import Scenario
from qpfinger.simulation.episode_log import PHASES, EpisodeLog, LogBuilder
from qpfinger.simulation.faults import FaultInjector
from qpfinger.simulation.scenario_world import build_episode
from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.sensor_monitor import SensorMonitor
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import Command, ContactEstimate, Observation, Stability

SLIP_THRESHOLD = 1e-3
"""Ground-truth slip: tangential sliding speed above 1 mm/s (MuJoCo's soft contact creeps
about 0.2 mm/s under load inside the cone)."""

HOLD_KP = 2.0  # [N m / rad] PD of the fingers not in use
HOLD_KD = 0.05  # [N m s / rad]


def reference_direction(f_d: np.ndarray, normal: np.ndarray, mu: float) -> tuple[np.ndarray, bool]:
    """The desired direction if it lies in the friction cone of half-angle atan(mu) about
    ``normal``; else the closest direction on the cone (same plane as n and f_d).

    Returns:
        (reference unit direction, feasible).
    """
    n = unit(normal, "normal")
    d = unit(f_d, "desired direction")
    alpha = math.atan(mu)
    ang = angle_between(d, n)
    if ang <= alpha + 1e-12:
        return d, True
    tangential = d - (d @ n) * n
    if np.linalg.norm(tangential) < 1e-12:  # pulling straight out: any boundary direction
        tangential = any_perpendicular(n)
    t = tangential / np.linalg.norm(tangential)
    return math.cos(alpha) * n + math.sin(alpha) * t, False


def sensor_settings(scenario: Scenario) -> TactileSensorSettings:
    """The simulated sensor of a scenario (rate, latency, noise scale, calibration, seed)."""
    base = TactileSensorSettings()
    sc = scenario.sensor
    return TactileSensorSettings(
        rate_hz=sc.rate_hz,
        latency_s=sc.latency_s,
        noise_std=base.noise_std * sc.noise_scale,
        calibrated=sc.calibrated,
        seed=scenario.seed,
    )


def _estimate(estimator: ContactEstimator, frame: Any, R_WE: np.ndarray) -> ContactEstimate | None:
    """The estimate of a frame; a frame the estimator rejects (NaN, wrong shape) gives an
    invalid estimate instead of stopping the loop."""
    from qpfinger.exceptions import InputError

    try:
        return estimator.estimate(frame, R_WE)
    except InputError:
        return None


def _desired_direction(
    scenario: Scenario, contact: ContactEstimate, R_WE: np.ndarray
) -> np.ndarray:
    """f_d of the scenario, fixed at the first stable contact (see ``TargetConfig``)."""
    tg = scenario.target
    if tg.frame == "world":
        if tg.direction is None:
            raise EpisodeError(
                f"scenario {scenario.name}: target.frame = 'world' needs target.direction"
            )
        return unit(np.asarray(tg.direction, dtype=float), "target.direction")
    if tg.frame == "normal":
        u = unit(contact.normal_W, "estimated contact normal")
    else:
        u = unit(contact.force_W, "first stable measured force")
    if isinstance(tg.axis, str):
        axis = R_WE[:, "xyz".index(tg.axis[-1])]
    else:
        axis = np.asarray(tg.axis, dtype=float)
    axis = axis - (axis @ u) * u
    if np.linalg.norm(axis) < 1e-6:
        axis = any_perpendicular(u)
    return axis_angle_to_matrix(axis, tg.angle) @ u


def run_episode(
    scenario: Scenario,
    controller: Controller,
    hand: HandModel | None = None,
    stability: Any | None = None,
    record_frames: bool = False,
) -> EpisodeLog:
    """Run one episode of ``scenario`` with ``controller`` and return its log.

    Args:
        scenario: the validated scenario.
        controller: any :class:`~qpfinger.control.Controller`.
        hand: the controller's model (default: the bundled hand, nominal).
        stability: the contact-stability classifier (default: the bundled model).
        record_frames: also keep every tactile frame (meta gets no arrays; see
            ``EpisodeLog.meta["frames"]`` -> list of (t, counts)).
    """
    hand = hand or HandModel()
    if stability is None:
        from qpfinger.stability import StabilityClassifier

        stability = StabilityClassifier.default()
    setup = build_episode(scenario, hand)
    world = setup.world
    finger = scenario.finger
    fs = hand.description.finger_slice(finger)
    layout = TaxelLayout.load(finger, description=hand.description)
    sensor = XelaSensor(layout, sensor_settings(scenario))
    estimator = ContactEstimator.from_sensor(sensor, calibrated=scenario.sensor.calibrated)
    faults = FaultInjector(scenario.faults, world, sensor, scenario.seed, scenario.mismatch)
    model_monitor = ModelResidualMonitor(hand.model.damping[hand.idx_v[fs]])
    monitor = SensorMonitor(
        sensor.settings.rate_hz, sensor.settings.full_scale, sensor.settings.noise_std
    )
    controller.reset()
    stability.reset()
    world.reset(setup.q_start)
    dt = world.timestep
    n_steps = round(scenario.duration / dt)
    control_every = max(1, round(1.0 / (scenario.control.control_hz * dt)))
    limits = hand.limits(finger)
    mu_est = scenario.friction_estimate
    # the cone a controller may use: the estimate less the controller's own safety margin
    mu_ref = max(1e-3, mu_est - float(controller.describe().get("friction_margin", 0.0)))
    log = LogBuilder(n_steps // control_every + 2)

    frame = None
    tau_held: np.ndarray | None = None
    contact: ContactEstimate | None = None
    stab = Stability(0.0, 0, "no frame yet")
    f_d: np.ndarray | None = None
    f_ref: np.ndarray | None = None
    feasible: bool | None = None
    t_direction: float | None = None
    counts = {"nonfinite_commands": 0, "solver_failures": 0, "clipped_commands": 0}
    frames: list[tuple[float, list[list[float]]]] = []
    fault_events: list[dict[str, Any]] = []
    last_info: dict[str, Any] = {}
    pad_E = setup.contact_point_E
    tau_hi = hand.tau_max
    tau_lo = -tau_hi
    nan3 = np.full(3, np.nan)
    p_tip_w, R_tip_w = world.tip_pose(finger)
    latest = None
    for k in range(n_steps):
        t = world.time
        faults.before_step(t)
        # the ground truth is read only when the sensor samples (150 Hz) or the loop logs
        # (333 Hz), not at every physics step, and once for both. The sensor is advanced
        # only then too: between them it would neither sample (the condition below is its
        # own) nor be read, and the frames that arrived meanwhile are delivered at the next
        # call all the same. The tip pose is read only for a sample (the sensor ignores it
        # otherwise).
        due = t >= sensor.next_sample_time - 1e-9
        is_tick = k % control_every == 0
        if not (due or is_tick):
            world.step_physics()
            continue
        cs = world.contacts(finger)
        if due:
            p_tip_w, R_tip_w = world.tip_pose(finger)
            latest = sensor.update(t, cs, p_tip_w, R_tip_w)
        else:
            latest = sensor.update(t, [], p_tip_w, R_tip_w)
        if is_tick:
            # ground-truth aggregates of the tick, once and outside tick_us: total force,
            # mean normal, max slip (the same sums in the same order as np.sum / np.mean
            # over the stacked contacts, so the same bits)
            if cs:
                c0 = cs[0]
                f_true = c0.force
                n_sum = c0.normal
                slip = c0.slip_speed
                for c in cs[1:]:
                    f_true = f_true + c.force
                    n_sum = n_sum + c.normal
                    slip = max(slip, c.slip_speed)
                n_true = n_sum / len(cs)
            else:
                f_true = np.zeros(3)
                n_true = nan3
                slip = 0.0
            t0 = time.perf_counter()
            st = world.joint_state()
            hand.update(st.q, st.v)
            new = faults.filter_frame(latest, t)
            health = monitor.check(new, t)
            if not health.ok:
                contact = None
                stab = Stability(0.0, 0, f"sensor fault: {health.fault}")
                if health.new_frame:
                    frame = new
                    stability.reset()
                if not fault_events or fault_events[-1]["what"] != health.fault:
                    fault_events.append({"t": t, "what": health.fault})
            elif new is not None and new is not frame:
                if health.fault and (not fault_events or fault_events[-1]["what"] != health.fault):
                    fault_events.append({"t": t, "what": health.fault})  # a warning
                frame = new
                _, R_WE = hand.tip_pose(finger)
                contact = _estimate(estimator, frame, R_WE)
                y_before = stab.y
                stab = stability.update(frame, t)
                if y_before == 1 and stab.y == 0 and f_d is not None:
                    fault_events.append({"t": t, "what": "contact_unstable"})
                if record_frames:
                    frames.append((frame.timestamp, frame.counts.tolist()))
            point_E = contact.position_E if (contact is not None and contact.valid) else pad_E
            kin = hand.finger_kinematics(finger, point_E)
            free = contact is None or not contact.valid
            was_flagged = model_monitor.flagged
            if model_monitor.update(t, kin, tau_held, free and health.ok) and not was_flagged:
                fault_events.append({"t": t, "what": "model_mismatch"})
            if (
                f_d is None
                and contact is not None
                and contact.valid
                and stab.y == 1
                and (scenario.target.frame == "world" or np.linalg.norm(contact.force_W) > 0)
            ):
                f_d = _desired_direction(scenario, contact, kin.R_WE)
                f_ref, feasible = reference_direction(
                    f_d, n_true if cs else contact.normal_W, mu_ref
                )
                t_direction = t
            obs = Observation(
                t=t,
                finger=finger,
                kinematics=kin,
                limits=limits,
                tactile=frame,
                contact=contact,
                stability=stab,
                q_target=setup.q_target,
                desired_direction_W=f_d,
                normal_force_target=scenario.target.normal_force,
                friction_estimate=mu_est,
                sensor_fault=health.fault,
            )
            faults.before_compute(controller, t)
            try:
                cmd = controller.compute(obs)
            except Exception as exc:  # a controller bug must not reach the hand
                cmd = Command(
                    np.full(4, np.nan),
                    {"phase": "fallback", "fallback": f"controller raised {exc!r}"},
                )
            faults.after_compute(controller, t)
            tau_f, modified = safe_torque(cmd.tau, limits)
            bad = not np.all(np.isfinite(cmd.tau))
            if bad:
                counts["nonfinite_commands"] += 1
                tau_f = kin.g.clip(-limits.tau_max, limits.tau_max)
            elif modified:
                counts["clipped_commands"] += 1
            if cmd.info.get("solver_failure"):
                counts["solver_failures"] += 1
            # hold the other fingers
            g_all = hand.gravity_torques()
            tau16 = g_all + HOLD_KP * (setup.q_hold - st.q) - HOLD_KD * st.v
            tau16[fs] = tau_f
            tau16 = np.clip(tau16, tau_lo, tau_hi)
            world.set_torques(tau16)
            tau_held = tau_f
            tick_us = (time.perf_counter() - t0) * 1e6
            f_meas = contact.force_W if (contact is not None and contact.valid) else np.zeros(3)
            phase = str(cmd.info.get("phase", "approach"))
            # an infeasible target's reference: the cone boundary about the CURRENT true
            # normal (it turns when the contact creeps over a curved object)
            f_ref_now = f_ref
            if feasible is False and f_d is not None and cs:
                f_ref_now = reference_direction(f_d, n_true, mu_ref)[0]
            log.append(
                t=t,
                q=st.q[fs],
                v=st.v[fs],
                tau=tau_f,
                f_meas_W=f_meas,
                f_true_W=f_true,
                normal_true_W=n_true,
                theta_meas=angle_between(f_meas, f_d) if f_d is not None else np.nan,
                theta_true=angle_between(f_true, f_d) if f_d is not None else np.nan,
                theta_meas_ref=angle_between(f_meas, f_ref_now)
                if f_ref_now is not None
                else np.nan,
                theta_true_ref=angle_between(f_true, f_ref_now)
                if f_ref_now is not None
                else np.nan,
                p=stab.p,
                y=stab.y,
                in_contact=float(bool(cs) and f_true @ n_true > 1e-3),
                slip_speed=slip,
                slip_distance=world.slide_distance(finger, cs),
                contact_valid=float(contact is not None and contact.valid),
                phase=PHASES.get(phase, 0),
                nonfinite=float(bad),
                solver_failure=float(bool(cmd.info.get("solver_failure"))),
                fault_active=float(faults.active(t)),
                tick_us=tick_us,
            )
            last_info = cmd.info
            ev = "solver_failure" if cmd.info.get("solver_failure") else ""
            if bad:
                ev = "nonfinite_command"
            if ev and (not fault_events or fault_events[-1]["what"] != ev):
                fault_events.append({"t": t, "what": ev})
        world.step_physics()
    meta: dict[str, Any] = {
        "scenario": scenario.model_dump(mode="json"),
        "controller": controller.describe(),
        "finger": finger,
        "desired_direction_W": None if f_d is None else f_d.tolist(),
        "reference_direction_W": None if f_ref is None else f_ref.tolist(),
        "feasible": feasible,
        "t_direction": t_direction,
        "friction_estimate": mu_est,
        "reference_friction": mu_ref,
        "normal_force_target": scenario.target.normal_force,
        "slip_threshold": SLIP_THRESHOLD,
        "mujoco_warnings": world.warnings(),
        "limits_tau_max": limits.tau_max.tolist(),
        "counts": counts,
        "faults": faults.summary(),
        "fault_events": fault_events,
        "last_info": {k: v for k, v in last_info.items() if isinstance(v, (int, float, str, bool))},
        "object": {
            "shape": setup.obj.shape,
            "position": list(setup.obj.position),
            "friction": setup.obj.friction,
        },
    }
    if record_frames:
        meta["frames"] = frames
    return log.build(meta)
