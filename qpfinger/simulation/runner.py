"""The closed loop: ``run_episode(scenario, controller) -> EpisodeLog``.

Per physics step (1 kHz by default) the simulated sensor is offered the ground truth and
samples when due (150 Hz, with latency); per control tick (333 Hz) the loop:

1. reads the joint state and updates the controller's hand model once;
2. passes the latest tactile frame that has ARRIVED (through the fault injector, the world's
   edge) to the :class:`~qpfinger.perception.PerceptionChain`: sensor health, contact
   estimate, stability, the finger's dynamics at the contact, model residual;
3. fixes the desired direction the first time the contact is stable (relative targets,
   :func:`~qpfinger.scenario.target.desired_direction`);
4. builds the :class:`~qpfinger.types.Observation` and calls ``controller.compute``;
5. guards the command (:func:`~qpfinger.control.safety.guard_torques`: finite, within the
   limits; else replaced and counted) and holds it until the next tick. The fingers the
   scenario does not use are held by a joint PD plus gravity.

The ground truth (true contact force, slip) is logged beside what the controller saw. The loop
is small functions over one :class:`_Episode`: the world's side (:func:`_sample`,
:func:`_ground_truth`), the tick (:func:`_tick`: perception, target, controller, safety), the
log (:func:`_log_tick`) and the metadata (:func:`_meta`); a real hand would replace the world's
side and keep the rest.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpfinger.control.controller import Controller
from qpfinger.control.force_feasibility import ForceFeasibility
from qpfinger.control.safety import guard_torques
from qpfinger.exceptions import InputError
from qpfinger.geometry import angle_between, closest_direction_in_cone
from qpfinger.hand.hand_model import HandModel
from qpfinger.perception import (
    ForceFilter,
    ForceFusion,
    FrictionIdentifier,
    ModelResidualMonitor,
    MomentumObserver,
    Percept,
    PerceptionChain,
)
from qpfinger.scenario.schema import Scenario
from qpfinger.scenario.target import desired_direction
from qpfinger.simulation.episode_log import PHASES, EpisodeLog, LogBuilder
from qpfinger.simulation.faults import FaultInjector
from qpfinger.simulation.scenario_world import EpisodeSetup, build_episode
from qpfinger.simulation.sensor_calibration import calibrated_estimator
from qpfinger.tactile.sensor_monitor import SensorMonitor
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import (
    Command,
    ContactPoint,
    FingerLimits,
    FloatArray,
    Observation,
    TactileFrame,
)

SLIP_THRESHOLD = 1e-3
"""Ground-truth sliding speed [m/s] above which a contact slips (the classifier's labels use
it; the episodes' success counts the distance slid, ``slip_distance``)."""

HOLD_KP = 2.0  # [N m / rad] PD of the fingers not in use
HOLD_KD = 0.05  # [N m s / rad]
_NAN3 = np.full(3, np.nan)


def sensor_settings(scenario: Scenario) -> TactileSensorSettings:
    """The simulated sensor of a scenario (rate, latency, noise scale, calibration, seed)."""
    base = TactileSensorSettings()
    sc = scenario.sensor
    return TactileSensorSettings(
        rate_hz=sc.rate_hz,
        latency_s=sc.latency_s,
        noise_std=base.noise_std * sc.noise_scale,
        calibrated=sc.calibrated,  # the ideal sensor's unit gains
        seed=scenario.seed,
    )


@dataclass
class _Episode:
    """Everything one episode's loop holds: world side, perception, controller, state."""

    scenario: Scenario
    controller: Controller
    hand: HandModel
    setup: EpisodeSetup
    sensor: XelaSensor
    faults: FaultInjector
    perception: PerceptionChain
    limits: FingerLimits
    mu_est: float
    mu_ref: float
    log: LogBuilder
    record_frames: bool
    fs: slice = field(init=False)
    tau_held: FloatArray | None = None
    f_d: FloatArray | None = None
    f_ref: FloatArray | None = None
    feasible: bool | None = None
    t_direction: float | None = None
    fn_target: float = math.nan
    force_feasible: bool | None = None
    fn_reachable: float = math.nan
    friction_at_contact: dict[str, Any] | None = None
    last_percept: Percept | None = None
    last_info: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] = field(
        default_factory=lambda: {
            "nonfinite_commands": 0,
            "solver_failures": 0,
            "clipped_commands": 0,
        }
    )
    events: list[dict[str, Any]] = field(default_factory=list)
    frames: list[tuple[float, list[list[float]]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.fs = self.hand.description.finger_slice(self.scenario.finger)
        self.fn_target = self.scenario.target.normal_force

    def event(self, t: float, what: str, repeat: bool = False) -> None:
        """Record an event (a repeat of the last one only with ``repeat``)."""
        if repeat or not self.events or self.events[-1]["what"] != what:
            self.events.append({"t": t, "what": what})


def _setup(
    scenario: Scenario, controller: Controller, hand: HandModel, stability: Any,
    record_frames: bool,
) -> _Episode:  # fmt: skip
    """World, sensor, faults and perception of a scenario; the controller reset."""
    if stability is None:
        from qpfinger.stability import StabilityClassifier

        stability = StabilityClassifier.default()
    setup = build_episode(scenario, hand)
    finger = scenario.finger
    fs = hand.description.finger_slice(finger)
    layout = TaxelLayout.load(finger, description=hand.description)
    sensor = XelaSensor(layout, sensor_settings(scenario))
    # the scenario's calibration mode: raw counts, the ideal sensor, a calibration fitted for
    # this sensor on the calibration rig (cached), or a calibration file
    estimator, _ = calibrated_estimator(layout, sensor.settings, scenario.sensor.calibration, hand)
    faults = FaultInjector(scenario.faults, setup.world, sensor, scenario.seed, scenario.mismatch)
    s = sensor.settings
    damping = hand.model.damping[hand.idx_v[fs]]
    perception = PerceptionChain(
        finger, hand, estimator, stability, SensorMonitor(s.rate_hz, s.full_scale, s.noise_std),
        ModelResidualMonitor(damping), setup.contact_point_E, ForceFilter(),
        MomentumObserver(damping), FrictionIdentifier(len(damping)), ForceFusion(),
    )  # fmt: skip
    controller.reset()
    setup.world.reset(setup.q_start)
    mu_est = scenario.friction_estimate
    # the cone a controller may use: the estimate less the controller's own safety margin
    mu_ref = max(1e-3, mu_est - float(controller.describe().get("friction_margin", 0.0)))
    dt = setup.world.timestep
    control_every = max(1, round(1.0 / (scenario.control.control_hz * dt)))
    n_ticks = round(scenario.duration / dt) // control_every + 2
    return _Episode(
        scenario, controller, hand, setup, sensor, faults, perception, hand.limits(finger),
        mu_est, mu_ref, LogBuilder(n_ticks, nv=fs.stop - fs.start), record_frames,
    )  # fmt: skip


def _ground_truth(cs: list[ContactPoint]) -> tuple[FloatArray, FloatArray, float]:
    """(total force of the tip on the world [N], mean normal, max slip speed [m/s]) of the
    tick's contacts (the same sums in the same order as np.sum / np.mean over the stacked
    contacts, so the same bits)."""
    if not cs:
        return np.zeros(3), _NAN3, 0.0
    c0 = cs[0]
    f_true, n_sum, slip = c0.force, c0.normal, c0.slip_speed
    for c in cs[1:]:
        f_true = f_true + c.force
        n_sum = n_sum + c.normal
        slip = max(slip, c.slip_speed)
    return f_true, n_sum / len(cs), slip


def _resolve_target(ep: _Episode, t: float, p: Percept, cs: list[ContactPoint],
                    n_true: FloatArray) -> None:  # fmt: skip
    """Fix f_d (and its feasible reference) at the first stable contact."""
    c = p.contact
    if ep.f_d is not None or c is None or not c.valid or p.stability.y != 1:
        return
    if ep.scenario.target.frame != "world" and not np.linalg.norm(c.force_W) > 0:
        return
    ep.f_d = desired_direction(ep.scenario, c, p.kinematics.R_WE)
    ep.f_ref, ep.feasible = closest_direction_in_cone(
        ep.f_d, n_true if cs else c.normal_W, ep.mu_ref
    )
    ep.t_direction = t
    _clamp_normal_force(ep, p)


FORCE_FEASIBILITY = ForceFeasibility()
"""The normal-force bound of the pose at the first stable contact (0.9 of the torque caps)."""


def _clamp_normal_force(ep: _Episode, p: Percept) -> None:
    """Bound the normal-force target by what the finger can press in this pose along the
    direction target (the estimated normal and cone, the model's gravity and bias, the
    identified Coulomb friction); a target above it is clamped and reported."""
    c, kin = p.contact, p.kinematics
    assert c is not None and ep.f_d is not None
    fric = None
    if p.friction is not None:
        fric = np.where(p.friction.converged, np.nan_to_num(p.friction.coulomb), 0.0)
        ep.friction_at_contact = p.friction.as_dict()
        if not np.all(p.friction.converged):  # too little motion, or one way only
            ep.event(ep.t_direction or 0.0, "friction_not_identified")
    try:
        bound = FORCE_FEASIBILITY.bound(
            kin.J_v, kin.g, ep.limits.tau_max, c.normal_W, ep.f_d, ep.mu_ref, p.torque_bias, fric
        )
    except InputError:  # a degenerate normal: keep the target, say nothing was bounded
        return
    target = ep.scenario.target.normal_force
    ep.fn_reachable = bound.max_normal_force
    ep.force_feasible = bool(target <= bound.max_normal_force)
    ep.fn_target = min(target, bound.max_normal_force)
    if not ep.force_feasible:
        ep.event(ep.t_direction or 0.0, "force_infeasible")


def _command(ep: _Episode, obs: Observation, t: float) -> tuple[FloatArray, Command, bool]:
    """The controller's command, guarded: (torques sent, command, was non-finite)."""
    ep.faults.before_compute(ep.controller, t)
    try:
        cmd = ep.controller.compute(obs)
    except Exception as exc:  # a controller bug must not reach the hand
        cmd = Command(
            np.full(4, np.nan), {"phase": "fallback", "fallback": f"controller raised {exc!r}"}
        )
    ep.faults.after_compute(ep.controller, t)
    tau, verdict = guard_torques(cmd.tau, obs.limits, obs.kinematics.g)
    if verdict == "nonfinite":
        ep.counts["nonfinite_commands"] += 1
    elif verdict == "clipped":
        ep.counts["clipped_commands"] += 1
    if cmd.info.get("solver_failure"):
        ep.counts["solver_failures"] += 1
    return tau, cmd, verdict == "nonfinite"


def _tick(ep: _Episode, t: float, latest: TactileFrame | None, cs: list[ContactPoint]) -> None:
    """One control tick: perception, target, controller, safety, torques, log."""
    world, hand, sc = ep.setup.world, ep.hand, ep.scenario
    f_true, n_true, slip = _ground_truth(cs)  # outside the tick's timing
    slid = world.slide_distance(sc.finger, cs)
    t0 = time.perf_counter()
    st = world.joint_state()
    hand.update(st.q, st.v)
    p = ep.perception.update(ep.faults.filter_frame(latest, t), t, ep.tau_held)
    for what in p.events:
        if what == "contact_unstable":
            if ep.f_d is not None:
                ep.event(t, what, repeat=True)
        else:
            ep.event(t, what, repeat=what == "model_mismatch")
    if p.new_frame and ep.record_frames and p.frame is not None:
        ep.frames.append((p.frame.timestamp, p.frame.counts.tolist()))
    _resolve_target(ep, t, p, cs, n_true)
    obs = Observation(
        t=t, finger=sc.finger, kinematics=p.kinematics, limits=ep.limits, tactile=p.frame,
        contact=p.contact, stability=p.stability, q_target=ep.setup.q_target,
        desired_direction_W=ep.f_d, normal_force_target=ep.fn_target,
        friction_estimate=ep.mu_est, sensor_fault=p.fault, torque_bias=p.torque_bias,
    )  # fmt: skip
    tau_f, cmd, bad = _command(ep, obs, t)
    # hold the other fingers
    tau16 = hand.gravity_torques() + HOLD_KP * (ep.setup.q_hold - st.q) - HOLD_KD * st.v
    tau16[ep.fs] = tau_f
    world.set_torques(np.clip(tau16, -hand.tau_max, hand.tau_max))
    ep.tau_held = tau_f
    tick_us = (time.perf_counter() - t0) * 1e6
    truth = (f_true, n_true, slip, slid, bool(cs))
    _log_tick(ep, t, st.q, st.v, tau_f, p, cmd, bad, truth, tick_us)
    ep.last_info = cmd.info
    ep.last_percept = p
    what = (
        "nonfinite_command" if bad else ("solver_failure" if cmd.info.get("solver_failure") else "")
    )
    if what:
        ep.event(t, what)


def _log_tick(
    ep: _Episode, t: float, q: FloatArray, v: FloatArray, tau: FloatArray, p: Percept,
    cmd: Command, bad: bool, truth: tuple[FloatArray, FloatArray, float, float, bool],
    tick_us: float,
) -> None:  # fmt: skip
    """One row of the episode log: what the controller saw beside the ground truth (total
    force, mean normal, slip speed, distance slid since the start, in contact)."""
    f_true, n_true, slip, slid, touching = truth
    c = p.contact
    valid = c is not None and c.valid
    f_meas = c.force_W if valid else np.zeros(3)  # type: ignore[union-attr]
    f_d = ep.f_d
    # an infeasible target's reference: the cone boundary about the CURRENT true normal (it
    # turns when the contact creeps over a curved object)
    f_ref = ep.f_ref
    if ep.feasible is False and f_d is not None and touching:
        f_ref = closest_direction_in_cone(f_d, n_true, ep.mu_ref)[0]
    nan = math.nan
    ep.log.append(
        t=t, q=q[ep.fs], v=v[ep.fs], tau=tau, f_meas_W=f_meas, f_true_W=f_true,
        normal_true_W=n_true,
        theta_meas=angle_between(f_meas, f_d) if f_d is not None else nan,
        theta_true=angle_between(f_true, f_d) if f_d is not None else nan,
        theta_meas_ref=angle_between(f_meas, f_ref) if f_ref is not None else nan,
        theta_true_ref=angle_between(f_true, f_ref) if f_ref is not None else nan,
        p=p.stability.p, y=p.stability.y,
        in_contact=float(touching and f_true @ n_true > 1e-3), slip_speed=slip,
        slip_distance=slid,
        contact_valid=float(valid), phase=PHASES.get(str(cmd.info.get("phase", "approach")), 0),
        nonfinite=float(bad), solver_failure=float(bool(cmd.info.get("solver_failure"))),
        fault_active=float(ep.faults.active(t)), tick_us=tick_us,
    )  # fmt: skip


def _meta(ep: _Episode) -> dict[str, Any]:
    """The episode's metadata: scenario, controller, targets, counts, faults, events."""
    sc, world, obj = ep.scenario, ep.setup.world, ep.setup.obj
    meta: dict[str, Any] = {
        "scenario": sc.model_dump(mode="json"),
        "controller": ep.controller.describe(),
        "finger": sc.finger,
        "desired_direction_W": None if ep.f_d is None else ep.f_d.tolist(),
        "reference_direction_W": None if ep.f_ref is None else ep.f_ref.tolist(),
        "feasible": ep.feasible,
        "t_direction": ep.t_direction,
        "friction_estimate": ep.mu_est,
        "reference_friction": ep.mu_ref,
        "normal_force_target": sc.target.normal_force,
        "force_feasible": ep.force_feasible,
        "normal_force_reachable": None if math.isnan(ep.fn_reachable) else ep.fn_reachable,
        "normal_force_clamped": ep.fn_target,
        "joint_friction": _friction_report(ep),
        "slip_threshold": SLIP_THRESHOLD,
        "mujoco_warnings": world.warnings(),
        "limits_tau_max": ep.limits.tau_max.tolist(),
        "counts": ep.counts,
        "faults": ep.faults.summary(),
        "fault_events": ep.events,
        "last_info": {
            k: v for k, v in ep.last_info.items() if isinstance(v, (int, float, str, bool))
        },
        "object": {"shape": obj.shape, "position": list(obj.position), "friction": obj.friction},
    }
    if ep.record_frames:
        meta["frames"] = ep.frames
    return meta


def _friction_report(ep: _Episode) -> dict[str, Any] | None:
    """The joints' identified friction at the end of the episode and at the first stable
    contact (None without an identification)."""
    p = ep.last_percept
    if p is None or p.friction is None:
        return None
    out: dict[str, Any] = {"final": p.friction.as_dict(), "at_contact": ep.friction_at_contact}
    return out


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
    ep = _setup(scenario, controller, hand or HandModel(), stability, record_frames)
    world, sensor, finger = ep.setup.world, ep.sensor, scenario.finger
    dt = world.timestep
    n_steps = round(scenario.duration / dt)
    control_every = max(1, round(1.0 / (scenario.control.control_hz * dt)))
    p_tip, R_tip = world.tip_pose(finger)
    for k in range(n_steps):
        t = world.time
        ep.faults.before_step(t)
        # the ground truth is read only when the sensor samples (150 Hz) or the loop ticks
        # (333 Hz), not at every physics step, and once for both. The sensor is advanced only
        # then too: between them it would neither sample (the condition below is its own)
        # nor be read, and the frames that arrived meanwhile are delivered at the next call
        # all the same. The tip pose is read only for a sample (the sensor ignores it
        # otherwise).
        due = t >= sensor.next_sample_time - 1e-9
        is_tick = k % control_every == 0
        if due or is_tick:
            cs = world.contacts(finger)
            if due:
                p_tip, R_tip = world.tip_pose(finger)
                latest = sensor.update(t, cs, p_tip, R_tip)
            else:
                latest = sensor.update(t, [], p_tip, R_tip)
            if is_tick:
                _tick(ep, t, latest, cs)
        world.step_physics()
    return ep.log.build(_meta(ep))
