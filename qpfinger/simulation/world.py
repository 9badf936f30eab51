"""The MuJoCo world: the hand from the SAME URDF as the controller's model, torque motors,
soft sensorised fingertips, the scenario's objects, and ground truth at the fingertips.

Only this package imports mujoco. The world is built with MjSpec:

1. the scene (``sim/scenes/<name>.xml``: options, lights, floor or table, a ``hand_mount``
   frame);
2. the hand URDF (``urdf/``) attached at ``hand_mount``; each fingertip's URDF collision
   (cylinder + two spheres, URDF has no capsule) is replaced by one capsule from the hand
   description, the armature is set from it, and a motor per joint is added with
   ``ctrlrange = forcerange = +-effort`` (the torque caps of the URDF);
3. the objects of the scenario (box, cylinder, sphere, capsule; fixed or free).

Collision filtering: only fingertips touch objects (contype 1 / conaffinity 0 on the tips,
contype 2 / conaffinity 3 on objects, floor and table); the overlapping link boxes of the
URDF never collide (FACTS.md: left on, they produce 1e16 N self-contacts).

Soft fingertip contact: the silicone skin of the uSkin is modelled by ``solref = (0.02, 1)``
(time constant 20 ms, critically damped) and ``solimp = (0.8, 0.9, 0.002)`` on tips and
objects alike. The resulting normal stiffness at the index pad, measured by pressing with
0.5 N and 1.5 N (``tests/test_world.py``), is about 3 N/mm (0.2 mm at 0.5 N, 0.56 mm at
1.5 N): the order of a few-mm silicone skin. A stiffer contact (MuJoCo's default gives over
100 N/mm here) would make the skin a rigid shell. Friction: the tip geoms carry zero
friction and MuJoCo takes the larger of the two geoms', so the object's friction coefficient
is the contact's. The scenes (``sim/scenes/*.xml``) run MuJoCo's no-slip solver
(``noslip_iterations = 4``): without it the soft contact creeps under a held tangential load
inside the cone (0.12-2.0 mm/s at 0.2-3 N and 0.8 mu f_n); with it the creep is at most
0.0004 mm/s, while a load above the cone still slides (:mod:`qpfinger.simulation.creep`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

import mujoco
import numpy as np

from qpfinger.exceptions import (
    ConfigError,
    InputError,
    ModelError,
    UnknownNameError,
    require_finite,
)
from qpfinger.geometry import Vec3, rpy_to_matrix
from qpfinger.hand.hand_description import HandDescription
from qpfinger.resources import data_dir
from qpfinger.types import FINGERS, ContactPoint, FloatArray, JointState

SHAPES: dict[str, int] = {"box": 3, "cylinder": 2, "sphere": 1, "capsule": 2}
"""Valid object shapes and how many size numbers each takes (MuJoCo geom size convention:
box half-sizes (x, y, z); cylinder (radius, half-height); sphere (radius,); capsule
(radius, half-length))."""

_MJ_SHAPE = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
}

HAND_PREFIX = "hand/"
"""Prefix of the hand's element names in the compiled MuJoCo model."""

TIP_SOLREF = (0.02, 1.0)
TIP_SOLIMP = (0.8, 0.9, 0.002, 0.5, 2.0)


def _as_slice(idx: FloatArray) -> slice | FloatArray:
    """``slice(a, b)`` when the integer indices are ``a, a+1, ..., b-1``; else the indices."""
    lst = [int(i) for i in idx]
    if lst and lst == list(range(lst[0], lst[0] + len(lst))):
        return slice(lst[0], lst[0] + len(lst))
    return idx


def urdf_efforts(urdf_path: Path | str) -> dict[str, float]:
    """Torque caps ``<limit effort>`` [N m] of the URDF's joints, by joint name."""
    root = ElementTree.parse(str(urdf_path)).getroot()
    out: dict[str, float] = {}
    for j in root.iter("joint"):
        lim = j.find("limit")
        if lim is not None and "effort" in lim.attrib:
            out[j.attrib["name"]] = float(lim.attrib["effort"])
    return out


