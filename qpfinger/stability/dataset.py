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

Phases: approach (f_n = 0.2-0.4 N) until first contact; a stable hold at 0.2-3 N
(``hold_force_range``: the normal forces a scenario may ask for) with one or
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
* stable (label 1): in contact and v_s < ``slip_speed_threshold`` (1 mm/s). Inside the
  friction cone the contact sticks (MuJoCo's no-slip solver; without it the soft contact
  creeps at about 0.2 mm/s, up to 0.9 mm/s at the cone's edge, which the threshold sat
  above);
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
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError
from qpfinger.resources import output_file, package_version, write_atomic
from qpfinger.types import FINGERS, FloatArray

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
        hold_force_range: normal force at the hold's key points, uniform [N]. 0.2-3 N: the
            whole range of the scenario schema's ``target.normal_force``.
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
    hold_force_range: tuple[float, float] = (0.2, 3.0)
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
        f_lo, f_hi = self.hold_force_range
        if not (0.0 < f_lo <= f_hi <= 5.0):
            raise ConfigError(
                f"hold_force_range must satisfy 0 < lo <= hi <= 5 N, got {self.hold_force_range}"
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
    keys_fn = tuple(float(x) for x in rng.uniform(*settings.hold_force_range, n_keys))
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
        """Write ``<path>.npz`` and ``<path>.json`` (suffix ``.npz`` optional) atomically, with
        the usual file mode; return the npz.

        Raises:
            OutputPathError: a path is a folder or cannot be written.
        """
        p, meta_path = self.check_output(path)
        text = json.dumps(self.metadata, indent=1, sort_keys=True)
        arrays = dict(self.arrays)
        c = arrays["counts"]
        if c.size and np.all(np.abs(c) < 32767) and np.all(c == np.round(c)):
            arrays["counts"] = c.astype(np.int16)  # whole counts: exact and half the size
        arrays["metadata"] = np.array(text)
        write_atomic(p, lambda tmp: np.savez_compressed(tmp, **arrays))  # type: ignore[arg-type]
        write_atomic(meta_path, text + "\n")
        return p

    @staticmethod
    def check_output(path: str | Path, what: str = "dataset file") -> tuple[Path, Path]:
        """The two files :meth:`save` writes for ``path`` (``.npz`` and ``.json``), each checked
        to be writable, so that a bad path fails before a dataset is generated.

        Raises:
            OutputPathError: a path is a folder, a parent is a file, or it cannot be written.
        """
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(".npz")
        return output_file(p, what), output_file(p.with_suffix(".json"), what)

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
