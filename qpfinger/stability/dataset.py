"""Simulated tactile dataset for the contact-stability classifier, labelled from MuJoCo.

Episodes
--------
Each episode is one fingertip (index, middle, ring or thumb) of the Allegro hand in a
:class:`qpfinger.simulation.World` with one FIXED object (box, cylinder, sphere or capsule,
friction 0.3-1.2) placed tangent to a random point of the taxelised pad, 1-3.5 mm away from
it. The physics runs at 1 kHz; the fingertip's simulated uSkin
(:class:`qpfinger.tactile.XelaSensor`, 150 Hz, 5 ms latency, a per-episode noise level and a
per-episode sensor seed, hence its own gains, offsets and cross-talk) is fed with MuJoCo's
ground-truth contacts at every step. The finger is driven by the experimenter's force law

    tau = g(q) + J_v(q)^T f_cmd - D v + N (K_0 (q_0 - q) - D_0 v),   N = I - J_v^T (J_v^T)^+

with J_v the linear Jacobian of the ground-truth contact point (the pad's aim point before
contact), D = 0.01 N m s/rad, and a posture term in the null space of J_v^T that holds the
one joint direction that a point contact does not hold. The commanded force is
f_cmd = f_n n + rho f_n t, n the ground-truth contact normal (into the object), t a tangent
direction fixed per segment, f_n and the tangential ratio rho piecewise linear in time.

Phases: approach (f_n = 0.2-0.4 N) until first contact; a stable hold at 0.3-2 N with one or
two ramps of f_n and rho (|rho| <= 0.5 mu: inside the friction cone, away from the faster creep
near its edge) for 0.3-0.8 s; then one event:

* ``hold``: no event (force and direction keep changing inside the cone);
* ``push``: rho ramps to 1.3-2.5 mu in 0.05-0.3 s: the finger slides along the surface (often
  off the object); with probability 0.4 rho returns to 0.2 mu and the contact sticks again;
* ``friction_drop``: the object's friction drops below the held ratio (fault injection,
  :meth:`World.set_object_friction`): slip; with probability 0.4 it is restored later;
* ``retract``: f_cmd = -f_r n_pad (0.2-1 N) for 80 ms, then a joint hold: contact lost; with
  probability 0.5 the finger approaches again and makes a new contact;
* ``unload``: f_n ramps to 0 while the tangential force stays: slip, then loss.

Labels (ground truth at each frame's ``timestamp``)
---------------------------------------------------
With F_n = sum_i f_i . n_i the normal force of the fingertip on the object over MuJoCo's
contact points and v_s the normal-force weighted mean sliding speed at those points:

* in contact: F_n >= ``contact_force_threshold`` (0.05 N);
* stable (label 1): in contact and v_s < ``slip_speed_threshold`` (1 mm/s). MuJoCo's soft
  contact creeps at about 0.2 mm/s under a tangential load inside the friction cone
  (elliptic cone, impratio 10), and up to about 0.9 mm/s right at the cone's edge: the
  threshold sits above that creep, so that creeping inside the cone is stable;
* unstable (label 0): sliding (v_s >= threshold) or not in contact, AFTER the first contact
  of the episode;
* unlabelled (label -1): frames before the first contact, which are neither stable nor
  unstable; and in-contact frames whose contact the taxels barely sense: the share of a
  load at the centre of pressure that reaches the taxels (the sensor's own spreading kernel,
  :meth:`XelaSensor.force_shares`) is below ``min_coverage`` (0.5), e.g. when the finger has
  slid or rolled onto the bare proximal end of its capsule. No tactile classifier can judge
  a contact its sensor does not see. Unlabelled frames are left out of training and scoring
  (the classifier still runs over them, so that its window is filled as in the closed loop);
  the dataset keeps their ``coverage``.

Onsets: a ground-truth onset is a step where the 1 kHz label changes from stable (held for at
least ``onset_min_stable_s``, 30 ms) to unstable (held for at least ``onset_min_unstable_s``,
30 ms); its kind is ``slip`` when still in contact, ``loss`` otherwise.

File format
-----------
:meth:`StabilityDataset.save` writes ``<name>.npz`` (``numpy.savez_compressed``) with arrays

==================  =====================  ==================================================
key                 shape, dtype           meaning
==================  =====================  ==================================================
counts              (F, 30, 3) int16       the frames' counts (:class:`TactileFrame.counts`);
                    or float32             int16 when they are whole counts (the default
                                           quantisation of 1 count), float32 otherwise
timestamp           (F,) float64           sample time of each frame [s]
received            (F,) float64           delivery time (timestamp + latency) [s]
episode             (F,) int32             episode id of each frame (frames are grouped and
                                           time-ordered per episode)
label               (F,) int8              1 stable, 0 unstable, -1 unlabelled (see above)
normal_force        (F,) float32           ground-truth F_n at the timestamp [N]
slip_speed          (F,) float32           ground-truth v_s at the timestamp [m/s]
coverage            (F,) float32           fraction of the load the taxels sense [-]
onset_episode       (K,) int32             episode of each ground-truth onset
onset_time          (K,) float64           time of the onset [s]
onset_kind          (K,) int8              0 slip, 1 loss
metadata            () str                 the JSON metadata below
==================  =====================  ==================================================

and ``<name>.json`` beside it (the same metadata, for reading without numpy): ``format``
("qpfinger-stability-dataset"), ``format_version``, ``qpfinger_version``, ``generator`` (the
:class:`GeneratorSettings`), and ``episodes``, one record per episode: ``id``, ``seed`` (it
regenerates that episode alone), ``finger``, ``shape``, ``size``, ``friction``,
``noise_std``, ``sensor_seed``, ``event``, ``heldout`` (object/friction never used for
training), ``first_contact`` [s], ``duration`` [s], ``n_frames``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError
from qpfinger.types import FINGERS, FloatArray

if TYPE_CHECKING:  # pragma: no cover
    from qpfinger.hand import HandModel

DATASET_FORMAT = "qpfinger-stability-dataset"
DATASET_FORMAT_VERSION = 1

SHAPES: tuple[str, ...] = ("box", "cylinder", "sphere", "capsule")
EVENTS: tuple[str, ...] = ("hold", "push", "friction_drop", "retract", "unload")
ONSET_KINDS: tuple[str, ...] = ("slip", "loss")

_ARRAY_KEYS = (
    "counts",
    "timestamp",
    "received",
    "episode",
    "label",
    "normal_force",
    "slip_speed",
    "coverage",
    "onset_episode",
    "onset_time",
    "onset_kind",
)


@dataclass(frozen=True)
class GeneratorSettings:
    """What :func:`generate_dataset` draws from; every episode is a function of its seed.

    Attributes:
        n_episodes: number of episodes [-].
        seed: master seed; episode i's seed is drawn from it [-].
        fingers: fingers to use (uniformly).
        shapes: object shapes to use (uniformly).
        friction_range: object friction coefficient, uniform [-].
        heldout_shapes: shapes whose episodes are held out of training.
        heldout_friction: friction band [lo, hi) whose episodes are held out of training [-].
        noise_levels: white-noise standard deviations of the sensor, uniform choice [counts];
            offset and drift scale with it (x1.5 and x0.5).
        event_weights: relative frequency of each event of :data:`EVENTS`.
        physics_timestep: [s].
        max_duration: longest episode [s].
        sensor_rate_hz: tactile sampling rate [Hz].
        sensor_latency_s: tactile latency [s].
        slip_speed_threshold: sliding speed above which a contact slips [m/s].
        contact_force_threshold: normal force below which there is no contact [N].
        onset_min_stable_s: stable time before an onset [s].
        onset_min_unstable_s: unstable time after an onset [s].
        min_coverage: in-contact frames whose load the taxels sense less than this fraction
            of are unlabelled (the contact is off the sensor) [-].
    """

    n_episodes: int = 400
    seed: int = 0
    fingers: tuple[str, ...] = FINGERS
    shapes: tuple[str, ...] = SHAPES
    friction_range: tuple[float, float] = (0.3, 1.2)
    heldout_shapes: tuple[str, ...] = ("capsule",)
    heldout_friction: tuple[float, float] = (0.6, 0.75)
    noise_levels: tuple[float, ...] = (1.0, 2.0, 4.0)
    event_weights: tuple[float, ...] = (0.2, 0.3, 0.15, 0.2, 0.15)
    physics_timestep: float = 0.001
    max_duration: float = 2.0
    sensor_rate_hz: float = 150.0
    sensor_latency_s: float = 0.005
    slip_speed_threshold: float = 1e-3
    contact_force_threshold: float = 0.05
    onset_min_stable_s: float = 0.03
    onset_min_unstable_s: float = 0.03
    min_coverage: float = 0.5

    def __post_init__(self) -> None:
        if self.n_episodes < 1:
            raise ConfigError(f"n_episodes must be >= 1, got {self.n_episodes}")
        for f in self.fingers:
            if f not in FINGERS:
                raise UnknownNameError("finger", f, FINGERS)
        for s in (*self.shapes, *self.heldout_shapes):
            if s not in SHAPES:
                raise UnknownNameError("object shape", s, SHAPES)
        lo, hi = self.friction_range
        if not (0.0 < lo <= hi <= 5.0):
            raise ConfigError(f"friction_range must satisfy 0 < lo <= hi <= 5, got {lo, hi}")
        if (
            len(self.event_weights) != len(EVENTS)
            or min(self.event_weights) < 0
            or sum(self.event_weights) <= 0
        ):
            raise ConfigError(
                f"event_weights takes {len(EVENTS)} non-negative weights ({', '.join(EVENTS)})"
            )
        if not self.noise_levels or min(self.noise_levels) < 0:
            raise ConfigError("noise_levels must be a non-empty list of values >= 0 [counts]")
        if self.physics_timestep <= 0 or self.max_duration <= 0.5:
            raise ConfigError("physics_timestep must be > 0 and max_duration > 0.5 s")

    def to_json(self) -> dict[str, Any]:
        """The settings as plain JSON values."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> GeneratorSettings:
        """Inverse of :meth:`to_json` (unknown keys raise :class:`ConfigError`)."""
        names = {f for f in cls.__dataclass_fields__}
        bad = sorted(set(d) - names)
        if bad:
            raise ConfigError(
                f"unknown generator settings {bad}; valid: {', '.join(sorted(names))}"
            )
        kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kwargs)


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines one episode (drawn from its seed by :func:`draw_episode`)."""

    id: int
    seed: int
    finger: str
    shape: str
    size: tuple[float, ...]
    friction: float
    noise_std: float
    sensor_seed: int
    event: str
    heldout: bool
    aim_phi: float  # [rad] angle of the aim point about the fingertip axis
    aim_s: float  # [m] arc length of the aim point from the tip pole
    gap: float  # [m] initial distance between pad and object
    axis_angle: float  # [rad] direction of a cylinder/capsule axis / box edges about n
    q_offset: tuple[float, ...]  # [rad] offset of the finger's 4 joints from mid-range
    approach_force: float  # [N]
    hold_time: float  # [s] from first contact to the event
    event_time: float  # [s] from the event to the end
    keys_fn: tuple[float, ...]  # [N] normal force at the hold's key points
    keys_rho: tuple[float, ...]  # [-] tangential ratio / mu at the hold's key points
    tangent_angles: tuple[float, ...]  # [rad] tangent direction about n per key point
    event_params: tuple[float, ...]  # event-specific numbers (see _EpisodeRunner)


@dataclass
class EpisodeData:
    """The frames and ground truth of one simulated episode."""

    spec: EpisodeSpec
    counts: FloatArray
    timestamp: FloatArray
    received: FloatArray
    label: np.ndarray
    normal_force: FloatArray
    slip_speed: FloatArray
    coverage: FloatArray
    onset_time: FloatArray
    onset_kind: np.ndarray
    first_contact: float
    duration: float


def package_version(name: str) -> str:
    """Installed version of a distribution; for qpfinger run from a source checkout, the
    version in its ``pyproject.toml``; else ``"unknown"``."""
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        pass
    if name == "qpfinger":
        import tomllib

        pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
        try:
            return str(tomllib.loads(pyproject.read_text())["project"]["version"])
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            pass
    return "unknown"


def _is_heldout(settings: GeneratorSettings, shape: str, friction: float) -> bool:
    lo, hi = settings.heldout_friction
    return shape in settings.heldout_shapes or lo <= friction < hi


def draw_episode(settings: GeneratorSettings, episode_id: int, seed: int) -> EpisodeSpec:
    """Draw an episode's parameters from its seed (deterministic)."""
    rng = np.random.default_rng(seed)
    finger = str(rng.choice(list(settings.fingers)))
    shape = str(rng.choice(list(settings.shapes)))
    mu = float(rng.uniform(*settings.friction_range))
    if shape == "box":
        size: tuple[float, ...] = (
            float(rng.uniform(0.005, 0.02)),
            float(rng.uniform(0.012, 0.03)),
            float(rng.uniform(0.012, 0.03)),
        )
    elif shape == "sphere":
        size = (float(rng.uniform(0.008, 0.04)),)
    else:  # cylinder (radius, half-height), capsule (radius, half-length)
        size = (float(rng.uniform(0.006, 0.035)), float(rng.uniform(0.015, 0.04)))
    w = np.asarray(settings.event_weights, dtype=float)
    event = str(rng.choice(list(EVENTS), p=w / w.sum()))
    n_keys = int(rng.integers(2, 4))
    keys_fn = tuple(float(x) for x in rng.uniform(0.3, 2.0, n_keys))
    keys_rho = tuple(float(x) for x in rng.uniform(0.0, 0.5, n_keys))
    if event in ("friction_drop", "unload"):  # a tangential load that the event can release
        keys_rho = (*keys_rho[:-1], float(rng.uniform(0.3, 0.5)))
    tangent_angles = tuple(float(x) for x in rng.uniform(-math.pi, math.pi, n_keys))
    if event == "push":
        event_params: tuple[float, ...] = (
            float(rng.uniform(1.3, 2.5)),  # final rho / mu
            float(rng.uniform(0.05, 0.3)),  # ramp time [s]
            float(rng.uniform() < 0.4),  # re-stick
            float(rng.uniform(0.15, 0.35)),  # slide time before re-stick [s]
        )
    elif event == "friction_drop":
        event_params = (
            float(rng.uniform(0.3, 0.8)),  # new friction / held tangential ratio
            float(rng.uniform() < 0.4),  # restore
            float(rng.uniform(0.1, 0.3)),  # time before restore [s]
        )
    elif event == "retract":
        event_params = (
            float(rng.uniform(0.2, 1.0)),  # retract force [N]
            float(rng.uniform() < 0.5),  # approach again
            float(rng.uniform(0.1, 0.25)),  # time off before approaching again [s]
        )
    elif event == "unload":
        event_params = (float(rng.uniform(0.15, 0.5)),)  # time to unload [s]
    else:
        event_params = ()
    return EpisodeSpec(
        id=episode_id,
        seed=seed,
        finger=finger,
        shape=shape,
        size=size,
        friction=mu,
        noise_std=float(rng.choice(list(settings.noise_levels))),
        sensor_seed=int(rng.integers(0, 2**31 - 1)),
        event=event,
        heldout=_is_heldout(settings, shape, mu),
        aim_phi=float(rng.uniform(-0.6, 0.6)),
        aim_s=float(rng.uniform(0.55, 0.95)),  # fraction of the taxelised meridian
        gap=float(rng.uniform(0.001, 0.0035)),
        axis_angle=float(rng.uniform(0.0, math.pi)),
        q_offset=tuple(float(x) for x in rng.uniform(-0.25, 0.25, 4)),
        approach_force=float(rng.uniform(0.2, 0.4)),
        hold_time=float(rng.uniform(0.3, 0.8)),
        event_time=float(rng.uniform(0.4, 0.7)),
        keys_fn=keys_fn,
        keys_rho=keys_rho,
        tangent_angles=tangent_angles,
        event_params=event_params,
    )


