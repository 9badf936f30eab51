"""Benchmark stages of the whole-hand grasp QP (``qpfinger bench``).

* ``control_tick_hand_qp_<N>`` (N = 1..4 contacts: thumb, index, middle, ring): one control
  tick of a grasp with N fingers holding the object: ``HandModel.update`` (16 joints), each
  fingertip's :class:`~qpfinger.perception.PerceptionChain` on a NEW frame (estimation,
  stability, the finger's dynamics at its contact) and
  :meth:`HandQPController.compute <qpfinger.control.qp.HandQPController.compute>` (every
  chain, contact and the object updated, the QP assembled, checked and solved). The state
  is the four-finger scenario's pre-grasp (``four_finger_sphere`` of ``grasp.toml``), each
  fingertip's frame the simulated uSkin's sample of its true contact there; the joint
  positions move by a small sinusoid from tick to tick, so that every tick recomputes.
* ``qp_hand_4``: the four-contact grasp QP alone (assembly + solve) on the same ticks.

The ratio ``control_tick_hand_qp_4_vs_1`` is measured in the same run.
"""

from __future__ import annotations

import gc
import time
from dataclasses import replace
from typing import Any

import numpy as np

from qpfinger.experiments.timing import summary

GRASP_SCENARIO = "four_finger_sphere"
"""The grasp-suite scenario whose pre-grasp the stages replay."""
ORDER = ("thumb", "index", "middle", "ring")


def bench_hand_qp(n_ticks: int, hand: Any, seed: int = 0) -> dict[str, dict[str, float]]:
    """The stages of the module docstring, ``n_ticks`` timed ticks each (after a warm-up)."""
    from qpfinger.control.factory import build_grasp_controller
    from qpfinger.perception import ForceFilter, ModelResidualMonitor, PerceptionChain
    from qpfinger.scenario import load_grasp_suite
    from qpfinger.simulation.grasp_world import build_grasp_episode, shape_inertia
    from qpfinger.simulation.sensor_calibration import calibrated_estimator
    from qpfinger.stability import StabilityClassifier
    from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor
    from qpfinger.tactile.sensor_monitor import SensorMonitor
    from qpfinger.types import ObjectState, Observation

    sc = load_grasp_suite("grasp").get(GRASP_SCENARIO)
    setup = build_grasp_episode(sc, hand)
    world = setup.world
    world.reset(setup.q_start)
    frames, chains = {}, {}
    for f in ORDER:
        layout = TaxelLayout.load(f, description=hand.description)
        sensor = XelaSensor(layout, TactileSensorSettings(calibrated=True, seed=seed))
        estimator, _ = calibrated_estimator(layout, sensor.settings, "ideal", hand)
        s = sensor.settings
        fs = hand.description.finger_slice(f)
        chains[f] = PerceptionChain(
            f, hand, estimator, StabilityClassifier.default(f),
            SensorMonitor(s.rate_hz, s.full_scale, s.noise_std),
            ModelResidualMonitor(hand.model.damping[hand.idx_v[fs]]), setup.contact_points_E[f],
            ForceFilter(),
        )  # fmt: skip
        frames[f] = sensor.measure(0.0, world.contacts(f), *world.tip_pose(f))
    pos, R = world.object_pose("object")
    obj = ObjectState(pos, R, np.zeros(3), np.zeros(3))
    o = sc.object
    limits = {f: hand.limits(f) for f in ORDER}
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0.0, 2.0 * np.pi, 16)
    out: dict[str, dict[str, float]] = {}
    perf = time.perf_counter_ns
    for count in range(1, 5):
        fingers = ORDER[:count]
        ctrl = build_grasp_controller("qp_grasp.toml", fingers)
        ctrl.set_object(o.mass, shape_inertia(o.shape, o.size, o.mass))
        ctrl.reset({f: -setup.surface_normals[f] for f in fingers})
        for c in chains.values():
            c.reset()
        ticks: list[float] = []
        qp: list[float] = []
        warm = max(10, n_ticks // 5)
        gc.disable()
        try:
            for k in range(warm + n_ticks):
                t = 0.003 * (k + 1)
                q = setup.q_start + 0.002 * np.sin(phases + 20.0 * t)
                t0 = perf()
                hand.update(q, np.zeros(16))
                obs = {}
                for f in fingers:
                    frame = replace(frames[f], timestamp=t, received=t)
                    p = chains[f].update(frame, t, None)
                    obs[f] = Observation(
                        t=t, finger=f, kinematics=p.kinematics, limits=limits[f],
                        tactile=p.frame, contact=p.contact, stability=p.stability,
                        q_target=q[hand.description.finger_slice(f)], desired_direction_W=None,
                        normal_force_target=sc.contacts[f].target.normal_force,
                        friction_estimate=sc.friction_estimate, sensor_fault=p.fault,
                        torque_bias=p.torque_bias,
                    )  # fmt: skip
                ctrl.compute(obs, obj)
                t1 = perf()
                if count == 4:  # the QP alone, on the state this tick left
                    t2 = perf()
                    ctrl.solver.solve(ctrl.formulation.assemble())
                    t3 = perf()
                if k >= warm:
                    ticks.append((t1 - t0) / 1e3)
                    if count == 4:
                        qp.append((t3 - t2) / 1e3)
        finally:
            gc.enable()
        out[f"control_tick_hand_qp_{count}"] = summary(ticks)
        if count == 4:
            out["qp_hand_4"] = summary(qp)
    return out