@dataclass(frozen=True)
class ObjectSpec:
    """A rigid object of the scenario.

    Attributes:
        name: geom/body name (unique).
        shape: one of :data:`SHAPES`.
        size: MuJoCo geom size [m] (see :data:`SHAPES`).
        position: centre in {W} [m].
        rpy: orientation as roll-pitch-yaw [rad].
        friction: sliding friction coefficient of the contact [-].
        fixed: True: welded to the world; False: a free body of ``mass`` [kg].
        mass: mass of a free object [kg].
        force_torque: a fixed object only: mount it on a 6-axis force/torque sensor (MuJoCo
            ``force`` and ``torque`` sensors at a site at the object's origin), read by
            :meth:`World.mount_wrench`.
        condim: MuJoCo's contact dimensionality of the object's contacts: 3 (point contacts
            with friction) or 4 (soft fingers: also torsional friction, 0.005 m times the
            sliding coefficient, about the normal: a held object does not spin freely about
            the line of a pinch).
    """

    name: str = "object"
    shape: str = "box"
    size: tuple[float, ...] = (0.02, 0.02, 0.02)
    position: tuple[float, float, float] = (0.1, 0.0, 0.1)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction: float = 0.8
    fixed: bool = True
    mass: float = 0.1
    force_torque: bool = False
    condim: int = 3

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise UnknownNameError("object shape", self.shape, SHAPES)
        if len(self.size) != SHAPES[self.shape]:
            raise ConfigError(
                f"object {self.name!r}: a {self.shape} takes {SHAPES[self.shape]} size numbers "
                f"({_SIZE_DOC[self.shape]}), got {len(self.size)}"
            )
        if any(not math.isfinite(s) or s <= 0 for s in self.size):
            raise ConfigError(f"object {self.name!r}: sizes must be finite and > 0 [m]")
        if not (0.0 < self.friction <= 5.0):
            raise ConfigError(
                f"object {self.name!r}: friction must be in (0, 5], got {self.friction}"
            )
        if self.mass <= 0:
            raise ConfigError(f"object {self.name!r}: mass must be > 0 [kg]")
        if self.condim not in (3, 4):
            raise ConfigError(f"object {self.name!r}: condim must be 3 or 4, got {self.condim}")
        if self.force_torque and not self.fixed:
            raise ConfigError(
                f"object {self.name!r}: a force/torque sensor needs a fixed (mounted) object"
            )


_SIZE_DOC = {
    "box": "half-sizes x, y, z",
    "cylinder": "radius, half-height",
    "sphere": "radius",
    "capsule": "radius, half-length",
}


@dataclass(frozen=True)
class WorldMismatch:
    """Deliberate differences of the simulated hand from the controller's model.

    Attributes:
        link_mass_scale: factor on the masses and inertias of the hand's links [-].
        joint_friction: Coulomb friction (MuJoCo frictionloss) on every joint [N m].
        torque_offset: constant torque added to every joint's command [N m] (a scalar, or
            16 values in the project's joint order).
        joint_viscous: viscous friction added to every joint's damping [N m s/rad] (the
            model's damping is the URDF's).
    """

    link_mass_scale: float = 1.0
    joint_friction: float = 0.0
    torque_offset: tuple[float, ...] = (0.0,)
    joint_viscous: float = 0.0


@dataclass(frozen=True)
class WorldSettings:
    """Physics settings of the world.

    Attributes:
        scene: scene file name in ``sim/scenes/`` (without ``.xml``) or a path.
        timestep: physics step [s] (1 kHz by default).
        mismatch: model mismatch of the simulated hand.
    """

    scene: str = "hand"
    timestep: float = 0.001
    mismatch: WorldMismatch = field(default_factory=WorldMismatch)