def episode_seeds(settings: GeneratorSettings) -> list[int]:
    """The episodes' seeds, drawn from the master seed."""
    rng = np.random.default_rng(settings.seed)
    return [int(s) for s in rng.integers(0, 2**31 - 1, settings.n_episodes)]


# -- simulation -----------------------------------------------------------------------------
_HAND: HandModel | None = None


def _hand() -> HandModel:
    global _HAND
    if _HAND is None:
        from qpfinger.hand import HandModel

        _HAND = HandModel()
    return _HAND


def _interp(t: float, ts: list[float], xs: list[float]) -> float:
    return float(np.interp(t, ts, xs))


class _EpisodeRunner:
    """Runs one episode: world, sensor, experimenter's force law, ground truth."""

    D = 0.01  # joint damping of the force law [N m s/rad]
    K0 = 0.05  # null-space posture stiffness [N m/rad]
    D0 = 0.005  # null-space posture damping [N m s/rad]
    KP_HOLD = 0.6  # joint PD stiffness when holding free [N m/rad]
    KD_HOLD = 0.02  # [N m s/rad]

    def __init__(self, spec: EpisodeSpec, settings: GeneratorSettings) -> None:
        from qpfinger.geometry import matrix_to_rpy
        from qpfinger.simulation import ObjectSpec, World, WorldSettings
        from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor

        self.spec = spec
        self.settings = settings
        hand = _hand()
        self.hand = hand
        desc = hand.description
        self.sl = desc.finger_slice(spec.finger)
        q0 = hand.neutral()
        q0[self.sl] = np.clip(
            q0[self.sl] + np.asarray(spec.q_offset),
            hand.q_min[self.sl] + 0.05,
            hand.q_max[self.sl] - 0.05,
        )
        self.q0 = q0
        layout = TaxelLayout.load(spec.finger, description=desc)
        surf = layout.surface
        assert surf is not None
        _, s_t = surf.to_chart(layout.positions)
        s_lo, s_hi = float(s_t.min()), float(s_t.max())
        s_aim = s_lo + spec.aim_s * (s_hi - s_lo)
        p_aim, n_aim = surf.from_chart(np.array([spec.aim_phi]), np.array([s_aim]))
        self.aim_E = p_aim[0]
        self.aim_n_E = n_aim[0]
        hand.update(q0, np.zeros(16))
        p_tip, R = hand.tip_pose(spec.finger)
        n = R @ self.aim_n_E
        p = p_tip + R @ self.aim_E
        # tangent axes about n: a from the fingertip axis, rotated by axis_angle
        z = R[:, 2] - (R[:, 2] @ n) * n
        z /= np.linalg.norm(z)
        y = np.cross(n, z)
        ca, sa = math.cos(spec.axis_angle), math.sin(spec.axis_angle)
        a1 = ca * z + sa * y
        a2 = np.cross(n, a1)
        # box: x (its half-size size[0]) along n; sphere: any; cylinder/capsule: axis z along a1
        centre = p + n * (spec.size[0] + spec.gap)
        if spec.shape in ("box", "sphere"):
            Ro = np.column_stack([n, a1, a2])
        else:
            Ro = np.column_stack([n, a2, a1])
        rpy = matrix_to_rpy(Ro)
        self.obj = ObjectSpec(
            name="object",
            shape=spec.shape,
            size=spec.size,
            position=tuple(centre),
            rpy=(float(rpy[0]), float(rpy[1]), float(rpy[2])),
            friction=spec.friction,
            fixed=True,
        )
        self.world = World(desc, [self.obj], WorldSettings(timestep=settings.physics_timestep))
        self.world.reset(q0)
        ns = spec.noise_std
        self.sensor = XelaSensor(
            layout,
            TactileSensorSettings(
                rate_hz=settings.sensor_rate_hz,
                latency_s=settings.sensor_latency_s,
                noise_std=ns,
                offset_std=1.5 * ns,
                drift_std=0.5 * ns,
                seed=spec.sensor_seed,
            ),
        )

    # -- the experimenter's plan -------------------------------------------------------
    def _tangent(self, n: FloatArray, angle: float, R: FloatArray) -> FloatArray:
        z = R[:, 2] - (R[:, 2] @ n) * n
        nz = float(np.linalg.norm(z))
        z = z / nz if nz > 1e-9 else np.cross(n, R[:, 1])
        y = np.cross(n, z)
        return math.cos(angle) * z + math.sin(angle) * y

    def run(self) -> EpisodeData:
        spec, st = self.spec, self.settings
        world, hand, sensor = self.world, self.hand, self.sensor
        dt = world.timestep
        mu = spec.friction
        n_max = round(st.max_duration / dt)
        fn_gt = np.zeros(n_max + 1)
        vs_gt = np.zeros(n_max + 1)
        cov_gt = np.ones(n_max + 1)
        frames_counts: list[FloatArray] = []
        frames_t: list[float] = []
        frames_r: list[float] = []
        last_frame_t = -1.0
        t_contact: float | None = None
        t_end = st.max_duration
        mode = "approach"
        q_hold = self.q0.copy()
        tdir = None
        held_rho = 0.0
        retract_start = -1.0
        reapproach_at = math.inf
        friction_restore_at = math.inf
        ev_done = False
        cs = world.contacts(spec.finger)
        k = 0
        while True:
            t = world.time
            # ---- ground truth now, sensor sample from the same state -----------------
            fn, vs, pc, nc = self._ground_truth(cs)
            fn_gt[k] = fn
            vs_gt[k] = vs
            p_tip, R = world.tip_pose(spec.finger)
            if fn > 0.0:
                cov_gt[k] = self._coverage(pc, nc, p_tip, R)
            frame = sensor.update(t, cs, p_tip, R)
            if frame is not None and frame.timestamp > last_frame_t:
                last_frame_t = frame.timestamp
                frames_counts.append(np.asarray(frame.counts, dtype=np.float32))
                frames_t.append(frame.timestamp)
                frames_r.append(frame.received)
            if t_contact is None and fn >= st.contact_force_threshold:
                t_contact = t
                t_end = min(t + spec.hold_time + spec.event_time, st.max_duration)
                mode = "hold"
            if t_contact is None and t > 0.6:  # never touched: stop early, all unlabelled
                t_end = t
            if k >= n_max or t >= t_end - 1e-9:
                break
            # ---- command ----------------------------------------------------------------
            jst = world.joint_state()
            hand.update(jst.q, jst.v)
            tau = hand.gravity_torques()
            others = np.ones(16, dtype=bool)
            others[self.sl] = False
            tau[others] += (
                self.KP_HOLD * (self.q0[others] - jst.q[others]) - self.KD_HOLD * jst.v[others]
            )
            in_contact = fn >= 0.01
            if in_contact:
                point_E = R.T @ (pc - p_tip)
                n = nc
            else:
                point_E = self.aim_E
                n = R @ self.aim_n_E
            kin = hand.finger_kinematics(spec.finger, point_E)
            f_cmd = np.zeros(3)
            free_hold = False
            if mode == "approach":
                f_cmd = spec.approach_force * n
            else:
                assert t_contact is not None
                tc = t - t_contact
                t_ev = spec.hold_time
                n_keys = len(spec.keys_fn)
                key_t = [0.0] + [0.15 + (t_ev - 0.15) * i / n_keys for i in range(1, n_keys + 1)]
                fn_keys = [spec.approach_force, *spec.keys_fn]
                rho_keys = [0.0, *spec.keys_rho]
                fn_c = _interp(tc, key_t, fn_keys)
                rho_c = _interp(tc, key_t, rho_keys) * mu
                ang = _interp(tc, key_t[1:], list(np.unwrap(spec.tangent_angles)))
                tdir = self._tangent(n, ang, R)
                if tc >= t_ev:
                    te = tc - t_ev
                    fn_c, rho_c = fn_keys[-1], rho_keys[-1] * mu
                    ev, prm = spec.event, spec.event_params
                    if ev == "push":
                        rho_end, ramp, restick, slide = prm
                        rho_c = _interp(te, [0.0, ramp], [rho_c, rho_end * mu])
                        if restick > 0.5 and te > ramp + slide:
                            rho_c = _interp(
                                te, [ramp + slide, ramp + slide + 0.05], [rho_end * mu, 0.2 * mu]
                            )
                    elif ev == "friction_drop":
                        ratio, restore, t_restore = prm
                        if not ev_done:
                            held_rho = max(rho_c, 0.05)
                            world.set_object_friction("object", max(ratio * held_rho, 0.02))
                            ev_done = True
                            if restore > 0.5:
                                friction_restore_at = t + t_restore
                        if t >= friction_restore_at:
                            world.set_object_friction("object", mu)
                            friction_restore_at = math.inf
                    elif ev == "retract":
                        _, again, t_off = prm
                        if not ev_done:
                            ev_done = True
                            retract_start = t
                            if again > 0.5:
                                reapproach_at = t + 0.08 + t_off
                        if t < retract_start + 0.08:
                            mode = "retract"
                        elif t < reapproach_at:
                            if mode != "free":
                                q_hold = jst.q.copy()
                            mode = "free"
                        else:
                            mode = "reapproach"
                    elif ev == "unload":
                        (t_unload,) = prm
                        ft_abs = rho_c * fn_c
                        fn_c = _interp(te, [0.0, t_unload], [fn_c, 0.0])
                        rho_c = ft_abs / max(fn_c, 1e-3)
                        if fn_c <= 0.0:
                            rho_c = 0.0
                            if te < t_unload + 0.08:
                                mode = "retract"
                            else:
                                if mode != "free":
                                    q_hold = jst.q.copy()
                                mode = "free"
                if mode == "retract":
                    f_cmd = (
                        -spec.event_params[0] * (R @ self.aim_n_E)
                        if spec.event == "retract"
                        else -0.3 * (R @ self.aim_n_E)
                    )
                elif mode == "free":
                    free_hold = True
                elif mode == "reapproach":
                    f_cmd = spec.approach_force * n
                else:
                    f_cmd = fn_c * n + rho_c * fn_c * tdir
            if free_hold:
                tau[self.sl] += self.KP_HOLD * (q_hold[self.sl] - kin.q) - self.KD_HOLD * kin.v
            else:
                J = kin.J_v
                Nproj = np.eye(4) - J.T @ np.linalg.pinv(J.T)
                tau[self.sl] = (
                    kin.g
                    + J.T @ f_cmd
                    - self.D * kin.v
                    + Nproj @ (self.K0 * (self.q0[self.sl] - kin.q) - self.D0 * kin.v)
                )
            world.step(tau)
            cs = world.contacts(spec.finger)
            k += 1
        n_steps = k + 1
        fn_gt = fn_gt[:n_steps]
        vs_gt = vs_gt[:n_steps]
        cov_gt = cov_gt[:n_steps]
        return self._package(
            np.array(frames_counts, dtype=np.float64).reshape(-1, 30, 3),
            np.array(frames_t),
            np.array(frames_r),
            fn_gt,
            vs_gt,
            cov_gt,
            dt,
            t_contact if t_contact is not None else math.inf,
            world.time,
        )

    def _ground_truth(self, cs: list[Any]) -> tuple[float, float, FloatArray, FloatArray]:
        """(F_n [N], weighted sliding speed [m/s], centre of pressure, mean normal)."""
        if not cs:
            return 0.0, 0.0, np.zeros(3), np.zeros(3)
        fn = np.array([max(float(c.force @ c.normal), 0.0) for c in cs])
        total = float(fn.sum())
        if total <= 1e-9:
            return 0.0, 0.0, cs[0].position, cs[0].normal
        w = fn / total
        vs = float(sum(wi * c.slip_speed for wi, c in zip(w, cs, strict=True)))
        pc = np.sum([wi * c.position for wi, c in zip(w, cs, strict=True)], axis=0)
        nc = np.sum([wi * c.normal for wi, c in zip(w, cs, strict=True)], axis=0)
        nc = nc / max(float(np.linalg.norm(nc)), 1e-12)
        return total, vs, pc, nc

    def _coverage(self, pc: FloatArray, nc: FloatArray, p_tip: FloatArray, R: FloatArray) -> float:
        """Fraction of a normal load at the centre of pressure that the taxels sense [-]."""
        from qpfinger.types import ContactPoint

        unit = ContactPoint(position=pc, normal=nc, force=nc, slip_speed=0.0)
        shares = self.sensor.force_shares([unit], p_tip, R)
        return float(shares.sum(axis=0) @ (R.T @ nc))

    def _package(
        self,
        counts: FloatArray,
        ts: FloatArray,
        rs: FloatArray,
        fn_gt: FloatArray,
        vs_gt: FloatArray,
        cov_gt: FloatArray,
        dt: float,
        t_contact: float,
        duration: float,
    ) -> EpisodeData:
        st = self.settings
        lab_steps = step_labels(
            fn_gt,
            vs_gt,
            st.contact_force_threshold,
            st.slip_speed_threshold,
            cov_gt,
            st.min_coverage,
        )
        idx = np.clip(np.round(ts / dt).astype(int), 0, len(fn_gt) - 1)
        on_t, on_k = find_onsets(
            lab_steps,
            fn_gt >= st.contact_force_threshold,
            dt,
            st.onset_min_stable_s,
            st.onset_min_unstable_s,
        )
        return EpisodeData(
            spec=self.spec,
            counts=counts,
            timestamp=ts,
            received=rs,
            label=lab_steps[idx].astype(np.int8),
            normal_force=fn_gt[idx].astype(np.float32),
            slip_speed=vs_gt[idx].astype(np.float32),
            coverage=cov_gt[idx].astype(np.float32),
            onset_time=on_t,
            onset_kind=on_k,
            first_contact=t_contact,
            duration=duration,
        )


