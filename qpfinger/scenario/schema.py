"""Scenarios: what one episode is, as TOML, validated on load.

A suite is one TOML file holding many scenarios (``[[scenario]]`` tables) and optional
suite-wide defaults (``[defaults]``, merged under every scenario). Every table rejects unknown
keys and out-of-range values with a :class:`~qpfinger.exceptions.ConfigError` naming the key
and listing the valid ones. The fields are documented in ``docs/scenarios.md``.

Geometry of a scenario: the object is placed so that, at the finger configuration
``approach.q_contact``, the chosen point of the fingertip (``approach.contact_location``)
touches the object's surface, the object's outward normal there facing the fingertip's
outward normal. The finger starts ``approach.open`` rad more open on its flexion joints and
its PD target lies ``approach.press`` rad beyond contact, so the approach closes the finger
onto the object as in the paper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, Protocol, TypeVar

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from qpfinger.exceptions import ConfigError

ContactLocation = Literal["pad_centre", "near_tip", "side"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ObjectConfig(_Strict):
    """The object. ``size`` follows MuJoCo: box half-sizes (x, y, z), cylinder/capsule
    (radius, half-length), sphere (radius,) [m]. For a box the face touched is the one normal
    to its local z; a cylinder's or capsule's axis lies along the fingertip's lateral axis."""

    shape: Literal["box", "cylinder", "sphere", "capsule"] = "box"
    size: tuple[float, ...] = (0.02, 0.02, 0.01)
    friction: float = Field(0.8, gt=0.0, le=2.0)
    fixed: bool = True
    mass: float = Field(0.1, gt=0.0, le=10.0)
    gap: float = Field(0.0, ge=-0.002, le=0.02)  # [m] surface gap at q_contact (< 0: penetration)

    @field_validator("size")
    @classmethod
    def _positive(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v or any((not math.isfinite(x)) or x <= 0 or x > 0.5 for x in v):
            raise ValueError("sizes must be in (0, 0.5] m")
        return v

    @model_validator(mode="after")
    def _size_fits_shape(self) -> ObjectConfig:
        count = SIZE_COUNT[self.shape]
        if len(self.size) != count:
            raise ValueError(
                f"a {self.shape} takes {count} size numbers ({SIZE_DOC[self.shape]}), "
                f"got {len(self.size)}"
            )
        return self


SIZE_COUNT = {"box": 3, "cylinder": 2, "sphere": 1, "capsule": 2}
"""How many size numbers each object shape takes (MuJoCo's geom sizes)."""
SIZE_DOC = {
    "box": "half-sizes x, y, z",
    "cylinder": "radius, half-length",
    "sphere": "radius",
    "capsule": "radius, half-length",
}


class ApproachConfig(_Strict):
    """How the finger reaches the object."""

    q_contact: tuple[float, float, float, float]  # [rad] finger joints at first touch
    contact_location: ContactLocation | tuple[float, float, float] = "pad_centre"
    open: float = Field(0.25, ge=0.0, le=1.0)  # [rad] start this much more open (flexion)
    press: float = Field(0.15, ge=0.0, le=1.0)  # [rad] PD target this much beyond contact
    q_start: tuple[float, float, float, float] | None = None  # [rad] explicit start
    q_target: tuple[float, float, float, float] | None = None  # [rad] explicit PD target


class TargetConfig(_Strict):
    """The desired force direction f_d.

    ``frame = "relative"``: f_d is the first stable MEASURED direction rotated by ``angle``
    about ``axis`` (``tip_x``, ``tip_y``, ``tip_z``: axes of {E} at that moment; or a vector
    in {W}), made perpendicular to that direction. ``frame = "normal"``: the same rotation of
    the first stable ESTIMATED contact normal (so ``angle`` is the target's angle from the
    normal, which decides whether it lies in the friction cone). ``frame = "world"``:
    f_d = ``direction``.
    """

    frame: Literal["relative", "normal", "world"] = "relative"
    angle: float = Field(0.3, ge=-math.pi / 2, le=math.pi / 2)  # [rad], sign: about +axis
    axis: Literal["tip_x", "tip_y", "tip_z"] | tuple[float, float, float] = "tip_y"
    direction: tuple[float, float, float] | None = None  # {W}, for frame = "world"
    normal_force: float = Field(0.5, gt=0.0, le=3.0)  # [N] desired normal force


CALIBRATION_MODES: tuple[str, ...] = ("none", "ideal", "reference", "in_situ")
"""The named values of ``[sensor] calibration`` (any other value is a calibration file)."""


class SensorConfig(_Strict):
    """The simulated Xela fingertip and how its counts are read.

    ``calibration``: ``"none"`` (raw counts, the paper's pseudo-force), ``"ideal"`` (an ideal
    sensor: unit isotropic gains, linear, Newtons; the oracle), ``"reference"`` or
    ``"in_situ"`` (the uncalibrated sensor read through a calibration fitted once for it, on
    the calibration rig with a reference force/torque sensor or from the hand's own torques,
    and cached), or the path of a calibration file (``qpfinger calibrate fit``). The old key
    ``calibrated = true | false`` is still accepted for ``"ideal"`` | ``"none"``.
    """

    rate_hz: float = Field(150.0, gt=0.0, le=1000.0)
    latency_s: float = Field(0.005, ge=0.0, le=0.2)
    noise_scale: float = Field(1.0, ge=0.0, le=20.0)  # x the default noise
    calibration: str = "none"

    @model_validator(mode="before")
    @classmethod
    def _calibrated_alias(cls, data: Any) -> Any:
        return _calibration_alias(data)

    @field_validator("calibration")
    @classmethod
    def _known_mode_or_file(cls, v: str) -> str:
        if v in CALIBRATION_MODES:
            return v
        if not v.strip():
            raise ValueError(f"calibration must be one of {', '.join(CALIBRATION_MODES)} or a file")
        if not Path(v).expanduser().is_file():
            raise ValueError(
                f"calibration {v!r} is neither one of {', '.join(CALIBRATION_MODES)} nor an "
                "existing calibration file"
            )
        return v

    @property
    def calibrated(self) -> bool:
        """True for the ideal sensor (``calibration = "ideal"``): the meaning of the old
        ``calibrated`` key (the simulated sensor has unit gains)."""
        return self.calibration == "ideal"

    @property
    def in_newtons(self) -> bool:
        """Whether the estimator reads Newtons (any calibration but ``"none"``)."""
        return self.calibration != "none"


def _calibration_alias(data: Any) -> Any:
    """A ``[sensor]`` table with the old key ``calibrated`` rewritten as ``calibration``
    (true: "ideal", false: "none"); both keys in one table must agree."""
    if not isinstance(data, dict) or "calibrated" not in data:
        return data
    out = dict(data)
    old = out.pop("calibrated")
    if not isinstance(old, bool):
        raise ValueError(f"calibrated must be true or false, got {old!r}")
    mode = "ideal" if old else "none"
    if "calibration" in out and out["calibration"] != mode:
        raise ValueError(
            f"calibrated = {str(old).lower()} (the old key, meaning calibration = {mode!r}) "
            f"contradicts calibration = {out['calibration']!r}: give calibration only"
        )
    out["calibration"] = mode
    return out


class MismatchConfig(_Strict):
    """Differences of the simulated hand from the controller's model."""

    link_mass_scale: float = Field(1.0, gt=0.2, le=5.0)
    joint_friction: float = Field(0.0, ge=0.0, le=0.1)  # [N m]
    torque_offset: float = Field(0.0, ge=-0.1, le=0.1)  # [N m], every joint


class ControlConfig(_Strict):
    """Rates and what the controller is told."""

    physics_hz: float = Field(1000.0, ge=200.0, le=10000.0)
    control_hz: float = Field(1000.0 / 3.0, gt=0.0, le=2000.0)
    friction_estimate: float | None = Field(None, gt=0.0, le=2.0)  # default: object's


class FaultsConfig(_Strict):
    """Faults injected during the episode (times in s from the start; 0 = off)."""

    nan_frames_at: float = Field(0.0, ge=0.0)
    nan_frames_duration: float = Field(0.0, ge=0.0)
    drop_frames_at: float = Field(0.0, ge=0.0)
    drop_frames_duration: float = Field(0.0, ge=0.0)
    freeze_sensor_at: float = Field(0.0, ge=0.0)
    freeze_sensor_duration: float = Field(0.0, ge=0.0)
    saturate_at: float = Field(0.0, ge=0.0)
    saturate_duration: float = Field(0.0, ge=0.0)
    extra_latency_s: float = Field(0.0, ge=0.0, le=0.2)
    noise_multiplier: float = Field(1.0, ge=1.0, le=50.0)
    friction_drop_at: float = Field(0.0, ge=0.0)
    friction_drop_to: float = Field(0.3, gt=0.0, le=2.0)
    bump_at: float = Field(0.0, ge=0.0)
    bump_force: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [N] on a free object
    bump_duration: float = Field(0.02, ge=0.0, le=1.0)
    solver_fail_at: float = Field(0.0, ge=0.0)
    solver_fail_duration: float = Field(0.0, ge=0.0)


class Scenario(_Strict):
    """One episode: finger, object, approach, target, sensor, mismatch, rates, faults, seed."""

    name: str = Field(min_length=1, max_length=80)
    finger: Literal["index", "middle", "ring", "thumb"]
    duration: float = Field(4.0, gt=0.1, le=60.0)  # [s]
    seed: int = Field(0, ge=0)
    description: str = ""
    object: ObjectConfig = ObjectConfig()
    approach: ApproachConfig
    target: TargetConfig = TargetConfig()
    sensor: SensorConfig = SensorConfig()
    mismatch: MismatchConfig = MismatchConfig()
    control: ControlConfig = ControlConfig()
    faults: FaultsConfig = FaultsConfig()

    @property
    def friction_estimate(self) -> float:
        """The friction coefficient the controller is told [-]."""
        fe = self.control.friction_estimate
        return self.object.friction if fe is None else fe


class _Named(Protocol):
    @property
    def name(self) -> str: ...


_NamedT = TypeVar("_NamedT", bound=_Named)


def scenario_by_name(scenarios: Sequence[_NamedT], name: str) -> _NamedT:
    """The scenario of a suite called ``name`` (one-finger or grasp alike).

    Raises:
        UnknownNameError: no scenario has that name (the message lists the valid ones).
    """
    for s in scenarios:
        if s.name == name:
            return s
    from qpfinger.exceptions import UnknownNameError

    raise UnknownNameError("scenario", name, [s.name for s in scenarios])


class Suite(_Strict):
    """A named list of scenarios, with the file it came from."""

    name: str
    path: str = ""
    scenarios: tuple[Scenario, ...]

    def get(self, name: str) -> Scenario:
        """The scenario called ``name``; an unknown name lists the valid ones."""
        return scenario_by_name(self.scenarios, name)


_SECTION_MODELS: dict[str, type[BaseModel]] = {
    "object": ObjectConfig,
    "approach": ApproachConfig,
    "target": TargetConfig,
    "sensor": SensorConfig,
    "mismatch": MismatchConfig,
    "control": ControlConfig,
    "faults": FaultsConfig,
}


def _explain(exc: ValidationError, where: str) -> ConfigError:
    lines = []
    for err in exc.errors():
        loc = [str(x) for x in err["loc"]]
        key = ".".join(loc)
        if err["type"] == "extra_forbidden":
            parent = loc[-2] if len(loc) >= 2 else ""
            model = _SECTION_MODELS.get(parent, Scenario)
            valid = ", ".join(model.model_fields)
            lines.append(f"unknown key {key!r}; valid keys here: {valid}")
        elif err["type"] == "missing":
            lines.append(f"missing key {key!r}")
        elif err["type"] in _BOUND_WORDS and "ctx" in err:
            (bound,) = err["ctx"].values()
            unit = field_unit(loc[-1])
            got = f"{err.get('input')!r}{' ' + unit if unit else ''}"
            lines.append(
                f"{key} must be {_BOUND_WORDS[err['type']]} {_number(bound, unit)} (got {got})"
            )
        else:
            lines.append(f"{key}: {err['msg']} (got {err.get('input')!r})")
    return ConfigError(f"{where}: " + "; ".join(lines))


_BOUND_WORDS = {
    "less_than_equal": "<=",
    "less_than": "<",
    "greater_than_equal": ">=",
    "greater_than": ">",
}
_UNITS = {
    "angle": "rad",
    "open": "rad",
    "press": "rad",
    "normal_force": "N",
    "gap": "m",
    "mass": "kg",
    "duration": "s",
    "latency_s": "s",
    "extra_latency_s": "s",
    "rate_hz": "Hz",
    "physics_hz": "Hz",
    "control_hz": "Hz",
    "joint_friction": "N m",
    "torque_offset": "N m",
}
"""Units of the scenario fields (range errors and figures name them; the others are counts or
ratios, or times whose name ends in ``_at``/``_duration``, in s)."""


def field_unit(name: str) -> str:
    """The unit of a scenario field (``"rad"`` for ``target.angle``; dotted or last part),
    ``""`` for counts, ratios and fields without one."""
    name = name.rsplit(".", 1)[-1]
    if name in _UNITS:
        return _UNITS[name]
    return "s" if name.endswith(("_at", "_duration")) else ""


def _number(v: object, unit: str = "") -> str:
    """A bound as a person reads it, with its unit: pi/2 as ``1.5708 rad (pi/2)``, not
    ``1.5707963267948966``."""
    text = f"{v:.6g}" if isinstance(v, float) else str(v)
    text += f" {unit}" if unit else ""
    if isinstance(v, float):
        for k, name in ((1.0, "pi"), (0.5, "pi/2"), (0.25, "pi/4")):
            if abs(abs(v) - k * math.pi) < 1e-12:
                return f"{text} ({'-' if v < 0 else ''}{name})"
    return text


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _sensor_alias(table: Any, where: str) -> Any:
    """``table`` with its ``sensor`` sub-table's old ``calibrated`` key rewritten."""
    if not (isinstance(table, dict) and isinstance(table.get("sensor"), dict)):
        return table
    try:
        return {**table, "sensor": _calibration_alias(table["sensor"])}
    except ValueError as exc:
        raise ConfigError(f"{where}: sensor: {exc}") from None


def parse_suite(data: dict[str, Any], name: str = "suite", path: str = "") -> Suite:
    """Validate a suite from a TOML-like dict (``[defaults]`` + ``[[scenario]]``)."""
    unknown = set(data) - {"kind", "name", "description", "defaults", "scenario"}
    if unknown:
        raise ConfigError(
            f"{path or name}: unknown top-level keys {sorted(unknown)}; valid: kind, name, "
            "description, defaults, scenario"
        )
    kind = data.get("kind", "finger")
    if kind != "finger":
        hint = " (a grasp suite: qpfinger.scenario.load_grasp_suite)" if kind == "grasp" else ""
        raise ConfigError(f'{path or name}: kind must be "finger" here, got {kind!r}{hint}')
    raw = data.get("scenario")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{path or name}: a suite needs at least one [[scenario]] table")
    defaults = _sensor_alias(data.get("defaults", {}), f"{path or name}, defaults")
    scenarios = []
    for i, s in enumerate(raw):
        label = s.get("name", f"#{i + 1}") if isinstance(s, dict) else f"#{i + 1}"
        # the old sensor key per table, before merging: a scenario's calibration overrides
        # a default's calibrated and the other way round
        s = _sensor_alias(s, f"{path or name}, scenario {label}")
        merged = _merge(defaults, s)
        try:
            scenarios.append(Scenario.model_validate(merged))
        except ValidationError as exc:
            raise _explain(exc, f"{path or name}, scenario {label}") from None
    names = [s.name for s in scenarios]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{path or name}: duplicate scenario names {dup}")
    return Suite(name=str(data.get("name", name)), path=path, scenarios=tuple(scenarios))


def load_suite(path: str | Path) -> Suite:
    """Load and validate a suite TOML file (a path, or a name inside ``sim/suites/``).

    Raises:
        DataFileError: the file does not exist.
        ConfigError: malformed TOML, unknown keys, out-of-range values.
    """
    from qpfinger.resources import read_toml, resolve_user_path

    p = resolve_user_path(path, "sim", "suites")
    return parse_suite(read_toml(p, "suite"), name=p.stem, path=str(p))


def default_suite_path() -> Path:
    """``sim/suites/default.toml``."""
    from qpfinger.resources import data_path

    return data_path("sim", "suites", "default.toml")


def contact_point_on_tip(
    location: ContactLocation | tuple[float, float, float],
    radius: float,
    half_length: float,
    centre_z: float,
) -> tuple[np.ndarray, np.ndarray]:
    """A point of the fingertip capsule in {E} and its outward normal.

    ``pad_centre``: middle of the palmar face (+x); ``near_tip``: on the dome, 45 degrees from
    the axis toward the palm; ``side``: on the cylinder, 45 degrees around the axis from the
    palmar line. A vector is projected onto the capsule surface.
    """
    top = np.array([0.0, 0.0, centre_z + half_length])
    if isinstance(location, str):
        if location == "pad_centre":
            n = np.array([1.0, 0.0, 0.0])
            return np.array([radius, 0.0, centre_z]), n
        if location == "near_tip":
            a = math.radians(45.0)
            n = np.array([math.sin(a), 0.0, math.cos(a)])
            return top + radius * n, n
        if location == "side":
            a = math.radians(45.0)
            n = np.array([math.cos(a), math.sin(a), 0.0])
            return np.array([0.0, 0.0, centre_z]) + radius * n, n
        raise ConfigError(
            f"unknown contact_location {location!r}; valid: pad_centre, near_tip, side"
        )
    p = np.asarray(location, dtype=float)
    z = float(np.clip(p[2], centre_z - half_length, centre_z + half_length))
    axis_pt = np.array([0.0, 0.0, z])
    d = p - axis_pt
    if np.linalg.norm(d) < 1e-9:
        raise ConfigError("contact_location vector lies on the capsule axis: give a surface point")
    n = d / np.linalg.norm(d)
    return axis_pt + radius * n, n
