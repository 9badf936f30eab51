"""Grasp scenarios: several fingers hold a free object in the air, each contact with its own
force-direction target, validated on load as strictly as the single-finger schema.

A grasp suite is a TOML file with ``kind = "grasp"``, an optional ``[defaults]`` table and
``[[scenario]]`` tables::

    kind = "grasp"
    [[scenario]]
    name = "pinch_thumb_index_box"
    fingers = ["thumb", "index"]
    object = { shape = "box", size = [0.015, 0.02, 0.02], mass = 0.05, friction = 0.8 }
    [scenario.contacts.thumb]
    target = { frame = "normal", angle = 0.1, axis = "tip_y" }
    [scenario.contacts.index]
    target = { frame = "normal", angle = -0.1, axis = "tip_y" }

Geometry: the object is held in the air, its centre at ``object.position`` (default: where
the grasp's fingertips meet at their pre-shape); each finger's pre-grasp configuration puts
its fingertip point ``contacts.<finger>.location`` on the object's surface, the fingertip's
outward normal against the surface's (the simulation solves it and refuses a pre-grasp that
does not touch). The fields are documented in ``docs/scenarios.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from qpfinger.exceptions import ConfigError
from qpfinger.scenario.schema import (
    SIZE_COUNT,
    SIZE_DOC,
    ContactLocation,
    ControlConfig,
    FaultsConfig,
    MismatchConfig,
    SensorConfig,
    TargetConfig,
    _calibration_alias,
    _merge,
    _Strict,
    scenario_by_name,
)

Finger = Literal["index", "middle", "ring", "thumb"]
GRASP_FINGERS: tuple[str, ...] = ("index", "middle", "ring", "thumb")


class GraspObjectConfig(_Strict):
    """The held object: a free body. ``size`` follows MuJoCo (see
    :class:`~qpfinger.scenario.ObjectConfig`). ``mass_estimate`` / ``inertia_estimate`` are
    what the controller is told (default: the true mass, and the inertia of the shape)."""

    shape: Literal["box", "cylinder", "sphere", "capsule"] = "box"
    size: tuple[float, ...] = (0.015, 0.02, 0.02)
    friction: float = Field(0.8, gt=0.0, le=2.0)
    mass: float = Field(0.05, gt=0.0, le=2.0)  # [kg]
    position: tuple[float, float, float] | None = None  # [m] centre in {W}; None: automatic
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [rad] orientation in {W}
    squeeze: float = Field(0.0005, ge=0.0, le=0.003)  # [m] fingertip depth into the surface
    mass_estimate: float | None = Field(None, gt=0.0, le=2.0)  # [kg]
    inertia_estimate: tuple[float, float, float] | None = None  # [kg m^2] principal, in {O}

    @field_validator("size")
    @classmethod
    def _positive(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v or any(not (0.0 < x <= 0.2) for x in v):
            raise ValueError("sizes must be in (0, 0.2] m")
        return v

    @field_validator("inertia_estimate")
    @classmethod
    def _inertia(cls, v: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        if v is None:
            return v
        a, b, c = v
        if min(v) <= 0.0 or a + b < c or a + c < b or b + c < a:
            raise ValueError(
                "principal moments must be > 0 and satisfy the triangle inequality "
                "(I1 + I2 >= I3, ...)"
            )
        return v

    @model_validator(mode="after")
    def _size_fits_shape(self) -> GraspObjectConfig:
        count = SIZE_COUNT[self.shape]
        if len(self.size) != count:
            raise ValueError(
                f"a {self.shape} takes {count} size numbers ({SIZE_DOC[self.shape]}), "
                f"got {len(self.size)}"
            )
        return self

    @property
    def estimated_mass(self) -> float:
        """The mass the controller is told [kg]."""
        return self.mass if self.mass_estimate is None else self.mass_estimate


class GraspContactConfig(_Strict):
    """One finger's contact: where its fingertip touches, and its force targets.

    ``target`` is the single-finger schema's :class:`~qpfinger.scenario.TargetConfig`:
    frame ``normal`` (the target at ``angle`` from the contact normal), ``relative`` (from the
    first stable measured direction) or ``world``; ``target.normal_force`` is the contact's
    share of the grasp's internal-force magnitude [N].
    """

    location: ContactLocation | tuple[float, float, float] = "pad_centre"
    target: TargetConfig
    q_pregrasp: tuple[float, float, float, float] | None = None  # [rad] explicit pre-grasp


class GraspFaultsConfig(FaultsConfig):
    """The single-finger faults, and which fingertip the sensor faults hit (default: the
    first finger of the grasp). A ``bump_force`` pushes the held object."""

    finger: Finger | None = None


class GraspScenario(_Strict):
    """One grasp episode: fingers, object, per-contact targets, sensor, rates, faults, seed."""

    name: str = Field(min_length=1, max_length=80)
    fingers: tuple[Finger, ...]
    duration: float = Field(3.0, gt=0.1, le=60.0)  # [s]
    seed: int = Field(0, ge=0)
    description: str = ""
    object: GraspObjectConfig = GraspObjectConfig()
    contacts: dict[str, GraspContactConfig]
    sensor: SensorConfig = SensorConfig()
    mismatch: MismatchConfig = MismatchConfig()
    control: ControlConfig = ControlConfig()
    faults: GraspFaultsConfig = GraspFaultsConfig()

    @model_validator(mode="after")
    def _fingers_and_contacts(self) -> GraspScenario:
        fingers = list(self.fingers)
        dup = sorted({f for f in fingers if fingers.count(f) > 1})
        if dup:
            raise ValueError(f"fingers {dup} are named twice; each finger makes one contact")
        if not 1 <= len(fingers) <= 4:
            raise ValueError(f"a grasp takes 1 to 4 fingers, got {len(fingers)}")
        missing = [f for f in fingers if f not in self.contacts]
        if missing:
            raise ValueError(
                f"finger(s) {missing} have no target: give [scenario.contacts.<finger>] with a "
                "target for every finger of the grasp"
            )
        extra = sorted(set(self.contacts) - set(fingers))
        if extra:
            raise ValueError(
                f"contacts {extra} are not fingers of the grasp; fingers: {', '.join(fingers)}"
            )
        if self.faults.finger is not None and self.faults.finger not in fingers:
            raise ValueError(
                f"faults.finger {self.faults.finger!r} is not a finger of the grasp; fingers: "
                f"{', '.join(fingers)}"
            )
        return self

    @property
    def friction_estimate(self) -> float:
        """The friction coefficient the controller is told [-]."""
        fe = self.control.friction_estimate
        return self.object.friction if fe is None else fe

    @property
    def fault_finger(self) -> str:
        """The fingertip whose sensor the sensor faults hit."""
        return self.faults.finger or self.fingers[0]


class GraspSuite(_Strict):
    """A named list of grasp scenarios, with the file it came from."""

    name: str
    path: str = ""
    scenarios: tuple[GraspScenario, ...]

    def get(self, name: str) -> GraspScenario:
        """The scenario called ``name``; an unknown name lists the valid ones."""
        return scenario_by_name(self.scenarios, name)


_SECTIONS: dict[str, type[BaseModel]] = {
    "object": GraspObjectConfig,
    "target": TargetConfig,
    "sensor": SensorConfig,
    "mismatch": MismatchConfig,
    "control": ControlConfig,
    "faults": GraspFaultsConfig,
}


def _explain(exc: ValidationError, where: str) -> ConfigError:
    lines = []
    for err in exc.errors():
        loc = [str(x) for x in err["loc"]]
        key = ".".join(loc)
        if err["type"] == "extra_forbidden":
            parent = loc[-2] if len(loc) >= 2 else ""
            model: type[BaseModel] = _SECTIONS.get(parent, GraspScenario)
            if len(loc) >= 3 and loc[-3] == "contacts":
                model = GraspContactConfig
            lines.append(f"unknown key {key!r}; valid keys here: {', '.join(model.model_fields)}")
        elif err["type"] == "missing":
            lines.append(f"missing key {key!r}")
        else:
            msg = str(err["msg"]).removeprefix("Value error, ")
            lines.append(f"{key}: {msg}" if key else msg)
    return ConfigError(f"{where}: " + "; ".join(lines))


def _sensor_alias(table: Any) -> Any:
    if isinstance(table, dict) and isinstance(table.get("sensor"), dict):
        return {**table, "sensor": _calibration_alias(table["sensor"])}
    return table


def is_grasp_suite(data: dict[str, Any]) -> bool:
    """True when a suite's TOML table says ``kind = "grasp"``."""
    return data.get("kind") == "grasp"