def step_labels(
    normal_force: FloatArray,
    slip_speed: FloatArray,
    force_threshold: float,
    speed_threshold: float,
    coverage: FloatArray | None = None,
    min_coverage: float = 0.0,
) -> np.ndarray:
    """Ground-truth labels per physics step: 1 stable, 0 unstable after contact, -1 before
    the first contact or while the contact is off the taxels.

    Args:
        normal_force: F_n per step [N].
        slip_speed: v_s per step [m/s].
        force_threshold: F_n below it is no contact [N].
        speed_threshold: v_s at or above it is slip [m/s].
        coverage: fraction of the load at the centre of pressure that the taxels sense [-].
        min_coverage: an in-contact step with less coverage is unlabelled (-1).
    """
    contact = np.asarray(normal_force) >= force_threshold
    stable = contact & (np.asarray(slip_speed) < speed_threshold)
    touched = np.maximum.accumulate(contact) if contact.size else contact
    lab = np.where(stable, 1, np.where(touched, 0, -1))
    if coverage is not None:
        lab = np.where(contact & (np.asarray(coverage) < min_coverage), -1, lab)
    return lab.astype(np.int8)


def find_onsets(
    labels: np.ndarray, contact: np.ndarray, dt: float, min_stable: float, min_unstable: float
) -> tuple[FloatArray, np.ndarray]:
    """Onsets of instability: steps where a stable run of >= ``min_stable`` [s] is followed by
    an unstable run of >= ``min_unstable`` [s]; kind 0 (slip, still in contact) or 1 (loss)."""
    lab = np.asarray(labels)
    times: list[float] = []
    kinds: list[int] = []
    if lab.size == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int8)
    # runs of equal labels
    change = np.flatnonzero(np.diff(lab) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [lab.size]])
    for i in range(1, len(starts)):
        a, b = starts[i], ends[i]
        pa, pb = starts[i - 1], ends[i - 1]
        if (
            lab[a] == 0
            and lab[pa] == 1
            and (pb - pa) * dt >= min_stable - 1e-12
            and (b - a) * dt >= min_unstable - 1e-12
        ):
            times.append(a * dt)
            kinds.append(0 if contact[a] else 1)
    return np.array(times), np.array(kinds, dtype=np.int8)


