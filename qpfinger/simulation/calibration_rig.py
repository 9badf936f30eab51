"""The tactile calibration rig: a fingertip presses a reference object on a force/torque sensor.

What a lab does, in MuJoCo. The hand holds one finger in a pose and presses, with its own
motors, a fixed reference object: a hemispherical indenter (a sphere of
``indenter_radius``) mounted on a simulated ATI Nano17 (:mod:`qpfinger.simulation.
force_torque_sensor`: MuJoCo's force/torque sensor on the object's mount, with the Nano17's
noise and 1/320 N resolution). Per contact spot:

1. a pose: the finger's joints at mid-range plus U(-``joint_perturbation``, +) each (the other
   fingers parked); the spot is a point of a grid (``grid_pitch`` apart on the skin) over the
   taxelised region (:class:`qpfinger.tactile.TaxelRegion`), in a random order;
2. the indenter is placed tangent to the skin at the spot, touching it;
3. the finger presses with tau = g(q) + J_v(q)^T f_cmd + N (K (q_0 - q) - D v) - D_0 v
   (pinocchio model at the spot, taken at the start of each level; N = I - J_v^T (J_v^T)^+ so
   that the posture PD holds the one joint direction a point contact does not without
   pushing on the contact; D_0 = 0.005 N m s/rad): for each of the ``tilts`` (tangential ratio
   |f_t| / f_n, in a random tangent direction per spot and tilt: force directions inside the
   friction cone), the normal force steps up through ``magnitudes`` and back down (loading
   AND unloading: the hysteresis of the skin is in the data), each level reached by a linear
   ramp (``ramp_s``) and held (``hold_s``); the quasi-static sample of a level is taken at
   the end of its hold.

The recording (:class:`RigRecording`) is the physics alone: the fingertip's ground-truth
contacts and pose on the tactile sensor's sampling grid (``sample_rate_hz``), and for each
quasi-static sample the F/T reading, MuJoCo's true contact force, the joint positions and the
torques applied. It does not depend on the tactile sensor: :func:`replay` feeds it to any
:class:`~qpfinger.tactile.XelaSensor` (any seed, any settings) as a live sensor would have
seen it, and returns the :class:`~qpfinger.calibration.CalibrationDataset` (counts, reference
force in {E}, q, tau, the contact point estimated from the raw counts). So a sweep over
sensor seeds records the physics once per finger (seconds) and replays it per seed (a
fraction of a second). :func:`record_heldout` records held-out contacts for the evaluation:
other objects (boxes, cylinders, larger spheres), random spots, random force directions and
continuous magnitudes (never a grid level), half of them on an unloading branch.

Time: each spot starts ``reposition_s`` after the previous one ended (the finger leaves the
object, which is moved), so that the sensor's temperature and drift run on as in a lab.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.calibration.dataset import CalibrationDataset
from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError
from qpfinger.hand.hand_model import HandModel
from qpfinger.resources import write_atomic
from qpfinger.simulation.force_torque_sensor import ForceTorqueSensor, ForceTorqueSettings
from qpfinger.simulation.scenario_world import PARKED
from qpfinger.simulation.world import ObjectSpec, World, WorldMismatch, WorldSettings
from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.taxel_region import TaxelRegion
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor
from qpfinger.types import FINGERS, ContactPoint, FloatArray

RECORDING_FORMAT = "qpfinger-rig-recording"
RECORDING_FORMAT_VERSION = 1
PARK_DEPTH = -1.0
"""z [m] where the objects not in use wait."""


@dataclass(frozen=True)
class RigSettings:
    """The calibration protocol (see the module docstring).

    Attributes:
        grid_pitch: spacing of the contact spots on the skin [m]. 0.0035: about 40 spots per
            fingertip, between and on the 5 mm-spaced taxels.
        edge_margin: spots stay this far inside the taxelised region [m].
        indenter_radius: radius of the spherical indenter [m]. 0.006.
        friction: friction coefficient of the indenter [-]. 1.0.
        magnitudes: normal-force levels of the loading staircase [N]; the unloading one is
            the same, reversed. 0.05-3 N (the range of the issue).
        tilts: tangential ratios |f_t| / f_n of the force directions per spot [-]; 0.55 is
            29 deg from the normal, inside the cone of half-angle atan(friction) = 45 deg.
        ramp_s, hold_s: duration of a ramp between levels and of a hold [s].
        reposition_s: time between two spots [s].
        joint_perturbation: finger joints at mid-range + U(-a, a) [rad].
        kp, kd: joint PD that holds the pose [N m/rad], [N m s/rad].
        sample_rate_hz: the tactile sensor's sampling grid of the recording [Hz].
        joint_friction: Coulomb friction of the simulated hand's joints [N m] (the rig
            measures the true force whatever it is; an in-situ calibration must cope).
        torque_offset: constant torque offset of every joint of the simulated hand [N m].
        force_torque: the reference sensor (noise, resolution, seed).
        physics_timestep: [s]. 0.002: the press is quasi-static, and the skin's contact time
            constant (20 ms) is ten steps.
        noslip_iterations: MuJoCo's no-slip solver iterations. 10: the indenter sticks as a
            real one does; without, MuJoCo's soft contact creeps at 0.3-1.5 mm/s under these
            tangential loads, which the sensor model would read as the onset of slip.
        seed: pose, spot order and tangent directions [-].
    """

    grid_pitch: float = 0.0035
    edge_margin: float = 0.0005
    indenter_radius: float = 0.006
    friction: float = 1.0
    magnitudes: tuple[float, ...] = (0.05, 0.1, 0.2, 0.35, 0.6, 1.0, 1.5, 2.2, 3.0)
    tilts: tuple[float, ...] = (0.0, 0.3, 0.55)
    ramp_s: float = 0.016
    hold_s: float = 0.024
    reposition_s: float = 2.0
    joint_perturbation: float = 0.25
    kp: float = 1.0
    kd: float = 0.02
    sample_rate_hz: float = 150.0
    joint_friction: float = 0.0
    torque_offset: float = 0.0
    force_torque: ForceTorqueSettings = field(default_factory=ForceTorqueSettings)
    physics_timestep: float = 0.002
    noslip_iterations: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.noslip_iterations, int) and self.noslip_iterations >= 0):
            raise ConfigError("rig setting noslip_iterations must be an integer >= 0")
        positive: tuple[str, ...] = ("grid_pitch", "indenter_radius", "friction", "ramp_s")
        positive += ("hold_s", "sample_rate_hz", "physics_timestep")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"rig setting {name} must be > 0, got {v}")
        if not self.magnitudes or min(self.magnitudes) <= 0 or max(self.magnitudes) > 10:
            raise ConfigError(f"rig magnitudes must be in (0, 10] N, got {self.magnitudes}")
        if not self.tilts or min(self.tilts) < 0 or max(self.tilts) >= self.friction:
            raise ConfigError(
                f"rig tilts must be in [0, friction = {self.friction}), got {self.tilts}"
            )
        if self.hold_s < 1.0 / self.sample_rate_hz:
            raise ConfigError("rig hold_s must be at least one tactile sample period")

    def to_json(self) -> dict[str, Any]:
        """The settings as plain JSON values."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