def parse_grasp_suite(data: dict[str, Any], name: str = "grasp", path: str = "") -> GraspSuite:
    """Validate a grasp suite from a TOML-like dict (``kind = "grasp"``, ``[defaults]``,
    ``[[scenario]]``).

    Raises:
        ConfigError: unknown keys, out-of-range values, a finger named twice, a finger
            without a target (the message names the scenario and the key).
    """
    where = path or name
    unknown = set(data) - {"kind", "name", "description", "defaults", "scenario"}
    if unknown:
        raise ConfigError(
            f"{where}: unknown top-level keys {sorted(unknown)}; valid: kind, name, "
            "description, defaults, scenario"
        )
    if not is_grasp_suite(data):
        raise ConfigError(f'{where}: a grasp suite says kind = "grasp"')
    raw = data.get("scenario")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{where}: a suite needs at least one [[scenario]] table")
    try:
        defaults = _sensor_alias(data.get("defaults", {}))
    except ValueError as exc:
        raise ConfigError(f"{where}, defaults: sensor: {exc}") from None
    scenarios = []
    for i, s in enumerate(raw):
        label = s.get("name", f"#{i + 1}") if isinstance(s, dict) else f"#{i + 1}"
        try:
            merged = _merge(defaults, _sensor_alias(s))
        except ValueError as exc:
            raise ConfigError(f"{where}, scenario {label}: sensor: {exc}") from None
        try:
            scenarios.append(GraspScenario.model_validate(merged))
        except ValidationError as exc:
            raise _explain(exc, f"{where}, scenario {label}") from None
    names = [s.name for s in scenarios]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{where}: duplicate scenario names {dup}")
    return GraspSuite(name=str(data.get("name", name)), path=path, scenarios=tuple(scenarios))


def load_grasp_suite(path: str | Path) -> GraspSuite:
    """Load and validate a grasp suite TOML file (a path, or a name inside ``sim/suites/``).

    Raises:
        DataFileError: the file does not exist. ConfigError: see :func:`parse_grasp_suite`.
    """
    from qpfinger.resources import read_toml, resolve_user_path

    p = resolve_user_path(path, "sim", "suites")
    return parse_grasp_suite(read_toml(p, "suite"), name=p.stem, path=str(p))