def simulate_episode(spec: EpisodeSpec, settings: GeneratorSettings) -> EpisodeData:
    """Run one episode in MuJoCo and return its frames and ground-truth labels."""
    return _EpisodeRunner(spec, settings).run()


# -- dataset --------------------------------------------------------------------------------
@dataclass
class StabilityDataset:
    """Frames, labels and ground truth of many episodes (see the module docstring).

    Attributes:
        arrays: the arrays of the file format, by key.
        metadata: the JSON metadata (``generator``, ``episodes``, ...).
    """

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    # -- views -------------------------------------------------------------------------
    @property
    def episodes(self) -> list[dict[str, Any]]:
        """Per-episode records."""
        return list(self.metadata.get("episodes", []))

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.arrays["timestamp"].shape[0])

    def episode_ids(self) -> np.ndarray:
        """Episode ids, in file order."""
        return np.array([e["id"] for e in self.episodes], dtype=np.int64)

    def heldout_ids(self) -> set[int]:
        """Ids of the episodes whose object/friction is held out of training."""
        return {int(e["id"]) for e in self.episodes if e["heldout"]}

    def subset(self, ids: set[int] | list[int] | np.ndarray) -> StabilityDataset:
        """A dataset of the given episodes only (order kept)."""
        keep = {int(i) for i in ids}
        fm = np.isin(self.arrays["episode"], list(keep))
        om = np.isin(self.arrays["onset_episode"], list(keep))
        arrays = {}
        for k in _ARRAY_KEYS:
            a = self.arrays[k]
            arrays[k] = a[om] if k.startswith("onset_") else a[fm]
        meta = dict(self.metadata)
        meta["episodes"] = [e for e in self.episodes if int(e["id"]) in keep]
        return StabilityDataset(arrays, meta)

    def episode_slices(self) -> dict[int, slice]:
        """Frame slice of each episode (frames are contiguous per episode)."""
        ep = self.arrays["episode"]
        out: dict[int, slice] = {}
        if ep.size == 0:
            return out
        change = np.flatnonzero(np.diff(ep) != 0) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [ep.size]])
        for a, b in zip(starts, ends, strict=True):
            out[int(ep[a])] = slice(int(a), int(b))
        return out

    def episode_finger(self) -> dict[int, str]:
        """Finger of each episode."""
        return {int(e["id"]): str(e["finger"]) for e in self.episodes}

    # -- files -------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write ``<path>.npz`` and ``<path>.json`` (suffix ``.npz`` optional); return the npz."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.metadata, indent=1, sort_keys=True)
        arrays = dict(self.arrays)
        c = arrays["counts"]
        if c.size and np.all(np.abs(c) < 32767) and np.all(c == np.round(c)):
            arrays["counts"] = c.astype(np.int16)  # whole counts: exact and half the size
        arrays["metadata"] = np.array(text)
        np.savez_compressed(p, **arrays)  # type: ignore[arg-type]
        p.with_suffix(".json").write_text(text + "\n")
        return p

    @classmethod
    def load(cls, path: str | Path) -> StabilityDataset:
        """Read a dataset written by :meth:`save`.

        Raises:
            DataFileError: missing file, missing arrays, or another format.
        """
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(".npz")
        if not p.is_file():
            raise DataFileError(f"stability dataset {p} does not exist")
        try:
            with np.load(p, allow_pickle=False) as z:
                missing = [k for k in (*_ARRAY_KEYS, "metadata") if k not in z.files]
                if missing:
                    raise DataFileError(f"stability dataset {p} lacks the arrays {missing}")
                arrays = {k: z[k] for k in _ARRAY_KEYS}
                arrays["counts"] = arrays["counts"].astype(np.float32)
                meta = json.loads(str(z["metadata"]))
        except (OSError, ValueError) as exc:
            raise DataFileError(f"stability dataset {p} cannot be read: {exc}") from exc
        if meta.get("format") != DATASET_FORMAT:
            raise DataFileError(
                f"{p} is not a {DATASET_FORMAT} file (format {meta.get('format')!r})"
            )
        if int(meta.get("format_version", -1)) != DATASET_FORMAT_VERSION:
            raise DataFileError(
                f"{p} has dataset format version {meta.get('format_version')}; this qpfinger "
                f"reads version {DATASET_FORMAT_VERSION}: regenerate it"
            )
        return cls(arrays, meta)


