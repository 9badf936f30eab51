"""The closed loop of a grasp: ``run_grasp_episode(scenario, controller) -> GraspEpisodeLog``.

The world is the grasp scenario's (:mod:`qpfinger.simulation.grasp_world`): the free object
in the air, every fingertip touching it at the pre-grasp. Per physics step each fingertip's
simulated uSkin is offered its ground truth and samples when due; per control tick:

1. the joint state updates the controller's hand model once;
2. every fingertip's latest ARRIVED frame (the fault finger's through the fault injector)
   goes through its own :class:`~qpfinger.perception.PerceptionChain` (the chain runs once
   per fingertip): contact estimate, stability, the finger's dynamics at its contact;
3. each contact's desired direction is fixed at its first stable valid estimate (its
   ``contacts.<finger>.target``, as the single-finger schema's), with its feasible reference
   (the closest direction in the cone of the friction estimate less the margin, about the
   TRUE normal then);
4. the controller: a :class:`~qpfinger.control.qp.HandQPController` gets every finger's
   :class:`~qpfinger.types.Observation` and the object's pose and twist (the simulator's
   ground truth: no object-pose estimator is modelled) and returns every finger's torques;
   a mapping finger -> :class:`~qpfinger.control.Controller` (the per-finger baseline) is
   called finger by finger;
5. every finger's command is guarded (finite, within the limits); unused fingers are held.

The log (:class:`GraspEpisodeLog`) keeps per tick the object's pose and, per contact, the
measured and true force directions against the feasible target, the true and measured normal
force and the distance slid; :mod:`qpfinger.experiments.grasp_metrics` turns it into numbers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, cast

import numpy as np

from qpfinger.control.controller import Controller
from qpfinger.control.qp.hand_qp_controller import HandQPController
from qpfinger.control.safety import guard_torques
from qpfinger.geometry import angle_between, closest_direction_in_cone
from qpfinger.hand.hand_model import HandModel
from qpfinger.loop import HoldController, TargetSpec
from qpfinger.perception import ForceFilter, ModelResidualMonitor, PerceptionChain
from qpfinger.scenario import GraspScenario
from qpfinger.simulation.faults import FaultInjector
from qpfinger.simulation.grasp_world import build_grasp_episode, check_torques, shape_inertia
from qpfinger.simulation.runner import target_spec
from qpfinger.simulation.scenario_world import FLEXION_JOINTS
from qpfinger.simulation.sensor_calibration import calibrated_estimator
from qpfinger.tactile.sensor_monitor import SensorMonitor
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import FloatArray, ObjectState, Observation, TactileFrame

PER_CONTACT_SERIES = (
    "theta_meas", "theta_true", "normal_force_true", "normal_force_meas", "slip_distance",
    "in_contact", "contact_valid",
)  # fmt: skip
"""The per-contact series of a grasp log (``<series>:<finger>``)."""
PRESS = 0.1
"""[rad] the per-finger baseline's PD target lies this far beyond the pre-grasp (flexion)."""


@dataclass
class GraspEpisodeLog:
    """Time series and metadata of one grasp episode.

    Attributes:
        series: ``t`` [s], ``object_position`` (T, 3) [m], ``object_rotation`` (T, 3, 3),
            ``q`` (T, 16) [rad], ``tau`` (T, 16) [N m], ``nonfinite`` (T,), ``fallback`` (T,),
            ``tick_us`` (T,),
            and per contact ``<name>:<finger>`` for the names of :data:`PER_CONTACT_SERIES`
            (angles [rad] to the contact's feasible target; forces [N], the measured one in
            newtons only when the sensor is calibrated; distance slid [m]), and per contact
            the (T, 3) vectors ``f_meas``, ``f_true``, ``force_qp`` (the force the hand QP
            planned; NaN for other controllers), ``reference`` (the feasible target) and
            ``p_contact`` (the estimated contact point [m]).
        meta: scenario, controller, fingers, targets and their feasibility, counts, faults.
    """

    series: dict[str, FloatArray]
    meta: dict[str, Any] = field(default_factory=dict)


def _sensor_settings(scenario: GraspScenario, index: int) -> TactileSensorSettings:
    base = TactileSensorSettings()
    sc = scenario.sensor
    return TactileSensorSettings(
        rate_hz=sc.rate_hz, latency_s=sc.latency_s, noise_std=base.noise_std * sc.noise_scale,
        calibrated=sc.calibrated, seed=scenario.seed * 10 + index,
    )  # fmt: skip


def _target(scenario: GraspScenario, finger: str) -> TargetSpec:
    """The contact's target as the loop's :class:`~qpfinger.loop.TargetSpec` (the
    one-finger conversion, :func:`~qpfinger.simulation.runner.target_spec`, reads only a
    ``target`` table)."""
    return target_spec(cast(Any, SimpleNamespace(target=scenario.contacts[finger].target)))