@dataclass(frozen=True)
class HeldoutSettings:
    """Held-out contacts of the evaluation: nothing of them is in a calibration set.

    Attributes:
        n_contacts: contacts per finger [-].
        shapes: objects, in turn: a box face, cylinders across the fingertip, larger spheres.
        magnitude: range of the normal force, drawn log-uniformly (continuous values, never a
            calibration level) [N].
        max_tilt: largest tangential ratio |f_t| / f_n, uniform, random direction [-].
        friction: the objects' friction [-].
        unloading_fraction: fraction of contacts first pressed 1.2-2x harder, then released
            to their force (the unloading branch) [-].
        ramp_s, hold_s, reposition_s, joint_perturbation, kp, kd, sample_rate_hz,
        physics_timestep, noslip_iterations: as in :class:`RigSettings`.
        seed: [-].
    """

    n_contacts: int = 80
    shapes: tuple[str, ...] = ("box", "cylinder", "sphere")
    magnitude: tuple[float, float] = (0.1, 2.8)
    max_tilt: float = 0.5
    friction: float = 0.9
    unloading_fraction: float = 0.5
    ramp_s: float = 0.06
    hold_s: float = 0.05
    reposition_s: float = 1.0
    joint_perturbation: float = 0.25
    kp: float = 1.0
    kd: float = 0.02
    sample_rate_hz: float = 150.0
    physics_timestep: float = 0.002
    noslip_iterations: int = 10
    seed: int = 1

    def __post_init__(self) -> None:
        if self.n_contacts < 1:
            raise ConfigError(f"held-out n_contacts must be >= 1, got {self.n_contacts}")
        lo, hi = self.magnitude
        if not (0 < lo <= hi <= 10):
            raise ConfigError(f"held-out magnitude must satisfy 0 < lo <= hi <= 10 N, got {lo, hi}")
        if not (0 <= self.max_tilt < self.friction):
            raise ConfigError("held-out max_tilt must be in [0, friction)")
        for s in self.shapes:
            if s not in _HELDOUT_SHAPES:
                raise UnknownNameError("held-out shape", s, _HELDOUT_SHAPES)

    def to_json(self) -> dict[str, Any]:
        """The settings as plain JSON values."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


_HELDOUT_SHAPES = ("box", "cylinder", "sphere")


@dataclass
class RigRecording:
    """The physics of a rig run on one fingertip (independent of the tactile sensor).

    Attributes:
        finger: the fingertip.
        t: (M,) times of the tactile sampling grid [s] (increasing).
        p_tip, R_WE: (M, 3), (M, 3, 3) fingertip pose at those times.
        contact_start: (M + 1,) contacts of state i are rows contact_start[i]:contact_start[i+1]
            of the contact arrays.
        contact_position, contact_normal, contact_force: (C, 3) ground-truth contacts in {W}
            [m], [-], [N] (force of the fingertip on the object).
        contact_slip: (C,) sliding speeds [m/s].
        sample_state: (N,) index of the state of each quasi-static sample.
        tare_state: (S,) states at which the rig tares the tactile sensor: the unloaded state
            before each spot (a lab zeroes the skin before each press, so that its baseline
            drift does not accumulate over a session).
        q: (N, 16) joint positions [rad]; tau: (N, 4) torques applied to the finger [N m].
        ft_force_W: (N, 3) F/T reading: the force of the fingertip on the object [N].
        true_force_W: (N, 3) MuJoCo's total contact force of the fingertip [N].
        command_W: (N, 3) commanded force f_cmd [N].
        spot: (N,) spot of each sample; branch: (N,) +1 loading, -1 unloading, 0 neither.
        slip: (N,) largest sliding speed of the fingertip's contacts [m/s].
        other_contacts: (N,) whether the object also touched another finger [bool].
        object_name: (N,) the object pressed at each sample.
        metadata: settings that made it.
    """

    finger: str
    t: FloatArray
    p_tip: FloatArray
    R_WE: FloatArray
    contact_start: np.ndarray
    contact_position: FloatArray
    contact_normal: FloatArray
    contact_force: FloatArray
    contact_slip: FloatArray
    sample_state: np.ndarray
    tare_state: np.ndarray
    q: FloatArray
    tau: FloatArray
    ft_force_W: FloatArray
    true_force_W: FloatArray
    command_W: FloatArray
    spot: np.ndarray
    branch: np.ndarray
    slip: FloatArray
    other_contacts: np.ndarray
    object_name: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

    _ARRAYS = (
        "t",
        "p_tip",
        "R_WE",
        "contact_start",
        "contact_position",
        "contact_normal",
        "contact_force",
        "contact_slip",
        "sample_state",
        "tare_state",
        "q",
        "tau",
        "ft_force_W",
        "true_force_W",
        "command_W",
        "spot",
        "branch",
        "slip",
        "other_contacts",
        "object_name",
    )

    @property
    def n_samples(self) -> int:
        """Number of quasi-static samples N."""
        return int(self.sample_state.shape[0])

    def contacts(self, i: int) -> list[ContactPoint]:
        """The ground-truth contacts of state ``i``."""
        a, b = int(self.contact_start[i]), int(self.contact_start[i + 1])
        return [
            ContactPoint(
                position=self.contact_position[j],
                normal=self.contact_normal[j],
                force=self.contact_force[j],
                slip_speed=float(self.contact_slip[j]),
            )
            for j in range(a, b)
        ]

    def save(self, path: str | Path) -> Path:
        """Write the recording as one npz (its metadata as a JSON string inside)."""
        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        meta = json.dumps(
            {
                "format": RECORDING_FORMAT,
                "format_version": RECORDING_FORMAT_VERSION,
                "finger": self.finger,
                "metadata": self.metadata,
            }
        )
        return write_atomic(path, lambda p: np.savez_compressed(p, meta=np.array(meta), **arrays))

    @classmethod
    def load(cls, path: str | Path) -> RigRecording:
        """Read a recording written by :meth:`save`.

        Raises:
            DataFileError: missing, unreadable, or not a recording of this format version.
        """
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as npz:
                meta = json.loads(str(npz["meta"]))
                arrays = {k: npz[k] for k in cls._ARRAYS}
        except (OSError, KeyError, ValueError) as exc:
            raise DataFileError(f"rig recording {p} cannot be read: {exc}") from None
        if (
            meta.get("format") != RECORDING_FORMAT
            or meta.get("format_version") != RECORDING_FORMAT_VERSION
        ):
            raise DataFileError(
                f"{p} is not a rig recording of format {RECORDING_FORMAT!r} version "
                f"{RECORDING_FORMAT_VERSION}"
            )
        return cls(finger=str(meta["finger"]), metadata=dict(meta["metadata"]), **arrays)


class _Recorder:
    """Accumulates the states and samples of a rig run."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.p_tip: list[FloatArray] = []
        self.R_WE: list[FloatArray] = []
        self.start: list[int] = [0]
        self.tare: list[int] = []
        self.c_pos: list[FloatArray] = []
        self.c_nrm: list[FloatArray] = []
        self.c_frc: list[FloatArray] = []
        self.c_slip: list[float] = []
        self.samples: dict[str, list[Any]] = {
            k: []
            for k in (
                "sample_state",
                "q",
                "tau",
                "ft_force_W",
                "true_force_W",
                "command_W",
                "spot",
                "branch",
                "slip",
                "other_contacts",
                "object_name",
            )
        }

    def state(self, t: float, contacts: list[ContactPoint], p: FloatArray, R: FloatArray) -> int:
        self.t.append(t)
        self.p_tip.append(p)
        self.R_WE.append(R)
        for c in contacts:
            self.c_pos.append(c.position)
            self.c_nrm.append(c.normal)
            self.c_frc.append(c.force)
            self.c_slip.append(c.slip_speed)
        self.start.append(len(self.c_slip))
        return len(self.t) - 1

    def sample(self, **values: Any) -> None:
        for k, v in values.items():
            self.samples[k].append(v)

    def build(self, finger: str, metadata: dict[str, Any]) -> RigRecording:
        def stack(x: list[Any], shape: tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
            return np.array(x, dtype=dtype).reshape((-1, *shape)) if x else np.zeros((0, *shape))

        s = self.samples
        return RigRecording(
            finger=finger,
            t=np.array(self.t),
            p_tip=stack(self.p_tip, (3,)),
            R_WE=stack(self.R_WE, (3, 3)),
            contact_start=np.array(self.start, dtype=np.int64),
            contact_position=stack(self.c_pos, (3,)),
            contact_normal=stack(self.c_nrm, (3,)),
            contact_force=stack(self.c_frc, (3,)),
            contact_slip=np.array(self.c_slip, dtype=np.float64),
            sample_state=np.array(s["sample_state"], dtype=np.int64),
            tare_state=np.array(self.tare, dtype=np.int64),
            q=stack(s["q"], (16,)),
            tau=stack(s["tau"], (4,)),
            ft_force_W=stack(s["ft_force_W"], (3,)),
            true_force_W=stack(s["true_force_W"], (3,)),
            command_W=stack(s["command_W"], (3,)),
            spot=np.array(s["spot"], dtype=np.int64),
            branch=np.array(s["branch"], dtype=np.int8),
            slip=np.array(s["slip"], dtype=np.float64),
            other_contacts=np.array(s["other_contacts"], dtype=bool),
            object_name=np.array(s["object_name"], dtype=str),
            metadata=metadata,
        )


@dataclass(frozen=True)
class _Level:
    """One level of a press program: reach ``force`` (in the spot's frame: normal,
    tangent 1, tangent 2 components [N]) by a ramp, hold it, then sample (or not)."""

    force: tuple[float, float, float]
    ramp_s: float
    hold_s: float
    sample: bool
    branch: int


class _Press:
    """Runs press programs on one finger of one world (the physics of the rig)."""

    def __init__(
        self,
        finger: str,
        objects: list[ObjectSpec],
        physics_timestep: float,
        joint_friction: float,
        torque_offset: float,
        kp: float,
        kd: float,
        sample_rate_hz: float,
        ft: ForceTorqueSettings | None,
        hand: HandModel | None,
        noslip_iterations: int = 0,
    ) -> None:
        if finger not in FINGERS:
            raise UnknownNameError("finger", finger, FINGERS)
        self.finger = finger
        self.hand = hand or HandModel()
        desc = self.hand.description
        mismatch = WorldMismatch(joint_friction=joint_friction, torque_offset=(torque_offset,))
        self.world = World(
            desc,
            objects=objects,
            settings=WorldSettings(timestep=physics_timestep, mismatch=mismatch),
        )
        if noslip_iterations:
            self.world.model.opt.noslip_iterations = noslip_iterations
        self.objects = {o.name: o for o in objects}
        self.fs = desc.finger_slice(finger)
        self.kp, self.kd = kp, kd
        self.damping = 0.005  # [N m s/rad] on every joint of the finger: settles the press
        self.dt = self.world.timestep
        self.sample_period = 1.0 / sample_rate_hz
        self.ft = ForceTorqueSensor(ft) if ft is not None else None
        self.q_park = self.hand.neutral()
        for f in FINGERS:
            if f != finger:
                self.q_park[desc.finger_slice(f)] = PARKED[f]
        self.layout = TaxelLayout.load(finger, description=desc)
        self.region = TaxelRegion(self.layout)
        self.clock = 0.0

    def pose(self, rng: np.random.Generator, perturbation: float) -> FloatArray:
        """A finger pose: mid-range + U(-a, a), the others parked."""
        q = self.q_park.copy()
        mid = self.hand.neutral()[self.fs]
        q[self.fs] = np.clip(
            mid + rng.uniform(-perturbation, perturbation, 4),
            self.hand.q_min[self.fs],
            self.hand.q_max[self.fs],
        )
        return q

    def spot_frame(
        self, q: FloatArray, phi: float, s: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(p_E, p_W, n_W, t1_W, t2_W) of a chart point at pose q: the skin point in {E}
        and {W}, the outward normal and two tangents in {W} (t1 along the meridian)."""
        surf = self.layout.surface
        assert surf is not None
        pE, nE = surf.from_chart(np.array([phi]), np.array([s]))
        pE, nE = pE[0], nE[0]
        t1 = np.array([0.0, 0.0, 1.0]) - nE[2] * nE
        if np.linalg.norm(t1) < 1e-6:  # at the pole
            t1 = np.array([1.0, 0.0, 0.0]) - nE[0] * nE
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(nE, t1)
        self.hand.update(q, np.zeros(16))
        p_tip, R = self.hand.tip_pose(self.finger)
        return pE, p_tip + R @ pE, R @ nE, R @ t1, R @ t2

    def place(self, name: str, centre: FloatArray, R_obj: FloatArray) -> None:
        """Put object ``name`` there and park the others."""
        for o in self.objects:
            if o == name:
                self.world.move_object(o, centre, R_obj)
            else:
                self.world.move_object(o, np.array([0.0, 0.0, PARK_DEPTH]), np.eye(3))

    def run(
        self,
        q0: FloatArray,
        point_E: FloatArray,
        frame_W: tuple[FloatArray, FloatArray, FloatArray],
        levels: list[_Level],
        spot: int,
        rec: _Recorder,
        gap_s: float,
        obj: str,
    ) -> None:
        """Press through ``levels`` from pose q0, recording the states on the sampling grid
        and the quasi-static samples. The world is reset; the clock runs on by ``gap_s``."""
        world, hand, fs = self.world, self.hand, self.fs
        world.reset(q0)
        world.forward()
        # an empty state while the finger is away: the sensor relaxes between spots
        self.clock += gap_s
        p_tip, R_WE = world.tip_pose(self.finger)
        rec.tare.append(rec.state(self.clock, [], p_tip, R_WE))
        t0 = self.clock
        next_grid = self.sample_period
        n_W, t1_W, t2_W = frame_W
        basis = np.column_stack([n_W, t1_W, t2_W])
        previous = np.zeros(3)
        q0_f = q0[fs]
        for lev in levels:
            target = np.asarray(lev.force, dtype=float)
            n_ramp = max(1, round(lev.ramp_s / self.dt))
            n_hold = max(1, round(lev.hold_s / self.dt))
            # the model terms once per level (the press is quasi-static: the pose moves by
            # tenths of a millimetre); the PD and the force ramp at every step
            st = world.joint_state()
            hand.update(st.q, np.zeros(16))
            kin = hand.finger_kinematics(self.finger, point_E)
            JT = kin.J_v.T.copy()
            g_f = kin.g.copy()
            # the posture PD acts in the null space of J^T only: it holds the joint direction
            # that a point contact does not, without pushing on the contact
            N = np.eye(4) - JT @ np.linalg.pinv(JT)
            NK, ND = self.kp * N, self.kd * N
            hold = hand.gravity_torques() + 2.0 * q0
            f_from, f_step = basis @ previous, basis @ (target - previous)
            for k in range(n_ramp + n_hold):
                f_cmd = f_from + min(1.0, (k + 1) / n_ramp) * f_step
                st = world.joint_state()
                tau = hold - 2.0 * st.q - 0.05 * st.v
                qf, vf = st.q[fs], st.v[fs]
                tau[fs] = g_f + JT @ f_cmd + NK @ (q0_f - qf) - ND @ vf - self.damping * vf
                world.set_torques(tau)
                world.step_physics()
                t = world.time
                last = k == n_ramp + n_hold - 1
                due = t >= next_grid - 1e-9
                if not (due or (last and lev.sample)):
                    continue
                cs = world.contacts(self.finger)
                p_tip, R_WE = world.tip_pose(self.finger)
                if due:
                    i = rec.state(t0 + t, cs, p_tip, R_WE)
                    next_grid += self.sample_period * (
                        1 + math.floor((t - next_grid + 1e-9) / self.sample_period)
                    )
                    if last and lev.sample:
                        self._sample(rec, i, cs, f_cmd, spot, lev.branch, obj)
                elif last and lev.sample:  # the hold ends between two grid times: one more state
                    i = rec.state(t0 + t, cs, p_tip, R_WE)
                    self._sample(rec, i, cs, f_cmd, spot, lev.branch, obj)
            previous = target
        self.clock = t0 + world.time

    def _sample(
        self,
        rec: _Recorder,
        i: int,
        cs: list[ContactPoint],
        f_cmd: FloatArray,
        spot: int,
        branch: int,
        obj: str,
    ) -> None:
        world = self.world
        st = world.joint_state()
        tau = world.data.actuator_force[world.act_ids[self.fs]].copy()
        true_f = np.sum([c.force for c in cs], axis=0) if cs else np.zeros(3)
        if self.ft is not None:
            f_mount, t_mount = world.mount_wrench(obj)
            ft_f, _ = self.ft.read(-f_mount, -t_mount)
        else:
            ft_f = true_f.copy()
        others = any(c.other == obj for f in FINGERS if f != self.finger for c in world.contacts(f))
        rec.sample(
            sample_state=i,
            q=st.q.copy(),
            tau=tau,
            ft_force_W=ft_f,
            true_force_W=true_f,
            command_W=f_cmd.copy(),
            spot=spot,
            branch=branch,
            slip=max((c.slip_speed for c in cs), default=0.0),
            other_contacts=others,
            object_name=obj,
        )


def _staircase(
    magnitudes: tuple[float, ...], tilt: float, psi: float, ramp_s: float, hold_s: float
) -> list[_Level]:
    """Loading then unloading through ``magnitudes`` at tangential ratio ``tilt`` in the
    tangent direction at angle ``psi``."""
    up = list(magnitudes)
    down = up[::-1][1:]
    c, s = math.cos(psi), math.sin(psi)
    levels = []
    for j, fn in enumerate(up + down):
        branch = 0 if j in (0, len(up) - 1) else (1 if j < len(up) else -1)
        levels.append(_Level((fn, tilt * fn * c, tilt * fn * s), ramp_s, hold_s, True, branch))
    return levels


def record_presses(
    finger: str, settings: RigSettings | None = None, hand: HandModel | None = None
) -> RigRecording:
    """Run the calibration protocol on one fingertip (MuJoCo) and return the recording."""
    cfg = settings or RigSettings()
    r = cfg.indenter_radius
    obj = ObjectSpec(
        name="indenter",
        shape="sphere",
        size=(r,),
        position=(0.0, 0.0, PARK_DEPTH),
        friction=cfg.friction,
        fixed=True,
        force_torque=True,
    )
    press = _Press(
        finger,
        [obj],
        cfg.physics_timestep,
        cfg.joint_friction,
        cfg.torque_offset,
        cfg.kp,
        cfg.kd,
        cfg.sample_rate_hz,
        cfg.force_torque,
        hand,
        cfg.noslip_iterations,
    )
    rng = np.random.default_rng([cfg.seed, FINGERS.index(finger)])
    spots = press.region.grid(cfg.grid_pitch, cfg.edge_margin)
    order = rng.permutation(len(spots))
    rec = _Recorder()
    for j, idx in enumerate(order):
        phi, s = spots[idx]
        q0 = press.pose(rng, cfg.joint_perturbation)
        point_E, p_W, n_W, t1_W, t2_W = press.spot_frame(q0, phi, s)
        press.place("indenter", p_W + r * n_W, np.eye(3))
        levels: list[_Level] = []
        for tilt in cfg.tilts:
            psi = float(rng.uniform(-math.pi, math.pi))
            levels += _staircase(cfg.magnitudes, tilt, psi, cfg.ramp_s, cfg.hold_s)
        press.run(q0, point_E, (n_W, t1_W, t2_W), levels, j, rec, cfg.reposition_s, "indenter")
    meta = {"protocol": "calibration", "rig": cfg.to_json(), "spots": len(spots)}
    meta["mujoco_warnings"] = press.world.warnings()
    return rec.build(finger, meta)


def _heldout_size(shape: str, rng: np.random.Generator) -> tuple[float, ...]:
    """MuJoCo size of a held-out object: a larger sphere than the indenter, a cylinder, or a
    4 mm bar (a box touching with its -x face, across the meridian: a patch, not a line)."""
    if shape == "sphere":
        return (float(rng.uniform(0.012, 0.025)),)
    if shape == "cylinder":
        return (float(rng.uniform(0.005, 0.012)), 0.015)
    return (0.01, 0.002, 0.015)


def record_heldout(
    finger: str, settings: HeldoutSettings | None = None, hand: HandModel | None = None
) -> RigRecording:
    """Record the held-out contacts of one fingertip (MuJoCo; see :class:`HeldoutSettings`).

    The recording's ``true_force_W`` is the ground truth of the evaluation (no F/T sensor
    is used: ``ft_force_W`` is the same)."""
    cfg = settings or HeldoutSettings()
    rng = np.random.default_rng([cfg.seed, 1000 + FINGERS.index(finger)])
    # one object of each kind and size class, re-placed per contact
    specs: list[ObjectSpec] = []
    sizes: dict[str, list[tuple[float, ...]]] = {}
    probe = np.random.default_rng(cfg.seed)
    for shape in cfg.shapes:
        for i in range(3):
            size = _heldout_size(shape, probe)
            name = f"{shape}_{i}"
            sizes.setdefault(shape, []).append(size)
            specs.append(
                ObjectSpec(
                    name=name,
                    shape=shape,
                    size=size,
                    position=(0.0, 0.0, PARK_DEPTH),
                    friction=cfg.friction,
                    fixed=True,
                )
            )
    press = _Press(
        finger,
        specs,
        cfg.physics_timestep,
        0.0,
        0.0,
        cfg.kp,
        cfg.kd,
        cfg.sample_rate_hz,
        None,
        hand,
        cfg.noslip_iterations,
    )
    rec = _Recorder()
    lo, hi = cfg.magnitude
    for j in range(cfg.n_contacts):
        shape = cfg.shapes[j % len(cfg.shapes)]
        i_obj = int(rng.integers(0, 3))
        name = f"{shape}_{i_obj}"
        phi, s = press.region.draw(rng)
        q0 = press.pose(rng, cfg.joint_perturbation)
        point_E, p_W, n_W, t1_W, t2_W = press.spot_frame(q0, phi, s)
        size = sizes[shape][i_obj]
        if shape == "sphere":
            dist, R_obj = size[0], np.eye(3)
        elif shape == "cylinder":
            beta = math.radians(rng.uniform(50.0, 130.0))
            a = math.cos(beta) * t1_W + math.sin(beta) * t2_W
            dist, R_obj = size[0], np.column_stack([n_W, np.cross(a, n_W), a])
        else:
            dist, R_obj = size[0], np.column_stack([n_W, t1_W, t2_W])
        press.place(name, p_W + dist * n_W, R_obj)
        fn = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        tilt = float(rng.uniform(0.0, cfg.max_tilt))
        psi = float(rng.uniform(-math.pi, math.pi))
        c, sn = math.cos(psi), math.sin(psi)
        target = (fn, tilt * fn * c, tilt * fn * sn)
        levels = []
        branch = 1
        if rng.uniform() < cfg.unloading_fraction:
            peak = fn * float(rng.uniform(1.2, 2.0))
            levels.append(
                _Level((peak, tilt * peak * c, tilt * peak * sn), cfg.ramp_s, 0.02, False, 1)
            )
            branch = -1
        levels.append(_Level(target, cfg.ramp_s, cfg.hold_s, True, branch))
        press.run(q0, point_E, (n_W, t1_W, t2_W), levels, j, rec, cfg.reposition_s, name)
    meta = {"protocol": "heldout", "heldout": cfg.to_json()}
    meta["mujoco_warnings"] = press.world.warnings()
    return rec.build(finger, meta)


@dataclass
class ReplayedFrames:
    """The tactile frames of a recording's quasi-static samples, for one sensor.

    Attributes:
        counts: (N, n, 3) counts of each sample's frame.
        raw: the raw-count contact estimate of each (for the contact point and normal).
    """

    counts: FloatArray
    contact_E: FloatArray
    normal_E: FloatArray
    contact_valid: np.ndarray


def replay_frames(
    recording: RigRecording,
    sensor: TactileSensorSettings | XelaSensor,
    layout: TaxelLayout | None = None,
    time_offset: float = 0.0,
) -> ReplayedFrames:
    """Feed a recording to a simulated uSkin in time order (every state of the sampling grid,
    as a live sensor sees them; tared at the recording's tare states, unloaded, before each
    spot) and keep the frames of the quasi-static samples, with their raw-count contact
    estimates.

    Args:
        recording: the rig's recording.
        sensor: a sensor's settings (a new sensor), or a sensor to continue (its state,
            temperature and drift run on: a calibration session, then the use).
        layout: the fingertip's layout (default: the bundled one; with a sensor, its own).
        time_offset: added to the recording's times [s] (after the sensor's last sample).
    """
    if isinstance(sensor, XelaSensor):
        xs = sensor
        lay = xs.layout
    else:
        lay = layout or TaxelLayout.load(recording.finger)
        xs = XelaSensor(lay, sensor)
    if lay.finger != recording.finger:
        raise ConfigError(f"sensor of {lay.finger} given for a recording of {recording.finger}")
    est = ContactEstimator(lay, full_scale=xs.settings.full_scale)
    n = lay.n_taxels
    N = recording.n_samples
    counts = np.empty((N, n, 3))
    contact_E = np.empty((N, 3))
    normal_E = np.empty((N, 3))
    valid = np.zeros(N, dtype=bool)
    want = np.full(len(recording.t), -1, dtype=np.int64)
    want[recording.sample_state] = np.arange(N)
    tare = np.zeros(len(recording.t), dtype=bool)
    tare[recording.tare_state] = True
    for i in range(len(recording.t)):
        frame = xs.measure(
            time_offset + float(recording.t[i]),
            recording.contacts(i),
            recording.p_tip[i],
            recording.R_WE[i],
        )
        if tare[i]:  # unloaded: zero the baseline, as the rig does before each press
            xs.tare()
        j = int(want[i])
        if j < 0:
            continue
        counts[j] = frame.counts
        e = est.estimate(frame, recording.R_WE[i])
        contact_E[j] = e.position_E
        normal_E[j] = e.R_EC[:, 2]
        valid[j] = e.valid
    return ReplayedFrames(counts, contact_E, normal_E, valid)


def replay(
    recording: RigRecording,
    sensor: TactileSensorSettings | XelaSensor,
    layout: TaxelLayout | None = None,
) -> CalibrationDataset:
    """The calibration data set of one sensor from a rig recording: counts of the
    quasi-static samples, the F/T reading in {E} (the reference), q, tau and the raw-count
    contact estimate (what an in-situ calibration uses). ``sensor``: settings (a new
    sensor) or a sensor (it runs on; see :func:`replay_frames`)."""
    fr = replay_frames(recording, sensor, layout)
    R = recording.R_WE[recording.sample_state]
    force_E = np.einsum("nji,nj->ni", R, recording.ft_force_W)
    settings = sensor.settings if isinstance(sensor, XelaSensor) else sensor
    meta = {
        "sensor": asdict(settings),
        "recording": recording.metadata,
    }
    return CalibrationDataset(
        finger=recording.finger,
        counts=fr.counts,
        force_E=force_E,
        R_WE=R,
        q=recording.q,
        tau=recording.tau,
        contact_E=fr.contact_E,
        normal_E=fr.normal_E,
        contact_valid=fr.contact_valid,
        spot=recording.spot,
        branch=recording.branch,
        timestamp=recording.t[recording.sample_state],
        metadata=meta,
    )


__all__ = [
    "HeldoutSettings",
    "RigRecording",
    "RigSettings",
    "record_heldout",
    "record_presses",
    "replay",
    "replay_frames",
]