def _episode_record(e: EpisodeData) -> dict[str, Any]:
    s = e.spec
    return {
        "id": s.id,
        "seed": s.seed,
        "finger": s.finger,
        "shape": s.shape,
        "size": list(s.size),
        "friction": s.friction,
        "noise_std": s.noise_std,
        "sensor_seed": s.sensor_seed,
        "event": s.event,
        "heldout": s.heldout,
        "first_contact": e.first_contact if math.isfinite(e.first_contact) else None,
        "duration": e.duration,
        "n_frames": int(e.timestamp.shape[0]),
    }


def assemble(episodes: list[EpisodeData], settings: GeneratorSettings) -> StabilityDataset:
    """Concatenate simulated episodes into a :class:`StabilityDataset`."""

    def cat(xs: list[np.ndarray], dtype: Any, shape: tuple[int, ...] = ()) -> np.ndarray:
        return np.concatenate(xs).astype(dtype) if xs else np.zeros((0, *shape), dtype=dtype)

    arrays = {
        "counts": cat([e.counts for e in episodes], np.float32, (30, 3)),
        "timestamp": cat([e.timestamp for e in episodes], np.float64),
        "received": cat([e.received for e in episodes], np.float64),
        "episode": cat([np.full(e.timestamp.shape[0], e.spec.id) for e in episodes], np.int32),
        "label": cat([e.label for e in episodes], np.int8),
        "normal_force": cat([e.normal_force for e in episodes], np.float32),
        "slip_speed": cat([e.slip_speed for e in episodes], np.float32),
        "coverage": cat([e.coverage for e in episodes], np.float32),
        "onset_episode": cat(
            [np.full(e.onset_time.shape[0], e.spec.id) for e in episodes], np.int32
        ),
        "onset_time": cat([e.onset_time for e in episodes], np.float64),
        "onset_kind": cat([e.onset_kind for e in episodes], np.int8),
    }
    meta = {
        "format": DATASET_FORMAT,
        "format_version": DATASET_FORMAT_VERSION,
        "qpfinger_version": package_version("qpfinger"),
        "generator": settings.to_json(),
        "episodes": [_episode_record(e) for e in episodes],
    }
    return StabilityDataset(arrays, meta)


