"""Creep of the simulated contact: how fast a fingertip slides under a HELD load inside the
friction cone, where a real contact sticks.

A fingertip of the hand is pressed on an object of the scenario schema's shapes, placed as a
scenario places it, by the force law of the stability data set

    tau = g(q) + J_v(q)^T f_cmd - D v + N (K_0 (q_0 - q) - D_0 v),   N = I - J_v^T (J_v^T)^+

with J_v the linear Jacobian of the ground-truth contact point and f_cmd = f_n n + rho mu f_n t
(n the true contact normal into the object, t a fixed tangent, rho < 1: inside the cone). The
load ramps up for ``ramp_s``, settles for ``settle_s``, then is held for ``hold_s``; the creep
is the distance the fingertip slid over the object during the hold
(:meth:`World.slide_distance`) divided by the hold time [m/s], and the largest slip speed
seen then. With rho > 1 the same rig checks that a load OUTSIDE the cone still slides.

Used by ``tests/test_world.py`` and to choose the contact's solver settings (``docs/sweeps.md``,
"Slip that is slip").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpfinger.hand import HandModel
from qpfinger.scenario import Scenario
from qpfinger.scenario.sweep import APPROACH_PRESETS, NOMINAL_SIZE
from qpfinger.simulation.scenario_world import build_episode

APPROACH: dict[str, tuple[float, float, float, float]] = {
    f: APPROACH_PRESETS[(f, "pad_centre")]["q_contact"]
    for f in ("index", "middle", "ring", "thumb")
}
"""Finger joints [rad] at first touch of the pad centre (the sweeps' presets)."""


@dataclass(frozen=True)
class CreepResult:
    """One held load.

    Attributes:
        creep_speed: distance slid during the hold / hold time [m/s].
        slid: distance slid during the hold [m].
        max_slip_speed: largest ground-truth slip speed during the hold [m/s].
        friction_ratio: mean |f_t| / (mu f_n) of the true force during the hold [-].
        normal_force: mean true normal force during the hold [N].
        in_contact: the contact held during the whole hold.
    """

    creep_speed: float
    slid: float
    max_slip_speed: float
    friction_ratio: float
    normal_force: float
    in_contact: bool


def measure_creep(
    finger: str = "index",
    shape: str = "box",
    normal_force: float = 1.0,
    ratio: float = 0.8,
    friction: float = 0.8,
    tangent_angle: float = 0.0,
    ramp_s: float = 0.2,
    settle_s: float = 0.3,
    hold_s: float = 1.0,
    hand: HandModel | None = None,
    options: dict[str, float] | None = None,
) -> CreepResult:
    """Press, hold, and measure how far the fingertip slides (see the module docstring).

    Args:
        finger: the finger.
        shape: object shape (its nominal size; a box face, a cylinder or capsule across the
            fingertip, a sphere).
        normal_force: held normal force f_n [N].
        ratio: held tangential force as a fraction rho of the friction limit mu f_n [-].
        friction: the object's friction coefficient mu [-].
        tangent_angle: direction of the tangential force about n, from the fingertip's axis
            [rad].
        ramp_s, settle_s, hold_s: durations of the ramp, the settling and the hold [s].
        hand: the hand model (default: the bundled hand).
        options: MuJoCo ``model.opt`` fields to set on the built world (e.g.
            ``{"noslip_iterations": 0}``), to compare solver settings.
    """
    hand = hand or HandModel()
    scenario = Scenario.model_validate(
        {
            "name": "creep",
            "finger": finger,
            "object": {"shape": shape, "size": NOMINAL_SIZE[shape], "friction": friction},
            "approach": {"q_contact": APPROACH[finger]},
        }
    )
    setup = build_episode(scenario, hand)
    world = setup.world
    for key, value in (options or {}).items():
        setattr(world.model.opt, key, value)
    sl = hand.description.finger_slice(finger)
    q0 = setup.q_start.copy()
    q0[sl] = APPROACH[finger]
    world.reset(q0)
    dt = world.timestep
    d_joint, k0, d0 = 0.01, 0.05, 0.005
    others = np.ones(16, dtype=bool)
    others[sl] = False
    n_ramp, n_settle, n_hold = (round(x / dt) for x in (ramp_s, settle_s, hold_s))
    slid0 = 0.0
    slips: list[float] = []
    ratios: list[float] = []
    forces: list[float] = []
    held = True
    tdir: np.ndarray | None = None
    for k in range(n_ramp + n_settle + n_hold + 1):
        cs = world.contacts(finger)
        slid = world.slide_distance(finger, cs)
        if k == n_ramp + n_settle:
            slid0 = slid
        jst = world.joint_state()
        hand.update(jst.q, jst.v)
        p_tip, R = world.tip_pose(finger)
        fn_true = sum(float(c.force @ c.normal) for c in cs) if cs else 0.0
        if cs:
            pc = np.mean([c.position for c in cs], axis=0)
            n = np.mean([c.normal for c in cs], axis=0)
            n /= np.linalg.norm(n)
        else:
            pc = p_tip + R @ setup.contact_point_E
            n = R @ np.array([1.0, 0.0, 0.0])
        if k > n_ramp + n_settle:
            if fn_true <= 0.05 * normal_force:
                held = False
            f_true = sum((c.force for c in cs), np.zeros(3))
            ft = f_true - (f_true @ n) * n
            slips.append(max((c.slip_speed for c in cs), default=0.0))
            ratios.append(float(np.linalg.norm(ft)) / max(friction * fn_true, 1e-9))
            forces.append(fn_true)
        if k == n_ramp + n_settle + n_hold:
            break
        z = R[:, 2] - (R[:, 2] @ n) * n
        z /= np.linalg.norm(z)
        t_now = math.cos(tangent_angle) * z + math.sin(tangent_angle) * np.cross(n, z)
        if tdir is None or k <= n_ramp:
            tdir = t_now
        s = min(1.0, (k + 1) / max(n_ramp, 1))
        f_cmd = s * normal_force * (n + ratio * friction * tdir)
        kin = hand.finger_kinematics(finger, R.T @ (pc - p_tip))
        J = kin.J_v
        N = np.eye(4) - J.T @ np.linalg.pinv(J.T)
        tau = hand.gravity_torques()
        tau[others] += 2.0 * (q0[others] - jst.q[others]) - 0.05 * jst.v[others]
        tau[sl] = (
            kin.g
            + J.T @ f_cmd
            - d_joint * kin.v
            + N @ (k0 * (np.asarray(APPROACH[finger]) - kin.q) - d0 * kin.v)
        )
        world.step(tau)
    slid_hold = world.slide_distance(finger) - slid0
    return CreepResult(
        creep_speed=slid_hold / hold_s,
        slid=slid_hold,
        max_slip_speed=float(max(slips, default=0.0)),
        friction_ratio=float(np.mean(ratios)) if ratios else float("nan"),
        normal_force=float(np.mean(forces)) if forces else 0.0,
        in_contact=held,
    )
