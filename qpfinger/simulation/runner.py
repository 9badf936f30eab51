"""The MuJoCo world around the control loop: ``run_episode(scenario, controller) -> EpisodeLog``.

Per physics step (1 kHz by default) the simulated sensor is offered the ground truth and
samples when due (150 Hz, with latency); per control tick (333 Hz) the world:

1. reads the joint state and the latest tactile frame that has ARRIVED, passed through the
   fault injector (the world's edge);
2. hands both to the :class:`~qpfinger.loop.ControlLoop` (perception, target, controller,
   safety guard, the other fingers held, the controller log: the tick every world shares)
   and applies the 16 torques it returns until the next tick;
3. records the ground truth beside it (true contact force and normal, angles to the target,
   slip speed and distance, fault windows): the simulation's own record.

The episode's :class:`~qpfinger.simulation.episode_log.EpisodeLog` holds both records.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpfinger.control.controller import Controller
from qpfinger.geometry import angle_between, closest_direction_in_cone
from qpfinger.hand.hand_model import HandModel
from qpfinger.loop import ControlLoop, FingerLoop, TargetSpec
from qpfinger.loop.series_builder import SeriesBuilder
from qpfinger.perception import PerceptionChain
from qpfinger.scenario.schema import Scenario
from qpfinger.simulation.episode_log import GROUND_TRUTH_SERIES, EpisodeLog
from qpfinger.simulation.faults import FaultInjector
from qpfinger.simulation.scenario_world import EpisodeSetup, build_episode
from qpfinger.simulation.sensor_calibration import calibrated_estimator
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import ContactPoint, FloatArray, JointState, TactileFrame

SLIP_THRESHOLD = 1e-3
"""Ground-truth sliding speed [m/s] above which a contact slips (the classifier's labels use
it; the episodes' success counts the distance slid, ``slip_distance``)."""

_NAN3 = np.full(3, np.nan)

TickTap = Callable[
    [ControlLoop, float, JointState, Mapping[str, "TactileFrame | None"], FloatArray], None
]
"""Observer of one tick at the world's edge: (loop, t, joint state, frames, torques sent)."""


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


def target_spec(scenario: Scenario) -> TargetSpec:
    """The scenario's ``[target]`` as the loop's target specification."""
    tg = scenario.target
    axis = tg.axis if isinstance(tg.axis, str) else tuple(float(x) for x in tg.axis)
    direction = None if tg.direction is None else tuple(float(x) for x in tg.direction)
    return TargetSpec(tg.frame, float(tg.angle), axis, direction, float(tg.normal_force))  # type: ignore[arg-type]


@dataclass
class _Episode:
    """One episode: the world's side (world, sensor, faults), the loop, the ground truth."""

    scenario: Scenario
    loop: ControlLoop
    setup: EpisodeSetup
    sensor: XelaSensor
    faults: FaultInjector
    mu_ref: float
    truth: SeriesBuilder
    tap: TickTap | None = None
    f_ref: FloatArray | None = None
    feasible: bool | None = None


def scenario_loop(
    scenario: Scenario, controller: Controller, hand: HandModel, setup: EpisodeSetup,
    sensor: XelaSensor, stability: Any = None, compute_hook: Any = None,
    record_frames: bool = False,
) -> ControlLoop:  # fmt: skip
    """The control loop of a scenario: the finger's perception chain (the scenario's
    calibration mode for this sensor, the sensor's spec for its monitor), target and
    controller, the other fingers held at ``setup.q_hold``. Every world of the scenario (the
    MuJoCo runner, the hardware loop against the simulated devices) drives this loop."""
    if stability is None:
        from qpfinger.stability import StabilityClassifier

        stability = StabilityClassifier.default()
    finger = scenario.finger
    layout = TaxelLayout.load(finger, description=hand.description)
    # the scenario's calibration mode: raw counts, the ideal sensor, a calibration fitted for
    # this sensor on the calibration rig (cached), or a calibration file
    estimator, _ = calibrated_estimator(layout, sensor.settings, scenario.sensor.calibration, hand)
    # what a real stream would describe the same way: rate, taxels, saturation, noise
    perception = PerceptionChain.for_sensor(
        finger, hand, estimator, stability, sensor.spec, setup.contact_point_E
    )
    spec = FingerLoop(finger, controller, perception, target_spec(scenario), setup.q_target,
                      scenario.friction_estimate, hand.limits(finger))  # fmt: skip
    dt = setup.world.timestep
    control_every = max(1, round(1.0 / (scenario.control.control_hz * dt)))
    n_ticks = round(scenario.duration / dt) // control_every + 2
    return ControlLoop(hand, [spec], setup.q_hold, compute_hook=compute_hook,
                       record_frames=record_frames, capacity=n_ticks)  # fmt: skip


def _setup(
    scenario: Scenario, controller: Controller, hand: HandModel, stability: Any,
    record_frames: bool,
) -> _Episode:  # fmt: skip
    """World, sensor, faults and the control loop of a scenario (reset for the episode)."""
    setup = build_episode(scenario, hand)
    layout = TaxelLayout.load(scenario.finger, description=hand.description)
    sensor = XelaSensor(layout, sensor_settings(scenario))
    faults = FaultInjector(scenario.faults, setup.world, sensor, scenario.seed, scenario.mismatch)
    loop = scenario_loop(scenario, controller, hand, setup, sensor, stability, faults,
                         record_frames)  # fmt: skip
    setup.world.reset(setup.q_start)
    dt = setup.world.timestep
    control_every = max(1, round(1.0 / (scenario.control.control_hz * dt)))
    n_ticks = round(scenario.duration / dt) // control_every + 2
    mu_ref = loop.finger(scenario.finger).reference_friction
    return _Episode(scenario, loop, setup, sensor, faults, mu_ref,
                    SeriesBuilder(GROUND_TRUTH_SERIES, n_ticks))  # fmt: skip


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


def _tick(ep: _Episode, t: float, latest: TactileFrame | None, cs: list[ContactPoint]) -> None:
    """One control tick: the loop's torques applied, the ground truth recorded."""
    world, sc, loop = ep.setup.world, ep.scenario, ep.loop
    finger = sc.finger
    f_true, n_true, slip = _ground_truth(cs)
    slid = world.slide_distance(finger, cs)
    t0 = time.perf_counter()
    state = world.joint_state()
    frames: dict[str, TactileFrame | None] = {finger: ep.faults.filter_frame(latest, t)}
    tau16 = loop.tick(t, state, frames)
    world.set_torques(tau16)
    world_tick_us = (time.perf_counter() - t0) * 1e6
    if ep.tap is not None:
        ep.tap(loop, t, state, frames, tau16)
    f_d = loop.target(finger)
    if f_d is not None and ep.feasible is None:  # fixed at this tick: its feasible reference
        obs = loop.observation
        assert obs is not None
        c = obs[finger].contact
        assert c is not None
        ep.f_ref, ep.feasible = closest_direction_in_cone(
            f_d, n_true if cs else c.normal_W, ep.mu_ref
        )
    touching = bool(cs)
    # an infeasible target's reference: the cone boundary about the CURRENT true normal (it
    # turns when the contact creeps over a curved object)
    f_ref = ep.f_ref
    if ep.feasible is False and f_d is not None and touching:
        f_ref = closest_direction_in_cone(f_d, n_true, ep.mu_ref)[0]
    f_meas = loop.measured_force(finger)
    nan = math.nan
    i, rec = ep.truth.next_row()
    rec["f_true_W"][i] = f_true
    rec["normal_true_W"][i] = n_true
    rec["theta_true"][i] = angle_between(f_true, f_d) if f_d is not None else nan
    rec["theta_meas_ref"][i] = angle_between(f_meas, f_ref) if f_ref is not None else nan
    rec["theta_true_ref"][i] = angle_between(f_true, f_ref) if f_ref is not None else nan
    rec["in_contact"][i] = float(touching and f_true @ n_true > 1e-3)
    rec["slip_speed"][i] = slip
    rec["slip_distance"][i] = slid
    rec["fault_active"][i] = float(ep.faults.active(t))
    rec["world_tick_us"][i] = world_tick_us


def _meta(ep: _Episode) -> dict[str, Any]:
    """The ground truth's metadata: scenario, reference direction, slip threshold, MuJoCo
    warnings, fault windows, object."""
    sc, world, obj = ep.scenario, ep.setup.world, ep.setup.obj
    return {
        "scenario": sc.model_dump(mode="json"),
        "reference_direction_W": None if ep.f_ref is None else ep.f_ref.tolist(),
        "feasible": ep.feasible,
        "slip_threshold": SLIP_THRESHOLD,
        "mujoco_warnings": world.warnings(),
        "faults": ep.faults.summary(),
        "object": {"shape": obj.shape, "position": list(obj.position), "friction": obj.friction},
    }


def run_episode(
    scenario: Scenario,
    controller: Controller,
    hand: HandModel | None = None,
    stability: Any | None = None,
    record_frames: bool = False,
    tap: TickTap | None = None,
) -> EpisodeLog:
    """Run one episode of ``scenario`` with ``controller`` and return its log.

    Args:
        scenario: the validated scenario.
        controller: any :class:`~qpfinger.control.Controller`.
        hand: the controller's model (default: the bundled hand, nominal).
        stability: the contact-stability classifier (default: the bundled model).
        record_frames: also keep every tactile frame (meta gets no arrays; see
            ``EpisodeLog.meta["frames"]`` -> list of (t, counts)).
        tap: called after every tick with what crossed the world's edge: ``tap(loop, t,
            joint_state, frames, torques)`` (e.g. to record a run for replay).
    """
    ep = _setup(scenario, controller, hand or HandModel(), stability, record_frames)
    ep.tap = tap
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
    truth = ep.truth.arrays()
    return EpisodeLog.of(ep.loop.log(), truth, _meta(ep))