def _run_one(settings: GeneratorSettings, episode_id: int, seed: int) -> EpisodeData:
    return simulate_episode(draw_episode(settings, episode_id, seed), settings)


def generate_dataset(
    settings: GeneratorSettings | None = None, n_jobs: int = 1, first_id: int = 0
) -> StabilityDataset:
    """Simulate ``settings.n_episodes`` episodes (in parallel with joblib) into a dataset.

    Args:
        settings: what to generate (default :class:`GeneratorSettings`).
        n_jobs: joblib workers (-1: all cores).
        first_id: id of the first episode.

    The result is the same for any ``n_jobs``: each episode depends only on its seed.
    """
    cfg = settings or GeneratorSettings()
    seeds = episode_seeds(cfg)
    ids = range(first_id, first_id + cfg.n_episodes)
    if n_jobs == 1:
        eps = [_run_one(cfg, i, s) for i, s in zip(ids, seeds, strict=True)]
    else:
        from joblib import Parallel, delayed

        eps = Parallel(n_jobs=n_jobs)(
            delayed(_run_one)(cfg, i, s) for i, s in zip(ids, seeds, strict=True)
        )
    return assemble(list(eps), cfg)


def with_overrides(settings: GeneratorSettings, **kwargs: Any) -> GeneratorSettings:
    """A copy of ``settings`` with some fields replaced (validated)."""
    return replace(settings, **kwargs)


def merge(sets: list[StabilityDataset]) -> StabilityDataset:
    """Concatenate datasets (episode ids must be distinct; the first one's generator settings
    are kept, all of them listed under ``merged_generators``).

    Raises:
        ConfigError: two datasets share an episode id.
    """
    if not sets:
        raise ConfigError("nothing to merge")
    seen: set[int] = set()
    for s in sets:
        ids = set(s.episode_ids().tolist())
        if seen & ids:
            raise ConfigError(
                f"datasets share episode ids {sorted(seen & ids)[:5]}...: generate them with "
                "distinct --first-id"
            )
        seen |= ids
    arrays = {k: np.concatenate([s.arrays[k] for s in sets]) for k in _ARRAY_KEYS}
    meta = dict(sets[0].metadata)
    meta["episodes"] = [e for s in sets for e in s.episodes]
    meta["merged_generators"] = [s.metadata.get("generator", {}) for s in sets]
    return StabilityDataset(arrays, meta)
