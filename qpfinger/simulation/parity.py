"""Parity between the controller's model (pinocchio) and the simulated world (MuJoCo).

Both are built from the same URDF; this module proves that they agree, at random
configurations and velocities, on the joint-space inertia M(q) (armature included), the
gravity torques g(q), the bias torques h(q, v) = C(q, v) v + g(q), the fingertip positions and
the fingertip Jacobians; that the project's URDF has the kinematics of the upstream Allegro
description; and that every scene compiles and steps without MuJoCo warnings.
``qpfinger check-model`` prints these figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from qpfinger.hand.hand_model import HandModel
from qpfinger.resources import data_dir
from qpfinger.simulation.world import World, WorldSettings
from qpfinger.types import FINGERS, FloatArray

BOUNDS = {"M": 1e-8, "g": 1e-8, "h": 1e-8, "fk": 1e-8, "jacobian": 1e-8}
UPSTREAM_FK_BOUND = 1e-9

# Upstream (example-robot-data) names of the joints and tip frames, in the project's order.
UPSTREAM_JOINTS = [f"joint_{i}.0" for i in range(16)]
UPSTREAM_TIPS = {
    "index": "link_3.0_tip",
    "middle": "link_7.0_tip",
    "ring": "link_11.0_tip",
    "thumb": "link_15.0_tip",
}


@dataclass
class ParityReport:
    """Figures of a parity check (max abs differences) and whether all are in bounds."""

    configurations: int
    max_abs_diff: dict[str, float]
    upstream_fk_max_abs_diff: float | None
    scenes_ok: bool
    scene_warnings: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every figure is within its bound (an absent upstream model is not a fail)."""
        within = all(self.max_abs_diff[k] <= BOUNDS[k] for k in BOUNDS)
        up = self.upstream_fk_max_abs_diff
        return within and self.scenes_ok and (up is None or up <= UPSTREAM_FK_BOUND)

    def to_json(self) -> dict[str, object]:
        """The JSON object printed by ``qpfinger check-model --json``."""
        return {
            "configurations": self.configurations,
            "max_abs_diff": self.max_abs_diff,
            "upstream_fk_max_abs_diff": self.upstream_fk_max_abs_diff,
            "scenes_ok": self.scenes_ok,
        }


def _mujoco_terms(world: World, q: FloatArray, v: FloatArray) -> dict[str, FloatArray]:
    m, d = world.model, world.data
    world.reset(q, v)
    d.qfrc_applied[:] = 0.0
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    dof = world.dof_adr
    out: dict[str, FloatArray] = {"M": M[np.ix_(dof, dof)], "h": d.qfrc_bias[dof].copy()}
    fk, jac = [], []
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    for f in FINGERS:
        b = world.tip_body[f]
        fk.append(d.xpos[b].copy())
        mujoco.mj_jac(m, d, jacp, jacr, d.xpos[b], b)
        jac.append(np.vstack([jacp[:, dof], jacr[:, dof]]))
    out["fk"] = np.array(fk)
    out["jacobian"] = np.array(jac)
    world.reset(q, np.zeros(16))
    d.qfrc_applied[:] = 0.0
    mujoco.mj_forward(m, d)
    out["g"] = d.qfrc_bias[dof].copy()
    return out


def _pinocchio_terms(hand: HandModel, q: FloatArray, v: FloatArray) -> dict[str, FloatArray]:
    hand.update(q, v)
    out: dict[str, FloatArray] = {
        "M": hand.mass_matrix(),
        "h": hand.nonlinear_torques(),
        "g": hand.gravity_torques(),
    }
    fk, jac = [], []
    for f in FINGERS:
        kin = hand.finger_kinematics(f)
        fk.append(kin.p_tip)
        full = np.zeros((6, 16))
        s = hand.description.finger_slice(f)
        full[:3, s] = kin.J_v
        full[3:, s] = kin.J_w
        jac.append(full)
    out["fk"] = np.array(fk)
    out["jacobian"] = np.array(jac)
    return out


def upstream_urdf() -> Path | None:
    """Path of example-robot-data's Allegro right-hand URDF, or None if it is not installed."""
    import sys

    rel = "share/example-robot-data/robots/allegro_hand_description/urdf/allegro_right_hand.urdf"
    for base in sys.path:
        f = Path(base) / "cmeel.prefix" / rel
        if f.is_file():
            return f
    return None


def upstream_fk_difference(hand: HandModel, configurations: int, seed: int = 0) -> float | None:
    """Max abs difference of fingertip positions [m] and orientations between the project's
    URDF and the upstream one, at random configurations (None when upstream is absent)."""
    import pinocchio as pin

    path = upstream_urdf()
    if path is None:
        return None
    up = pin.buildModelFromUrdf(str(path))
    ud = up.createData()
    up_q = np.array([up.joints[up.getJointId(n)].idx_q for n in UPSTREAM_JOINTS])
    tips = {f: up.getFrameId(n) for f, n in UPSTREAM_TIPS.items()}
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(configurations):
        q = hand.random_configuration(rng)
        hand.update(q, np.zeros(16))
        qu = pin.neutral(up)
        qu[up_q] = q
        pin.framesForwardKinematics(up, ud, qu)
        for f in FINGERS:
            p, R = hand.tip_pose(f)
            o = ud.oMf[tips[f]]
            worst = max(
                worst, float(np.abs(p - o.translation).max()), float(np.abs(R - o.rotation).max())
            )
    return worst


def scene_warnings(duration: float = 1.0) -> dict[str, dict[str, int]]:
    """Compile every scene of ``sim/scenes``, step it ``duration`` [s] under gravity
    zero torque, and return the MuJoCo warnings of each (empty = clean)."""
    out: dict[str, dict[str, int]] = {}
    hand = HandModel()
    for scene in sorted((data_dir("sim") / "scenes").glob("*.xml")):
        world = World(hand.description, settings=WorldSettings(scene=scene.stem))
        world.reset(hand.neutral())
        world.step(np.zeros(16), round(duration / world.timestep))
        out[scene.stem] = world.warnings()
    return out


def check_parity(
    configurations: int = 100, seed: int = 0, upstream_configurations: int = 200
) -> ParityReport:
    """Run all parity checks (see the module docstring) and return their figures."""
    hand = HandModel()
    world = World(hand.description)
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(BOUNDS, 0.0)
    for _ in range(configurations):
        q = hand.random_configuration(rng)
        v = rng.uniform(-2.0, 2.0, 16)
        a = _mujoco_terms(world, q, v)
        b = _pinocchio_terms(hand, q, v)
        for k in worst:
            worst[k] = max(worst[k], float(np.abs(a[k] - b[k]).max()))
    warns = scene_warnings()
    return ParityReport(
        configurations=configurations,
        max_abs_diff=worst,
        upstream_fk_max_abs_diff=upstream_fk_difference(hand, upstream_configurations, seed),
        scenes_ok=all(not w for w in warns.values()),
        scene_warnings=warns,
    )
