"""Sweep specs: a base scenario plus axes, expanded into validated scenarios (pure data).

A sweep spec is a TOML file (``sim/sweeps/*.toml``, fields in ``docs/sweeps.md``)::

    name = "angle_friction"
    n = 200            # random samples (needed when an axis is random)
    seed = 0           # seeds the random samples

    [base]             # an inline scenario (every Scenario field but name) ...
    suite = "default"  # ... or a suite's scenario, with inline fields over it
    scenario = "index_flat_pad"

    [axes]
    "target.angle" = [0.1, 0.2, 0.3]                  # a grid
    "object.friction" = { uniform = [0.3, 1.2] }      # random samples
    finger = { choice = ["index", "thumb"] }

An axis is any scenario field by its dotted path, or a derived field (:data:`DERIVED_AXES`).
Its values are a GRID (a list, or ``{ linspace = [lo, hi, count] }``) or RANDOM
(``{ uniform = [lo, hi] }``, ``{ loguniform = [lo, hi] }``, ``{ randint = [lo, hi] }``
inclusive, ``{ choice = [...] }``). A PAIRED axis sets several fields together: its name is
a free label and its values are tables of fields (``contact = [{ finger = "thumb",
"approach.q_contact" = [1.0, 0.3, 0.4, 0.4] }, ...]``, or ``{ choice = [tables] }``).

Expansion: the grid points are the Cartesian product of the grid axes (in the order of the
file, the last fastest); every grid point gets the SAME ``n`` random draws (common random
numbers: grid points differ only in their grid values), so the sweep has
``grid points x n`` scenarios. Each random axis draws from its own generator, seeded by the
spec's seed and the axis name: adding an axis leaves the other axes' draws unchanged.

Coupled fields follow the axes that decide them (unless an axis of their own sets them):

* ``object.size`` follows ``object.shape``: the shape's nominal size (:data:`NOMINAL_SIZE`);
  ``object.size_scale`` then scales every size number;
* ``approach`` (``q_contact``, ``q_start``, ``q_target``) follows ``finger`` and
  ``approach.contact_location``: the configuration that touches that spot
  (:data:`APPROACH_PRESETS`, those of the default suite);
* ``control.friction_estimate`` follows ``control.friction_estimate_scale``: the scale
  times the object's (swept) friction.

Two axes set no scenario field:

* ``base.scenario`` (a grid of scenario names of the base's suite, with ``[base] suite = ...``
  and no ``scenario``): every other axis runs over each of these scenarios, each with its own
  fields (``suite = "default"`` and all its names: the whole suite);
* ``recipe.<dotted path>`` (a grid): a value of the RECIPES, not of the scenario
  (``"recipe.gains.default.k_theta" = [0.005, 0.01]``): each formulation runs once per
  combination of the recipe axes, as a variant named ``<formulation>@<key>=<value>,...``
  (:meth:`SweepSpec.recipe_variants`); its family's validator checks the values.

A spec may name its formulations (``formulations = ["paper_proportional"]``): the ones it runs
when the command line gives none.

A GRASP sweep (``kind = "grasp"``) expands into
:class:`~qpfinger.scenario.GraspScenario` s: its base is an inline grasp scenario or one of a
grasp suite's (``[base] suite = "grasp"``); its axes are the grasp fields, each contact's by
``contacts.<finger>.<field>`` (``"contacts.thumb.target.angle"``); a ``fingers`` axis (a
choice of finger sets) keeps the base's contacts of its fingers only (the base gives every
finger the axis can name a contact), and ``object.shape`` gives the grasp's nominal sizes
(:data:`GRASP_NOMINAL_SIZE`). The one-finger couplings (``approach``) do not apply.

Validation is as strict as a suite's: an unknown axis lists the valid ones; every grid value,
every choice and both ends of a range are checked against the scenario schema before anything
is drawn; an empty grid is an error; and every expanded scenario is validated by the
:class:`~qpfinger.scenario.Scenario` model.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from qpfinger.exceptions import ConfigError
from qpfinger.scenario.grasp import GRASP_FINGERS, GraspContactConfig, GraspScenario
from qpfinger.scenario.grasp import _explain as _explain_grasp
from qpfinger.scenario.schema import Scenario, TargetConfig, _explain, _merge

NOMINAL_SIZE: dict[str, tuple[float, ...]] = {
    "box": (0.02, 0.02, 0.01),
    "cylinder": (0.015, 0.03),
    "sphere": (0.02,),
    "capsule": (0.015, 0.03),
}
"""Nominal size [m] of each object shape (MuJoCo's convention, see ``ObjectConfig``): the
size an ``object.shape`` axis gives unless ``object.size`` is swept too."""
GRASP_NOMINAL_SIZE: dict[str, tuple[float, ...]] = {
    "box": (0.012, 0.015, 0.012),
    "cylinder": (0.012, 0.015),
    "sphere": (0.02,),
    "capsule": (0.012, 0.015),
}
"""The same for a grasp sweep (``kind = "grasp"``): held objects, the sizes of the grasp
suite's pinches, small enough for two fingertips to meet around them."""

_FINGER_PRESETS: dict[str, dict[str, Any]] = {
    "pad_centre": {"q_contact": (0.0, 0.6, 0.6, 0.5)},
    "near_tip": {"q_contact": (0.0, 0.5, 0.6, 0.6)},
    # the PD target also abducts (joint 0), pressing along the side's normal
    "side": {
        "q_contact": (0.1, 0.6, 0.6, 0.5),
        "q_start": (0.1, 0.35, 0.35, 0.25),
        "q_target": (0.25, 0.75, 0.75, 0.65),
    },
}
_THUMB_PRESETS: dict[str, dict[str, Any]] = {
    "pad_centre": {"q_contact": (1.0, 0.3, 0.4, 0.4)},
    "near_tip": {"q_contact": (1.0, 0.3, 0.3, 0.55)},
    # the PD target also turns the base joint toward the object
    "side": {
        "q_contact": (1.0, 0.3, 0.4, 0.4),
        "q_start": (1.0, 0.3, 0.15, 0.15),
        "q_target": (1.15, 0.3, 0.55, 0.55),
    },
}
APPROACH_PRESETS: dict[tuple[str, str], dict[str, Any]] = {
    **{(f, loc): p for f in ("index", "middle", "ring") for loc, p in _FINGER_PRESETS.items()},
    **{("thumb", loc): p for loc, p in _THUMB_PRESETS.items()},
}
"""``approach`` fields by (finger, contact location): those of the default suite (the index,
middle and ring fingers share one chain). A contact location given as a point uses the pad
centre's."""

DERIVED_AXES: dict[str, str] = {
    "object.size_scale": "factor on every size number of the object (after the shape's "
    "nominal size) [-]",
    "control.friction_estimate_scale": "control.friction_estimate = this x object.friction [-]",
}
"""Axes that are not scenario fields but set fields (see the module docstring)."""

_DERIVED_LIMITS: dict[str, tuple[float, float]] = {
    "object.size_scale": (0.1, 5.0),
    "control.friction_estimate_scale": (0.1, 3.0),
}

SCENARIO_AXIS = "base.scenario"
"""The axis over the scenarios of the base's suite (see the module docstring)."""
RECIPE_PREFIX = "recipe."
"""Axes named ``recipe.<dotted path>`` set a value of the recipes (see the module docstring)."""
FIELDLESS_AXES: tuple[str, ...] = (*DERIVED_AXES, SCENARIO_AXIS)
"""Axes that set no scenario field of their own name: their value is a table column."""

GRID_KEYS = ("linspace",)
RANDOM_KEYS = ("uniform", "loguniform", "randint", "choice")
_SAMPLER_KEYS = (*GRID_KEYS, *RANDOM_KEYS)


def scenario_fields(model: type[BaseModel] = Scenario, prefix: str = "") -> list[str]:
    """Dotted paths of every leaf field of the scenario schema (``name`` left out)."""
    out: list[str] = []
    for key, info in model.model_fields.items():
        if not prefix and key == "name":
            continue
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out += scenario_fields(ann, f"{prefix}{key}.")
        else:
            out.append(f"{prefix}{key}")
    return out


VALID_FIELDS: tuple[str, ...] = tuple(scenario_fields())
VALID_AXES: tuple[str, ...] = (*VALID_FIELDS, *DERIVED_AXES, SCENARIO_AXIS)

KINDS = ("finger", "grasp")
"""What a sweep's scenarios are: one-finger :class:`Scenario` (default) or
:class:`~qpfinger.scenario.GraspScenario` (``kind = "grasp"``)."""
GRASP_FIELDS: tuple[str, ...] = (
    *(f for f in scenario_fields(GraspScenario) if f != "contacts"),
    *(
        f"contacts.{finger}.{leaf}"
        for finger in GRASP_FINGERS
        for leaf in (
            *(k for k in GraspContactConfig.model_fields if k != "target"),
            *(f"target.{k}" for k in TargetConfig.model_fields),
        )
    ),
)
"""The fields a grasp sweep's axes may set: every grasp scenario field, each contact's by
``contacts.<finger>.<field>`` (``contacts.thumb.target.angle``)."""
GRASP_AXES: tuple[str, ...] = (*GRASP_FIELDS, *DERIVED_AXES, SCENARIO_AXIS)


def _model(kind: str) -> type[BaseModel]:
    return GraspScenario if kind == "grasp" else Scenario


def _valid_axes(kind: str) -> tuple[str, ...]:
    return GRASP_AXES if kind == "grasp" else VALID_AXES


def _why(kind: str, exc: ValidationError, where: str) -> ConfigError:
    return (_explain_grasp if kind == "grasp" else _explain)(exc, where)


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep.

    Attributes:
        name: a field's dotted path, a derived axis, or a paired axis's label.
        kind: ``grid`` or one of :data:`RANDOM_KEYS`.
        values: the grid values, or the choices (``choice``), or (lo, hi).
        fields: the fields it sets (one for a plain axis; a paired axis's table keys).
    """

    name: str
    kind: str
    values: tuple[Any, ...]
    fields: tuple[str, ...]

    @property
    def paired(self) -> bool:
        """Its values are tables of several fields."""
        return bool(self.values) and isinstance(self.values[0], dict)

    @property
    def random(self) -> bool:
        """Drawn (not a grid)."""
        return self.kind != "grid"


@dataclass(frozen=True)
class SweepPoint:
    """One expanded scenario of a sweep.

    Attributes:
        index: position in the sweep (0-based).
        grid_point: index of its grid point.
        sample: index of its random draw.
        values: what the axes set, by field (derived axes included).
        scenario: the validated scenario.
    """

    index: int
    grid_point: int
    sample: int
    values: dict[str, Any]
    scenario: Any  # Scenario, or GraspScenario in a grasp sweep


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring).

    Attributes:
        name: the sweep's name (scenario names are ``<name>_<index>``).
        description: free text.
        base: the base scenario's fields (a plain dict, validated).
        axes: the axes in file order.
        n: random samples per grid point (1 without random axes).
        seed: seed of the random draws.
        path: the file it came from ("" for a dict).
        text_hash: sha256 of the spec and of the suite its base came from.
        bases: with a ``base.scenario`` axis, the base of each of its scenarios (by name).
        recipe_axes: the ``recipe.*`` axes (grids over the recipes' values).
        formulations: the recipes the spec runs when the command line names none.
        kind: ``finger`` (one-finger scenarios) or ``grasp`` (grasp scenarios).
    """

    name: str
    description: str
    base: dict[str, Any]
    axes: tuple[Axis, ...]
    n: int
    seed: int
    path: str = ""
    text_hash: str = ""
    bases: dict[str, dict[str, Any]] = field(default_factory=dict)
    recipe_axes: tuple[Axis, ...] = ()
    formulations: tuple[str, ...] = ()
    kind: str = "finger"

    @property
    def grid_size(self) -> int:
        """Number of grid points."""
        return math.prod(len(a.values) for a in self.axes if not a.random)

    @property
    def size(self) -> int:
        """Number of scenarios: grid points x samples."""
        return self.grid_size * self.n

    @property
    def swept_fields(self) -> tuple[str, ...]:
        """The fields the axes set (paired axes' fields; derived axes by their own name)."""
        return tuple(dict.fromkeys(f for a in (*self.axes, *self.recipe_axes) for f in a.fields))

    def recipe_variants(self, recipes: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Each recipe once per combination of the ``recipe.*`` axes (the recipes as they
        are without such axes).

        A variant is a copy of its recipe with the axes' values set at their dotted paths,
        named ``<name>@<key>=<value>,...`` (the path's last key, or the whole path when two
        axes end alike), and the values by axis name under ``_swept`` (a loader key, see
        :data:`qpfinger.control.recipe.META_KEYS`). Its family validates it when it is built.
        """
        if not self.recipe_axes:
            return list(recipes)
        paths = [a.name[len(RECIPE_PREFIX) :] for a in self.recipe_axes]
        leaves = [p.rsplit(".", 1)[-1] for p in paths]
        labels = leaves if len(set(leaves)) == len(leaves) else paths
        out: list[dict[str, Any]] = []
        for r in recipes:
            for combo in itertools.product(*(a.values for a in self.recipe_axes)):
                v = json.loads(json.dumps(r))  # a deep copy of plain data
                for path, value in zip(paths, combo, strict=True):
                    _set(v, path, list(value) if isinstance(value, tuple) else value)
                tag = ",".join(f"{k}={_label(x)}" for k, x in zip(labels, combo, strict=True))
                v["name"] = f"{r['name']}@{tag}"
                v["_swept"] = {a.name: x for a, x in zip(self.recipe_axes, combo, strict=True)}
                out.append(v)
        return out

    def expand(self, seed: int | None = None) -> list[SweepPoint]:
        """Every scenario of the sweep, validated.

        Args:
            seed: replaces the spec's seed (other random draws) and is added to every
                scenario's seed (another sensor), as ``compare-controllers --seed`` does.

        Raises:
            ConfigError: an expanded scenario is not valid (its axis values are named).
        """
        draw_seed = self.seed if seed is None else seed
        offset = 0 if seed is None else seed
        grid_axes = [a for a in self.axes if not a.random]
        random_axes = [a for a in self.axes if a.random]
        draws = {a.name: _draw(a, self.n, draw_seed) for a in random_axes}
        width = max(4, len(str(self.size - 1)))
        points: list[SweepPoint] = []
        grid = itertools.product(*(a.values for a in grid_axes)) if grid_axes else [()]
        for g, combo in enumerate(grid):
            for s in range(self.n):
                chosen: list[tuple[Axis, Any]] = list(zip(grid_axes, combo, strict=True))
                chosen += [(a, draws[a.name][s]) for a in random_axes]
                chosen.sort(key=lambda av: self.axes.index(av[0]))
                i = len(points)
                values = _assigned(chosen)
                base = self.bases[values[SCENARIO_AXIS]] if SCENARIO_AXIS in values else self.base
                data = _apply(base, values, self.kind)
                data["name"] = f"{self.name}_{i:0{width}d}"
                data["seed"] = int(data.get("seed", 0)) + offset
                try:
                    sc = _model(self.kind).model_validate(data)
                except ValidationError as exc:
                    what = ", ".join(f"{k} = {_short(v)}" for k, v in values.items())
                    raise _why(
                        self.kind, exc, f"{self.path or self.name}, scenario {i} ({what})"
                    ) from None
                points.append(SweepPoint(i, g, s, values, sc))
        return points


def _short(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else repr(v)


def _label(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _assigned(chosen: list[tuple[Axis, Any]]) -> dict[str, Any]:
    """The field values that the chosen axis values set (a paired table gives several)."""
    out: dict[str, Any] = {}
    for axis, value in chosen:
        if axis.paired:
            out.update(value)
        else:
            out[axis.name] = value
    return out


def _set(data: dict[str, Any], path: str, value: Any) -> None:
    node = data
    *parents, leaf = path.split(".")
    for p in parents:
        child = node.get(p)
        if not isinstance(child, dict):
            child = {}
            node[p] = child
        node = child
    node[leaf] = value


def _get(data: dict[str, Any], path: str, default: Any = None) -> Any:
    node: Any = data
    for p in path.split("."):
        if not isinstance(node, dict) or p not in node:
            return default
        node = node[p]
    return node


def _apply(base: dict[str, Any], values: dict[str, Any], kind: str = "finger") -> dict[str, Any]:
    """The base with the axis values set and the coupled fields derived from them (in a
    grasp sweep, a ``fingers`` axis keeps the contacts of its fingers only)."""
    data = json.loads(json.dumps(base))  # a deep copy of plain data
    for path, value in values.items():
        if path not in FIELDLESS_AXES:
            _set(data, path, list(value) if isinstance(value, tuple) else value)
    nominal = GRASP_NOMINAL_SIZE if kind == "grasp" else NOMINAL_SIZE
    if kind == "grasp" and "fingers" in values and isinstance(data.get("contacts"), dict):
        chosen = [str(f) for f in values["fingers"]]
        data["contacts"] = {f: c for f, c in data["contacts"].items() if f in chosen}
    if "object.shape" in values and "object.size" not in values:
        shape = str(values["object.shape"])
        if shape in nominal:  # else the schema names the valid shapes
            _set(data, "object.size", list(nominal[shape]))
    if "object.size_scale" in values:
        size = _get(data, "object.size", list(nominal.get(_get(data, "object.shape", "box"), ())))
        _set(data, "object.size", [float(x) * float(values["object.size_scale"]) for x in size])
    approach_keys = ("approach.q_contact", "approach.q_start", "approach.q_target")
    if ("finger" in values or "approach.contact_location" in values) and not any(
        k in values for k in approach_keys
    ):
        loc = _get(data, "approach.contact_location", "pad_centre")
        preset = APPROACH_PRESETS.get(
            (str(data.get("finger")), loc if isinstance(loc, str) else "pad_centre")
        )
        if preset is None:  # an invalid finger or location: the schema says which are valid
            return data
        approach = dict(_get(data, "approach", {}) or {})
        for k in ("q_start", "q_target"):
            approach.pop(k, None)
        approach.update({k: list(v) for k, v in preset.items()})
        data["approach"] = approach
    if "control.friction_estimate_scale" in values:
        mu = float(_get(data, "object.friction", Scenario.model_fields["object"].default.friction))
        _set(
            data, "control.friction_estimate", mu * float(values["control.friction_estimate_scale"])
        )
    return data


def _stable_seed(seed: int, name: str) -> list[int]:
    return [int(seed), zlib.crc32(name.encode())]


def _draw(axis: Axis, n: int, seed: int) -> list[Any]:
    """``n`` draws of a random axis from its own generator (seed, axis name)."""
    rng = np.random.default_rng(_stable_seed(seed, axis.name))
    if axis.kind == "choice":
        return [axis.values[int(i)] for i in rng.integers(0, len(axis.values), size=n)]
    lo, hi = axis.values
    if axis.kind == "uniform":
        return [float(x) for x in rng.uniform(lo, hi, size=n)]
    if axis.kind == "loguniform":
        return [float(math.exp(x)) for x in rng.uniform(math.log(lo), math.log(hi), size=n)]
    return [int(x) for x in rng.integers(int(lo), int(hi) + 1, size=n)]  # randint


# -- parsing ---------------------------------------------------------------------------------
_TOP_KEYS = ("kind", "name", "description", "n", "seed", "base", "axes", "formulations")


def _flatten_axes(raw: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"object": {"friction": [...]}}`` (TOML's unquoted dotted keys) -> dotted names."""
    out: dict[str, Any] = {}
    for key, value in raw.items():
        name = f"{prefix}{key}"
        leaf = (
            name in (*VALID_AXES, *GRASP_AXES) or bool(set(value) & set(_SAMPLER_KEYS))
            if isinstance(value, dict)
            else True
        )
        if isinstance(value, dict) and value and not leaf:
            out.update(_flatten_axes(value, f"{name}."))
        else:
            out[name] = value
    return out


def _flatten_table(raw: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in raw.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten_table(value, f"{name}."))
        else:
            out[name] = value
    return out


def _unknown(where: str, name: str, valid: tuple[str, ...]) -> ConfigError:
    return ConfigError(
        f"{where}: unknown axis {name!r}; valid axes: {', '.join(valid)}, "
        f"{RECIPE_PREFIX}<a recipe's dotted path>"
    )


def _check_value(
    base: dict[str, Any], where: str, values: dict[str, Any], scenario_kind: str = "finger"
) -> None:
    """One axis value (or paired table) against the schema, on the base scenario."""
    for path, v in values.items():
        if path in DERIVED_AXES:
            lo, hi = _DERIVED_LIMITS[path]
            if not isinstance(v, int | float) or isinstance(v, bool) or not (lo <= v <= hi):
                raise ConfigError(f"{where}: {path} must be a number in [{lo}, {hi}], got {v!r}")
    data = _apply(base, values, scenario_kind)
    data["name"] = "check"
    try:
        _model(scenario_kind).model_validate(data)
    except ValidationError as exc:
        what = ", ".join(f"{k} = {_short(v)}" for k, v in values.items())
        raise _why(scenario_kind, exc, f"{where} ({what})") from None


def _linspace(arg: Any, here: str) -> list[float]:
    """The values of a ``linspace = [lo, hi, count]`` axis (count >= 1)."""
    if (
        not isinstance(arg, list)
        or len(arg) != 3
        or not all(isinstance(x, int | float) for x in arg)
        or int(arg[2]) != arg[2]
        or arg[2] < 1
    ):
        raise ConfigError(f"{here}: linspace takes [lo, hi, count] with count >= 1")
    return [float(x) for x in np.linspace(arg[0], arg[1], int(arg[2]))]


def _parse_axis(
    name: str, raw: Any, base: dict[str, Any], where: str, scenario_kind: str = "finger"
) -> Axis:
    here = f"{where}, axis {name!r}"
    valid = _valid_axes(scenario_kind)
    if isinstance(raw, dict):
        keys = set(raw)
        sampler = keys & set(_SAMPLER_KEYS)
        if len(keys) != 1 or not sampler:
            raise ConfigError(
                f"{here}: give a list (grid) or one of {', '.join(_SAMPLER_KEYS)}; "
                f"got the keys {sorted(keys)}"
            )
        kind = sampler.pop()
        arg = raw[kind]
    elif isinstance(raw, list):
        kind, arg = "grid", raw
    else:
        raise ConfigError(
            f"{here}: an axis takes a list (grid) or a table with one of "
            f"{', '.join(_SAMPLER_KEYS)}; for a fixed value, set it in [base]"
        )
    if kind == "linspace":
        kind, arg = "grid", _linspace(arg, here)
    if kind in ("grid", "choice"):
        if not isinstance(arg, list) or not arg:
            raise ConfigError(f"{here}: an empty {'grid' if kind == 'grid' else 'choice'}")
        tables = [isinstance(v, dict) for v in arg]
        if any(tables) and not all(tables):
            raise ConfigError(f"{here}: mix of tables and plain values")
        if all(tables):  # a paired axis
            flat = [_flatten_table(v) for v in arg]
            fields = tuple(dict.fromkeys(k for t in flat for k in t))
            for k in fields:
                if k not in valid or k in ("name", SCENARIO_AXIS):
                    raise _unknown(here, k, valid)
            for t in flat:
                if set(t) != set(fields):
                    raise ConfigError(
                        f"{here}: every table of a paired axis sets the same fields "
                        f"({', '.join(fields)}); got {', '.join(t)}"
                    )
                _check_value(base, here, t, scenario_kind)
            values: tuple[Any, ...] = tuple(
                {k: tuple(v) if isinstance(v, list) else v for k, v in t.items()} for t in flat
            )
            return Axis(name, kind, values, fields)
        if name not in valid:
            raise _unknown(where, name, valid)
        vals = tuple(tuple(v) if isinstance(v, list) else v for v in arg)
        for v in vals:
            _check_value(base, here, {name: v}, scenario_kind)
        return Axis(name, kind, vals, (name,))
    if name not in valid:
        raise _unknown(where, name, valid)
    if (
        not isinstance(arg, list)
        or len(arg) != 2
        or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in arg)
        or not arg[0] <= arg[1]
    ):
        raise ConfigError(f"{here}: {kind} takes [lo, hi] with lo <= hi")
    lo, hi = arg
    if kind == "loguniform" and lo <= 0:
        raise ConfigError(f"{here}: loguniform needs lo > 0")
    if kind == "randint" and (int(lo) != lo or int(hi) != hi):
        raise ConfigError(f"{here}: randint takes whole numbers")
    for v in (lo, hi):
        _check_value(base, here, {name: int(v) if kind == "randint" else float(v)}, scenario_kind)
    return Axis(name, kind, (lo, hi), (name,))


def _base_from(
    data: Any,
    where: str,
    resolve_suite: Any,
    names: list[str] | None = None,
    scenario_kind: str = "finger",
) -> tuple[dict[str, Any], str, dict[str, dict[str, Any]]]:
    """The base scenario's fields, the hash of its suite, and with a ``base.scenario`` axis
    (``names``, its values) the base of each of those scenarios (the first is the base)."""
    if data is None:
        raise ConfigError(f"{where}: a sweep needs a [base] scenario (inline, or suite + scenario)")
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: [base] must be a table")
    data = dict(data)
    suite_name = data.pop("suite", None)
    scenario_name = data.pop("scenario", None)
    suite_hash = ""
    if names is not None:
        if suite_name is None or scenario_name is not None:
            raise ConfigError(
                f"{where}: the axis {SCENARIO_AXIS!r} needs [base] suite = ... and no "
                "[base] scenario (the axis names the scenarios)"
            )
    elif (suite_name is None) != (scenario_name is None):
        raise ConfigError(f"{where}: [base] takes both suite and scenario, or neither")
    if "name" in data:
        raise ConfigError(f"{where}: [base] takes no name (scenarios are named <sweep>_<index>)")
    suite = None
    if suite_name is not None:
        suite, suite_hash = resolve_suite(str(suite_name), scenario_kind)
    bases: dict[str, dict[str, Any]] = {}
    for sc_name in names if names is not None else [scenario_name]:
        base: dict[str, Any] = {}
        if suite is not None:
            base = suite.get(str(sc_name)).model_dump(mode="json")
            base.pop("name", None)
        base = _merge(base, data)
        try:
            _model(scenario_kind).model_validate({**base, "name": "base"})
        except ValidationError as exc:
            label = "[base]" if names is None else f"[base] on scenario {sc_name!r}"
            raise _why(scenario_kind, exc, f"{where}, {label}") from None
        bases[str(sc_name)] = base
    first = next(iter(bases.values()))
    return first, suite_hash, (bases if names is not None else {})


def _scenario_names(raw: Any, where: str) -> list[str]:
    here = f"{where}, axis {SCENARIO_AXIS!r}"
    if (
        not isinstance(raw, list)
        or not raw
        or not all(isinstance(x, str) for x in raw)
        or len(set(raw)) != len(raw)
    ):
        raise ConfigError(f"{here}: give a list of distinct scenario names of the base's suite")
    return list(raw)


def _parse_recipe_axis(name: str, raw: Any, where: str) -> Axis:
    here = f"{where}, axis {name!r}"
    path = name[len(RECIPE_PREFIX) :]
    if not path or any(not k for k in path.split(".")):
        raise ConfigError(
            f"{here}: name a recipe value by its dotted path, e.g. recipe.gains.default.k_s"
        )
    if isinstance(raw, dict) and set(raw) == {"linspace"}:
        raw = _linspace(raw["linspace"], here)
    if not isinstance(raw, list) or not raw:
        raise ConfigError(
            f"{here}: a recipe axis is a grid: a non-empty list or {{ linspace = [lo, hi, n] }}"
        )
    if not all(isinstance(v, int | float | str | bool) for v in raw) or len(set(raw)) != len(raw):
        raise ConfigError(f"{here}: a recipe axis takes distinct numbers, strings or booleans")
    return Axis(name, "grid", tuple(raw), (name,))


def _load_suite_hashed(name: str, scenario_kind: str = "finger") -> tuple[Any, str]:
    """The suite called ``name`` and the sha256 of its file; its kind must be the sweep's."""
    from qpfinger.resources import read_toml, resolve_user_path
    from qpfinger.scenario.grasp import is_grasp_suite, load_grasp_suite
    from qpfinger.scenario.schema import load_suite

    path = resolve_user_path(name, "sim", "suites")
    grasp = is_grasp_suite(read_toml(path, "suite"))
    if grasp != (scenario_kind == "grasp"):
        raise ConfigError(
            f"[base] suite {name!r} is a {'grasp' if grasp else 'one-finger'} suite but the "
            f"sweep's kind is {scenario_kind!r}: "
            + ('give kind = "grasp"' if grasp else "a grasp sweep takes a grasp suite")
        )
    suite = load_grasp_suite(path) if grasp else load_suite(path)
    return suite, hashlib.sha256(path.read_bytes()).hexdigest()


def parse_sweep(
    data: dict[str, Any], name: str = "sweep", path: str = "", text: str = ""
) -> SweepSpec:
    """Validate a sweep spec from a TOML-like dict (see the module docstring).

    Args:
        data: the parsed TOML.
        name: the sweep's name when the data has none.
        path: where it came from (in error messages).
        text: the file's text (hashed into ``text_hash``).

    Raises:
        ConfigError: unknown keys or axes, values outside the schema, an empty grid, random
            axes without ``n``.
        DataFileError: the base's suite does not exist.
        UnknownNameError: the base's scenario is not in its suite.
    """
    where = path or name
    unknown = set(data) - set(_TOP_KEYS)
    if unknown:
        raise ConfigError(
            f"{where}: unknown top-level keys {sorted(unknown)}; valid: {', '.join(_TOP_KEYS)}"
        )
    kind = data.get("kind", "finger")
    if kind not in KINDS:
        raise ConfigError(f"{where}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
    sweep_name = str(data.get("name", name))
    if not sweep_name or len(sweep_name) > 60:
        raise ConfigError(f"{where}: name must be 1-60 characters")
    raw_axes = data.get("axes")
    if not isinstance(raw_axes, dict) or not raw_axes:
        raise ConfigError(f"{where}: a sweep needs an [axes] table with at least one axis")
    flat = _flatten_axes(raw_axes)
    names = _scenario_names(flat[SCENARIO_AXIS], where) if SCENARIO_AXIS in flat else None
    base, suite_hash, bases = _base_from(data.get("base"), where, _load_suite_hashed, names, kind)
    recipe_axes = tuple(
        _parse_recipe_axis(k, v, where) for k, v in flat.items() if k.startswith(RECIPE_PREFIX)
    )
    axes = tuple(
        Axis(k, "grid", tuple(v), (k,))
        if k == SCENARIO_AXIS
        else _parse_axis(k, v, base, where, kind)
        for k, v in flat.items()
        if not k.startswith(RECIPE_PREFIX)
    )
    seen: dict[str, str] = {}
    for a in axes:
        for f in a.fields:
            if f in seen:
                raise ConfigError(f"{where}: {f} is set by two axes ({seen[f]!r} and {a.name!r})")
            seen[f] = a.name
    has_random = any(a.random for a in axes)
    n = data.get("n")
    if has_random and n is None:
        raise ConfigError(f"{where}: random axes need n (the number of samples)")
    if n is None:
        n = 1
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ConfigError(f"{where}: n must be a whole number >= 1, got {n!r}")
    if not has_random and n != 1:
        raise ConfigError(f"{where}: n = {n} but no axis is random (a grid has no samples)")
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"{where}: seed must be a whole number >= 0, got {seed!r}")
    forms = data.get("formulations", [])
    if not isinstance(forms, list) or not all(isinstance(f, str) and f for f in forms):
        raise ConfigError(
            f"{where}: formulations must be a list of recipe names or paths, got {forms!r}"
        )
    digest = hashlib.sha256((text + suite_hash).encode()).hexdigest()
    return SweepSpec(
        name=sweep_name,
        description=str(data.get("description", "")),
        base=base,
        axes=axes,
        n=n,
        seed=seed,
        path=path,
        text_hash=digest,
        bases=bases,
        recipe_axes=recipe_axes,
        formulations=tuple(forms),
        kind=kind,
    )


def load_sweep(path: str | Path) -> SweepSpec:
    """Load and validate a sweep spec (a path, or a name inside ``sim/sweeps/``).

    Raises:
        DataFileError: the file does not exist.
        ConfigError: malformed TOML, unknown keys or axes, values outside the schema.
    """
    from qpfinger.resources import read_toml, resolve_user_path

    p = resolve_user_path(path, "sim", "sweeps")
    text = p.read_text() if p.is_file() else ""
    return parse_sweep(read_toml(p, "sweep"), name=p.stem, path=str(p), text=text)


def flatten_scenario(scenario: Scenario) -> dict[str, Any]:
    """Every field of a scenario by dotted name, as table cells: numbers, strings and bools
    as they are, lists as JSON text (``"[0.02, 0.02, 0.01]"``), None as None."""
    out: dict[str, Any] = {}

    def walk(node: dict[str, Any], prefix: str) -> None:
        for k, v in node.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            elif isinstance(v, list | tuple):
                out[f"{prefix}{k}"] = json.dumps(list(v))
            else:
                out[f"{prefix}{k}"] = v

    walk(scenario.model_dump(mode="json"), "")
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {type(v).__name__}")


def suite_toml(
    name: str, points: list[SweepPoint], description: str = "", kind: str = "finger"
) -> str:
    """The expanded scenarios as a suite TOML (fields left at their defaults omitted), so
    that one of them runs alone: ``qpfinger run scenarios.toml --scenario <name>_0042``
    (a grasp sweep's, ``kind = "grasp"``, through ``compare-controllers --suite``)."""
    lines = [f"name = {_toml_value(name)}", f"description = {_toml_value(description)}", ""]
    if kind == "grasp":
        lines.insert(0, 'kind = "grasp"')
    for p in points:
        data = p.scenario.model_dump(mode="json", exclude_defaults=True)
        lines.append("[[scenario]]")
        for k, v in data.items():
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    return "\n".join(lines)