class World:
    """A MuJoCo world with the hand and the scenario's objects.

    Args:
        description: hand description (default: the bundled hand).
        objects: the scenario's objects.
        settings: physics settings.

    Raises:
        ModelError: the URDF or scene does not compile.
    """

    def __init__(
        self,
        description: HandDescription | None = None,
        objects: list[ObjectSpec] | tuple[ObjectSpec, ...] = (),
        settings: WorldSettings | None = None,
    ) -> None:
        self.description = description or HandDescription.load()
        self.settings = settings or WorldSettings()
        self.objects = tuple(objects)
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise ConfigError(f"object names must be unique, got {names}")
        self.spec = self._build_spec()
        try:
            self.model = self.spec.compile()
        except Exception as exc:
            raise ModelError(f"MuJoCo cannot compile the world: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self._index()
        self._apply_mismatch()
        mujoco.mj_forward(self.model, self.data)

    # -- construction ------------------------------------------------------------------
    def _scene_path(self) -> Path:
        scene = self.settings.scene
        p = Path(scene)
        if p.suffix == ".xml" and p.is_file():
            return p
        candidate = data_dir("sim") / "scenes" / f"{scene}.xml"
        if not candidate.is_file():
            valid = sorted(x.stem for x in (data_dir("sim") / "scenes").glob("*.xml"))
            raise UnknownNameError("scene", scene, valid)
        return candidate

    def _build_spec(self) -> mujoco.MjSpec:
        desc = self.description
        scene_path = self._scene_path()
        try:
            scene = mujoco.MjSpec.from_file(str(scene_path))
            hand = mujoco.MjSpec.from_file(str(desc.urdf_path))
        except Exception as exc:
            raise ModelError(f"MuJoCo cannot parse the scene or URDF: {exc}") from exc
        scene.option.timestep = self.settings.timestep
        for g in hand.geoms:
            g.contype = 0
            g.conaffinity = 0
            g.group = 1
        for j in hand.joints:
            j.armature = desc.armature
        for f in FINGERS:
            fd = desc.fingers[f]
            tip = hand.body(fd.tip_frame)
            if tip is None:
                raise ModelError(f"URDF has no tip body {fd.tip_frame!r} for finger {f}")
            for g in list(tip.geoms):
                hand.delete(g)
            tip.add_geom(
                name=f"{f}_tip_skin",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[fd.tip_radius, fd.tip_half_length, 0.0],
                pos=[0.0, 0.0, fd.tip_centre_z],
                contype=1,
                conaffinity=0,
                friction=[0.0, 0.0, 0.0],
                solref=list(TIP_SOLREF),
                solimp=list(TIP_SOLIMP),
                rgba=[0.92, 0.92, 0.95, 1.0],
                group=0,
            )
        mount = scene.frame("hand_mount")
        if mount is None:
            raise ModelError("the scene has no frame named 'hand_mount'")
        scene.attach(hand, frame=mount, prefix=HAND_PREFIX)
        efforts = urdf_efforts(desc.urdf_path)
        for name in desc.joint_names:
            if efforts.get(name, 0.0) <= 0.0:
                raise ModelError(f"URDF joint {name!r} needs <limit effort> > 0 (its torque cap)")
            act = scene.add_actuator(name=f"{name}_motor", target=HAND_PREFIX + name)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_motor()
            act.ctrllimited = 1
            act.forcelimited = 1
            act.ctrlrange = [-efforts[name], efforts[name]]
            act.forcerange = [-efforts[name], efforts[name]]
        for o in self.objects:
            self._add_object(scene, o)
        return scene

    def _add_object(self, scene: mujoco.MjSpec, o: ObjectSpec) -> None:
        R = rpy_to_matrix(*o.rpy)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.reshape(-1))
        body = scene.worldbody.add_body(name=o.name, pos=list(o.position), quat=list(quat))
        if not o.fixed:
            body.add_freejoint(name=f"{o.name}_free")
        size = [*o.size, 0.0, 0.0][:3]
        body.add_geom(
            name=o.name,
            type=_MJ_SHAPE[o.shape],
            size=size,
            friction=[o.friction, 0.005, 0.0001],
            condim=o.condim,
            contype=2,
            conaffinity=3,
            solref=list(TIP_SOLREF),
            solimp=list(TIP_SOLIMP),
            mass=o.mass if not o.fixed else 0.0,
            rgba=[0.35, 0.55, 0.8, 1.0],
        )
        if o.force_torque:
            body.add_site(name=f"{o.name}_mount", pos=[0.0, 0.0, 0.0])
            for kind in ("force", "torque"):
                sensor = scene.add_sensor(name=f"{o.name}_{kind}")
                sensor.type = (
                    mujoco.mjtSensor.mjSENS_FORCE
                    if kind == "force"
                    else mujoco.mjtSensor.mjSENS_TORQUE
                )
                sensor.objtype = mujoco.mjtObj.mjOBJ_SITE
                sensor.objname = f"{o.name}_mount"

    def _index(self) -> None:
        m = self.model
        names = self.description.joint_names
        self.qpos_adr = np.array([m.joint(HAND_PREFIX + n).qposadr[0] for n in names])
        self.dof_adr = np.array([m.joint(HAND_PREFIX + n).dofadr[0] for n in names])
        self.act_ids = np.array([m.actuator(f"{n}_motor").id for n in names])
        effort = []
        for n in names:
            rng = m.actuator(f"{n}_motor").ctrlrange
            effort.append(float(rng[1]))
        self.tau_max = np.array(effort)
        if np.any(self.tau_max <= 0):
            raise ModelError("every joint of the URDF needs <limit effort> > 0 (torque cap)")
        self.tip_body = {
            f: m.body(HAND_PREFIX + self.description.fingers[f].tip_frame).id for f in FINGERS
        }
        self.tip_geom = {f: m.geom(f"{HAND_PREFIX}{f}_tip_skin").id for f in FINGERS}
        self._geom_finger = {g: f for f, g in self.tip_geom.items()}
        self.object_geom = {o.name: m.geom(o.name).id for o in self.objects}
        self.object_body = {o.name: m.body(o.name).id for o in self.objects}
        self._mount = {
            o.name: (
                m.site(f"{o.name}_mount").id,
                int(m.sensor_adr[m.sensor(f"{o.name}_force").id]),
                int(m.sensor_adr[m.sensor(f"{o.name}_torque").id]),
            )
            for o in self.objects
            if o.force_torque
        }
        self.hand_bodies = np.array(
            [b for b in range(1, m.nbody) if m.body(b).name.startswith(HAND_PREFIX)]
        )
        self._nominal_mass = m.body_mass.copy()
        self._nominal_inertia = m.body_inertia.copy()
        self._nominal_damping = m.dof_damping[self.dof_adr].copy()
        # per-call caches of the hot paths (contacts, joint_state, set_torques, tip_pose):
        # names and bodies of the geoms, whether a body can move at all (a body welded to
        # the world has a zero Jacobian, so its point velocity is exactly zero), slices
        # instead of fancy indices when the addresses are contiguous (they are for the
        # bundled hand: one copy, no index array)
        self._geom_name = [m.geom(g).name for g in range(m.ngeom)]
        self._geom_body = m.geom_bodyid.tolist()
        self._body_of_geom_name = {
            name: self._geom_body[g] for g, name in enumerate(self._geom_name)
        }
        self._slide: dict[str, float] = dict.fromkeys(FINGERS, 0.0)
        self._slide_anchor: dict[str, tuple[int, Vec3, int, Vec3] | None] = dict.fromkeys(FINGERS)
        self._body_moves = (m.body_weldid != 0).tolist()
        self._jacp = np.zeros((3, m.nv))
        self._f6 = np.zeros(6)
        self._vel6 = np.zeros(6)
        self._f3 = self._f6[:3]  # a view: the force part of what mj_contactForce writes
        self._qpos_idx = _as_slice(self.qpos_adr)
        self._dof_idx = _as_slice(self.dof_adr)
        self._act_idx = _as_slice(self.act_ids)
        self._neg_tau_max = -self.tau_max

    def _apply_mismatch(self) -> None:
        mm = self.settings.mismatch
        m = self.model
        if mm.link_mass_scale <= 0 or not math.isfinite(mm.link_mass_scale):
            raise ConfigError("mismatch link_mass_scale must be > 0")
        if mm.joint_friction < 0:
            raise ConfigError("mismatch joint_friction must be >= 0 [N m]")
        if not (mm.joint_viscous >= 0 and math.isfinite(mm.joint_viscous)):
            raise ConfigError("mismatch joint_viscous must be >= 0 [N m s/rad]")
        hb = self.hand_bodies
        m.body_mass[hb] = self._nominal_mass[hb] * mm.link_mass_scale
        m.body_inertia[hb] = self._nominal_inertia[hb] * mm.link_mass_scale
        m.dof_frictionloss[self.dof_adr] = mm.joint_friction
        m.dof_damping[self.dof_adr] = self._nominal_damping + mm.joint_viscous
        offset = (
            np.broadcast_to(np.asarray(mm.torque_offset, dtype=float), (16,))
            if len(mm.torque_offset) in (1, 16)
            else None
        )
        if offset is None:
            raise ConfigError("mismatch torque_offset takes 1 or 16 values [N m]")
        self.torque_offset = np.array(offset)

    # -- state -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        """Physics step [s]."""
        return float(self.model.opt.timestep)

    def reset(self, q: FloatArray, v: FloatArray | None = None) -> None:
        """Reset the world: hand at ``q`` [rad] (16, project order), velocity ``v``, objects at
        their initial poses, time 0, warnings cleared."""
        q = require_finite("q", q, (16,))
        v = np.zeros(16) if v is None else require_finite("v", v, (16,))
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qpos_adr] = q
        self.data.qvel[self.dof_adr] = v
        self.data.qfrc_applied[self.dof_adr] = self.torque_offset
        self._slide = dict.fromkeys(FINGERS, 0.0)
        self._slide_anchor = dict.fromkeys(FINGERS)
        mujoco.mj_forward(self.model, self.data)

    def joint_state(self) -> JointState:
        """The hand's joint positions and velocities now."""
        d = self.data
        # a slice needs the copy; a fancy index (non-contiguous addresses) already copies
        q = d.qpos[self._qpos_idx]
        v = d.qvel[self._dof_idx]
        if isinstance(self._qpos_idx, slice):
            q = q.copy()
        if isinstance(self._dof_idx, slice):
            v = v.copy()
        return JointState(q, v, float(d.time))

    def set_contacts(self, enabled: bool) -> None:
        """Turn all contacts on or off (off: for free-space checks such as gravity comp.)."""
        flag = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        if enabled:
            self.model.opt.disableflags &= ~flag
        else:
            self.model.opt.disableflags |= flag

    def step(self, tau: FloatArray, n_steps: int = 1) -> None:
        """Apply joint torques ``tau`` [N m] (16, project order) and step the physics.

        The motors saturate at the torque caps as the real drivers do.

        Raises:
            InputError: wrong length or non-finite torques (never passed to MuJoCo).
        """
        self.set_torques(tau)
        self.step_physics(n_steps)

    def set_torques(self, tau: FloatArray) -> None:
        """Set the motor commands [N m] (16, project order), saturated at the torque caps.

        Raises:
            InputError: wrong length or non-finite torques (never passed to MuJoCo).
        """
        # fast path of require_finite for a float64 (16,) array: a finite sum means every
        # entry is finite (NaN and Inf propagate); anything else gets the full check (and its
        # error messages)
        if (
            type(tau) is not np.ndarray
            or tau.dtype != np.float64
            or tau.shape != (16,)
            or not math.isfinite(float(tau.sum()))
        ):
            tau = require_finite("tau", tau, (16,))
        idx = self._act_idx
        if isinstance(idx, slice):
            np.clip(tau, self._neg_tau_max, self.tau_max, out=self.data.ctrl[idx])
        else:
            self.data.ctrl[idx] = np.clip(tau, self._neg_tau_max, self.tau_max)

    def step_physics(self, n_steps: int = 1) -> None:
        """Step the physics with the motor commands already set by :meth:`set_torques`."""
        if n_steps == 1:
            mujoco.mj_step(self.model, self.data)
        elif n_steps > 1:
            # MuJoCo's own loop: the same steps, one call
            mujoco.mj_step(self.model, self.data, nstep=n_steps)

    def forward(self) -> None:
        """Recompute derived quantities (positions, contacts) without stepping."""
        mujoco.mj_forward(self.model, self.data)

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name (empty when there were none)."""
        out = {}
        for i in range(int(mujoco.mjtWarning.mjNWARNING)):
            n = int(self.data.warning[i].number)
            if n:
                out[mujoco.mjtWarning(i).name] = n
        return out

    # -- ground truth ------------------------------------------------------------------
    def tip_pose(self, finger: str) -> tuple[FloatArray, FloatArray]:
        """Position [m] and rotation of a fingertip frame {E} in {W}."""
        b = self.tip_body.get(finger)
        if b is None:
            raise UnknownNameError("finger", finger, FINGERS)
        d = self.data
        return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy()

    def contacts(self, finger: str) -> list[ContactPoint]:
        """Ground-truth contacts of a fingertip with the world.

        Each contact's force is the force of the FINGERTIP on the other geom in {W}
        (``mj_contactForce`` gives the force of geom1 on geom2 in the contact frame, whose first
        row is the normal from geom1 to geom2); the normal points from the fingertip into the
        object; the slip speed is the tangential speed of the fingertip material point relative
        to the object's at the contact.
        """
        g_tip = self.tip_geom.get(finger)
        if g_tip is None:
            raise UnknownNameError("finger", finger, FINGERS)
        d = self.data
        ncon = d.ncon
        if ncon == 0:
            return []
        con = d.contact
        # the geom pairs in one accessor call; the other contact fields are read only once a
        # contact involves the tip. The products are the same BLAS calls as ``frame.T @ f``
        # and ``jacp @ qvel`` (``v.dot(M)`` is the same gemv as ``M.T @ v``, ``.dot`` only
        # skips the matmul ufunc's dispatch), so the values are bit for bit the same
        pairs = con.geom.tolist()
        out: list[ContactPoint] = []
        first = True
        for i in range(ncon):
            g1, g2 = pairs[i]
            if g1 != g_tip and g2 != g_tip:
                continue
            if first:
                first = False
                m = self.model
                exclude = con.exclude.tolist()
                efc = con.efc_address.tolist()
                frames = con.frame
                positions = con.pos
                f6 = self._f6
                f3 = self._f3
                jacp = self._jacp  # mj_jac overwrites every entry
                qvel = d.qvel
                b_tip = self._geom_body[g_tip]
            if exclude[i] != 0 or efc[i] < 0:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            frame = frames[i]  # row-major 3x3, first row the normal from geom1 to geom2
            if g1 == g_tip:
                other = g2
                force = f3.dot(frame.reshape(3, 3))
                normal = frame[:3].copy()
            else:
                other = g1
                force = -f3.dot(frame.reshape(3, 3))
                normal = -frame[:3]
            pos = positions[i].copy()
            # velocity of the tip's material point at the contact, less the other body's
            # when that body can move (J_p qvel each)
            if b_tip == 0:
                dv = np.zeros(3)
            else:
                mujoco.mj_jac(m, d, jacp, None, pos, b_tip)
                dv = jacp.dot(qvel)
            b_other = self._geom_body[other]
            if self._body_moves[b_other]:
                mujoco.mj_jac(m, d, jacp, None, pos, b_other)
                dv = dv - jacp.dot(qvel)
            dv_t = dv - dv.dot(normal) * normal
            out.append(
                ContactPoint(
                    position=pos,
                    normal=normal,
                    force=force,
                    # = np.linalg.norm (which is sqrt(x.dot(x)) for a vector), without its
                    # dispatch overhead
                    slip_speed=math.sqrt(float(dv_t.dot(dv_t))),
                    other=self._geom_name[other],
                    body=int(b_other),
                )
            )
        return out

    def slide_distance(self, finger: str, contacts: list[ContactPoint] | None = None) -> float:
        """Distance [m] the fingertip has slid over what it touches since :meth:`reset`.

        At each call the centre of pressure c of the fingertip's contacts with one body (the
        one it presses hardest) is fixed as two MATERIAL points, one on the fingertip and one
        on that body (c in each body's frame). At the next call, both points are moved with
        their bodies; the part of their separation r = p_tip - p_other tangent to the
        current normal n is what the fingertip slid over the body in between:

            s += || r - (r . n) n ||

        Rolling (the fingertip turning about the contact, as the direction phase does) moves
        the contact over both surfaces but not the two material points apart (to second
        order in the time between calls); sliding does, and creep too. The sum is the path
        length of the sliding sampled at the calls (once per control tick: 3 ms), whatever
        happened between them; no contact between two calls adds nothing.

        Args:
            finger: one of :data:`~qpfinger.types.FINGERS`.
            contacts: :meth:`contacts` of ``finger`` now, if the caller already has them.
        """
        if finger not in self._slide:
            raise UnknownNameError("finger", finger, FINGERS)
        cs = self.contacts(finger) if contacts is None else contacts
        d = self.data
        anchor = self._slide_anchor[finger]
        if not cs:
            self._slide_anchor[finger] = None
            return self._slide[finger]
        # plain floats throughout (a handful of 3-vectors per control tick: numpy's per-call
        # cost would dominate)
        fn = [max(float(c.force.dot(c.normal)), 0.0) for c in cs]
        main = max(range(len(fn)), key=fn.__getitem__)  # the first largest, as np.argmax
        bodies = [self._body_of(c) for c in cs]
        b_other = bodies[main]
        sel = [i for i, b in enumerate(bodies) if b == b_other]
        # the centre of pressure (weights fn + 1e-12) and the weighted mean normal
        w_sum = 0.0
        for i in sel:
            w_sum += fn[i] + 1e-12
        c0 = c1 = c2 = n0 = n1 = n2 = 0.0
        for i in sel:
            w = fn[i] + 1e-12
            a = w / w_sum
            p0, p1, p2 = cs[i].position.tolist()
            m0, m1, m2 = cs[i].normal.tolist()
            c0 += a * p0
            c1 += a * p1
            c2 += a * p2
            n0 += w * m0
            n1 += w * m1
            n2 += w * m2
        nn = max(math.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-12)
        n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
        b_tip = self.tip_body[finger]
        xt, Rt = d.xpos[b_tip].tolist(), d.xmat[b_tip].tolist()  # R row-major
        xo, Ro = d.xpos[b_other].tolist(), d.xmat[b_other].tolist()
        if anchor is not None and anchor[2] == b_other:
            _, (a0, a1, a2), _, (o0, o1, o2) = anchor
            # r = (x_tip + R_tip a) - (x_other + R_other o): the two material points apart
            r0 = (xt[0] + Rt[0] * a0 + Rt[1] * a1 + Rt[2] * a2) - (
                xo[0] + Ro[0] * o0 + Ro[1] * o1 + Ro[2] * o2
            )
            r1 = (xt[1] + Rt[3] * a0 + Rt[4] * a1 + Rt[5] * a2) - (
                xo[1] + Ro[3] * o0 + Ro[4] * o1 + Ro[5] * o2
            )
            r2 = (xt[2] + Rt[6] * a0 + Rt[7] * a1 + Rt[8] * a2) - (
                xo[2] + Ro[6] * o0 + Ro[7] * o1 + Ro[8] * o2
            )
            rn = r0 * n0 + r1 * n1 + r2 * n2
            t0, t1, t2 = r0 - rn * n0, r1 - rn * n1, r2 - rn * n2
            self._slide[finger] += math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        # the centre in each body's frame: R^T (c - x)
        e0, e1, e2 = c0 - xt[0], c1 - xt[1], c2 - xt[2]
        f0, f1, f2 = c0 - xo[0], c1 - xo[1], c2 - xo[2]
        self._slide_anchor[finger] = (
            b_tip,
            (e0 * Rt[0] + e1 * Rt[3] + e2 * Rt[6], e0 * Rt[1] + e1 * Rt[4] + e2 * Rt[7],
             e0 * Rt[2] + e1 * Rt[5] + e2 * Rt[8]),
            b_other,
            (f0 * Ro[0] + f1 * Ro[3] + f2 * Ro[6], f0 * Ro[1] + f1 * Ro[4] + f2 * Ro[7],
             f0 * Ro[2] + f1 * Ro[5] + f2 * Ro[8]),
        )  # fmt: skip
        return self._slide[finger]

    def _body_of(self, c: ContactPoint) -> int:
        """The body of a contact's other geom: the one it carries, else found by the geom's
        name (a contact made elsewhere)."""
        return c.body if c.body >= 0 else self._body_of_geom_name.get(c.other, 0)

    def total_contact_force(self, finger: str) -> FloatArray:
        """Sum of the fingertip's contact forces on the world [N] (zeros without contact)."""
        cs = self.contacts(finger)
        return np.sum([c.force for c in cs], axis=0) if cs else np.zeros(3)

    def set_object_friction(self, name: str, friction: float) -> None:
        """Change an object's friction coefficient during an episode (fault injection)."""
        if name not in self.object_geom:
            raise UnknownNameError("object", name, self.object_geom)
        if not (0.0 < friction <= 5.0):
            raise InputError(f"friction must be in (0, 5], got {friction}")
        self.model.geom_friction[self.object_geom[name], 0] = friction

    def move_object(self, name: str, position: FloatArray, R: FloatArray) -> None:
        """Place a FIXED object at ``position`` [m] with rotation ``R`` (columns: its axes in
        {W}); takes effect at the next step or :meth:`forward` (a rig re-using one world).

        Raises:
            UnknownNameError: no such object. InputError: a free object, or a bad pose.
        """
        if name not in self.object_body:
            raise UnknownNameError("object", name, self.object_body)
        spec = next(o for o in self.objects if o.name == name)
        if not spec.fixed:
            raise InputError(f"object {name!r} is free: move it through its joint, not its mount")
        pos = require_finite("position", position, (3,))
        rot = require_finite("R", R, (3, 3))
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=float).reshape(-1))
        b = self.object_body[name]
        self.model.body_pos[b] = pos
        self.model.body_quat[b] = quat

    def mount_wrench(self, name: str) -> tuple[FloatArray, FloatArray]:
        """Force [N] and torque [N m] that the MOUNT of a fixed object with a force/torque
        sensor applies to it, in {W}, the torque about the object's origin (MuJoCo's
        ``force``/``torque`` sensors, noiseless, of the last step). With nothing else on it,
        the force is minus the force of the fingertip on the object.

        Raises:
            UnknownNameError: no object of that name has a force/torque sensor.
        """
        if name not in self._mount:
            raise UnknownNameError("object with a force/torque sensor", name, self._mount)
        site, a_f, a_t = self._mount[name]
        d = self.data
        R = d.site_xmat[site].reshape(3, 3)
        return R @ d.sensordata[a_f : a_f + 3], R @ d.sensordata[a_t : a_t + 3]

    def object_pose(self, name: str) -> tuple[FloatArray, FloatArray]:
        """Position of an object's centre of mass [m] and its rotation R_WO (columns: its axes
        in {W}), now (ground truth; a fixed object's too).

        Raises:
            UnknownNameError: no such object.
        """
        b = self._object_body(name)
        d = self.data
        return d.xipos[b].copy(), d.xmat[b].reshape(3, 3).copy()

    def object_twist(self, name: str) -> tuple[FloatArray, FloatArray]:
        """Velocity of an object's centre of mass [m/s] and its angular velocity [rad/s], both
        in {W}, now (ground truth; zero for a fixed object).

        Raises:
            UnknownNameError: no such object.
        """
        b = self._object_body(name)
        vel = self._vel6
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
        return vel[3:].copy(), vel[:3].copy()

    def _object_body(self, name: str) -> int:
        b = self.object_body.get(name)
        if b is None:
            raise UnknownNameError("object", name, self.object_body)
        return b

    def push_object(self, name: str, force: FloatArray) -> None:
        """Apply an external force [N] at a free object's centre (fault injection: a bump).

        The force stays applied until it is set again (zero clears it).
        """
        if name not in self.object_body:
            raise UnknownNameError("object", name, self.object_body)
        b = self.object_body[name]
        self.data.xfrc_applied[b, :3] = require_finite("force", force, (3,))

    def push_fingertip(self, finger: str, force: FloatArray, point_W: FloatArray) -> None:
        """Apply an external force [N] to a fingertip's link at a point of {W} [m] (a known
        disturbance for the joint-torque observer's tests; zero force clears it).

        MuJoCo applies ``xfrc_applied`` at the body's centre of mass, so the force comes with
        the torque (point - com) x force about it: the same wrench as the force at the point.
        The wrench stays fixed in {W} until it is set again.

        Raises:
            UnknownNameError: not a finger.
            InputError: a non-finite force or point.
        """
        b = self.tip_body.get(finger)
        if b is None:
            raise UnknownNameError("finger", finger, FINGERS)
        f = require_finite("force", force, (3,))
        lever = require_finite("point_W", point_W, (3,)) - self.data.xipos[b]
        self.data.xfrc_applied[b, :3] = f
        self.data.xfrc_applied[b, 3:] = np.cross(lever, f)