def run_grasp_episode(
    scenario: GraspScenario,
    controller: HandQPController | dict[str, Controller],
    hand: HandModel | None = None,
    stability: Any | None = None,
) -> GraspEpisodeLog:
    """Run one grasp episode (see the module docstring); ``stability``: a classifier whose
    model every fingertip's own classifier uses (default: the bundled model).

    Raises:
        ConfigError: a pre-grasp that does not touch, an object the torques cannot hold.
    """
    from qpfinger.stability import StabilityClassifier

    hand = hand or HandModel()
    model = stability.model if stability is not None else None
    fingers: list[str] = [str(f) for f in scenario.fingers]
    setup = build_grasp_episode(scenario, hand)
    check_torques(scenario, hand, setup)
    world = setup.world
    sensors, chains = {}, {}
    for i, f in enumerate(fingers):
        layout = TaxelLayout.load(f, description=hand.description)
        sensor = XelaSensor(layout, _sensor_settings(scenario, i))
        estimator, _ = calibrated_estimator(layout, sensor.settings, scenario.sensor.calibration,
                                            hand)  # fmt: skip
        s = sensor.settings
        fs = hand.description.finger_slice(f)
        sensors[f] = sensor
        # one classifier per fingertip (each keeps its own window of frames)
        classifier = (StabilityClassifier.default(f) if model is None
                      else StabilityClassifier(model, f))  # fmt: skip
        chains[f] = PerceptionChain(
            f, hand, estimator, classifier, SensorMonitor(s.rate_hz, s.full_scale, s.noise_std),
            ModelResidualMonitor(hand.model.damping[hand.idx_v[fs]]), setup.contact_points_E[f],
            ForceFilter(),
        )  # fmt: skip
    fault_finger = scenario.fault_finger
    faults = FaultInjector(scenario.faults, world, sensors[fault_finger], scenario.seed,
                           scenario.mismatch)  # fmt: skip
    o = scenario.object
    inward = {f: -setup.surface_normals[f] for f in fingers}
    if isinstance(controller, HandQPController):
        inertia = (np.diag(o.inertia_estimate) if o.inertia_estimate is not None
                   else shape_inertia(o.shape, o.size, o.estimated_mass))  # fmt: skip
        controller.set_object(o.estimated_mass, inertia)
        controller.reset(inward)
        margin = float(controller.describe()["friction_margin"])
        described = controller.describe()
    else:
        for finger_controller in controller.values():
            finger_controller.reset()
        margin = 0.0
        described = {f: c.describe() for f, c in controller.items()}
    world.reset(setup.q_start)
    q_hold = setup.q_start.copy()
    q_target = {}
    for f in fingers:
        qt = setup.q_start[hand.description.finger_slice(f)].copy()
        qt[list(FLEXION_JOINTS[f])] += PRESS
        q_target[f] = np.clip(qt, hand.q_min[hand.description.finger_slice(f)],
                              hand.q_max[hand.description.finger_slice(f)])  # fmt: skip
    limits = {f: hand.limits(f) for f in fingers}
    targets = {f: _target(scenario, f) for f in fingers}
    hold = HoldController()
    mu_est = scenario.friction_estimate
    mu_ref = max(1e-3, mu_est - margin)
    dt = world.timestep
    n_steps = round(scenario.duration / dt)
    every = max(1, round(1.0 / (scenario.control.control_hz * dt)))
    rows: dict[str, list[Any]] = {}

    def put(name: str, value: Any) -> None:
        rows.setdefault(name, []).append(value)

    f_d: dict[str, FloatArray | None] = dict.fromkeys(fingers)
    f_ref: dict[str, FloatArray | None] = dict.fromkeys(fingers)
    feasible: dict[str, bool | None] = dict.fromkeys(fingers)
    latest: dict[str, TactileFrame | None] = dict.fromkeys(fingers)
    tau_held: dict[str, FloatArray | None] = dict.fromkeys(fingers)
    counts = {"nonfinite_commands": 0, "solver_failures": 0, "fallbacks": 0}
    tips = {f: world.tip_pose(f) for f in fingers}
    slid0 = {f: 0.0 for f in fingers}
    last_info: dict[str, Any] = {}
    for k in range(n_steps):
        t = world.time
        faults.before_step(t)
        tick = k % every == 0
        cs_all = {}
        for f in fingers:
            sensor = sensors[f]
            due = t >= sensor.next_sample_time - 1e-9
            if due or tick:
                cs = world.contacts(f)
                cs_all[f] = cs
                if due:
                    tips[f] = world.tip_pose(f)
                    frame = sensor.update(t, cs, *tips[f])
                else:
                    frame = sensor.update(t, [], *tips[f])
                if frame is not None:
                    latest[f] = frame
        if not tick:
            world.step_physics()
            continue
        t0 = time.perf_counter()
        st = world.joint_state()
        hand.update(st.q, st.v)
        observations: dict[str, Observation] = {}
        percepts = {}
        for f in fingers:
            frame = latest[f]
            if f == fault_finger:
                frame = faults.filter_frame(frame, t)
            p = chains[f].update(frame, t, tau_held[f])
            percepts[f] = p
            c = p.contact
            cs = cs_all.get(f, [])
            first_stable = f_d[f] is None and c is not None and c.valid and p.stability.y == 1
            if (
                first_stable
                and c is not None
                and (not targets[f].needs_measured_force or np.linalg.norm(c.force_W) > 0)
            ):
                d = targets[f].desired_direction(c, p.kinematics.R_WE)
                n_true = np.mean([x.normal for x in cs], axis=0) if cs else c.normal_W
                f_d[f] = d
                f_ref[f], feasible[f] = closest_direction_in_cone(d, n_true, mu_ref)
            observations[f] = Observation(
                t=t, finger=f, kinematics=p.kinematics, limits=limits[f], tactile=p.frame,
                contact=p.contact, stability=p.stability, q_target=q_target[f],
                desired_direction_W=f_d[f],
                normal_force_target=scenario.contacts[f].target.normal_force,
                friction_estimate=mu_est, sensor_fault=p.fault, torque_bias=p.torque_bias,
            )  # fmt: skip
        pos, R = world.object_pose("object")
        v_o, w_o = world.object_twist("object")
        if isinstance(controller, HandQPController):
            faults.before_compute(controller, t)
            taus, info = controller.compute(observations, ObjectState(pos, R, v_o, w_o))
            faults.after_compute(controller, t)
        else:
            taus, info = {}, {}
            for f, finger_controller in controller.items():
                cmd = finger_controller.compute(observations[f])
                taus[f] = cmd.tau
                info.update({f"{key}:{f}": v for key, v in cmd.info.items()})
        if info.get("solver_failure"):
            counts["solver_failures"] += 1
        if info.get("fallback"):
            counts["fallbacks"] += 1
        tau16 = hold.torques(hand.gravity_torques(), st.q, st.v, q_hold)
        bad = False
        for f in fingers:
            tau, verdict = guard_torques(taus.get(f), limits[f], observations[f].kinematics.g)
            if verdict == "nonfinite":
                counts["nonfinite_commands"] += 1
                bad = True
            tau16[hand.description.finger_slice(f)] = tau
            tau_held[f] = tau
        tau16 = np.clip(tau16, -hand.tau_max, hand.tau_max)
        world.set_torques(tau16)
        tick_us = (time.perf_counter() - t0) * 1e6
        last_info = info
        put("t", t)
        put("object_position", pos)
        put("object_rotation", R)
        put("q", np.asarray(st.q, dtype=float).copy())
        put("tau", tau16.copy())
        put("nonfinite", float(bad))
        put("fallback", float(bool(info.get("fallback"))))
        put("tick_us", tick_us)
        for f in fingers:
            cs = cs_all.get(f, [])
            f_true = np.sum([x.force for x in cs], axis=0) if cs else np.zeros(3)
            n_true = np.mean([x.normal for x in cs], axis=0) if cs else np.full(3, math.nan)
            est = percepts[f].contact
            valid = est is not None and est.valid
            f_meas = est.force_W if est is not None and valid else np.zeros(3)
            ref = f_ref[f]
            wanted = f_d[f]
            if feasible[f] is False and wanted is not None and cs:
                ref = closest_direction_in_cone(wanted, n_true, mu_ref)[0]
            slid = world.slide_distance(f, cs)
            f_qp = info.get(f"force_qp:{f}")
            put(f"force_qp:{f}", np.asarray(f_qp, dtype=float) if f_qp is not None
                else np.full(3, math.nan))  # fmt: skip
            put(f"f_meas:{f}", np.asarray(f_meas, dtype=float))
            put(f"p_contact:{f}", observations[f].kinematics.p_point.copy())
            put(f"f_true:{f}", f_true)
            put(f"reference:{f}", ref if ref is not None else np.full(3, math.nan))
            put(f"theta_meas:{f}", angle_between(f_meas, ref) if ref is not None else math.nan)
            put(f"theta_true:{f}", angle_between(f_true, ref) if ref is not None else math.nan)
            put(f"normal_force_true:{f}", float(f_true @ n_true) if cs else 0.0)
            in_newtons = est is not None and valid and est.in_newtons
            fn_meas = float(f_meas @ est.normal_W) if est is not None and in_newtons else math.nan
            put(f"normal_force_meas:{f}", fn_meas)
            put(f"slip_distance:{f}", slid - slid0[f])
            put(f"in_contact:{f}", float(bool(cs)))
            put(f"contact_valid:{f}", float(valid))
        world.step_physics()
    series = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    meta = {
        "scenario": scenario.model_dump(mode="json"),
        "controller": described,
        "fingers": fingers,
        "desired_direction_W": {f: None if d is None else d.tolist() for f, d in f_d.items()},
        "feasible": feasible,
        "normal_force_target": {f: scenario.contacts[f].target.normal_force for f in fingers},
        "friction_estimate": mu_est,
        "reference_friction": mu_ref,
        "initial_object_position": list(setup.obj.position),
        "initial_object_rotation": np.asarray(series["object_rotation"][0]).tolist(),
        "counts": counts,
        "faults": faults.summary(),
        "mujoco_warnings": world.warnings(),
        "last_info": {k: v for k, v in last_info.items() if isinstance(v, (int, float, str, bool))},
    }
    return GraspEpisodeLog(series, meta)
