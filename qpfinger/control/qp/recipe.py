"""Formulation recipes: which tasks and constraints, their weights and gains, and the solver.

A recipe is a TOML table (see ``formulations/qp_direction.toml``)::

    controller = "qp"
    name = "qp_direction"
    description = "..."

    [solver]
    backend = "proxsuite_warm"       # or "proxsuite_cold", "qpsolvers:daqp", ...
    options = { eps_abs = 1e-9 }     # optional, forwarded to the backend

    [approach]                       # PD with gravity compensation before stable contact
    kp = 100.0                       # [1/s^2]
    kd = 20.0                        # [1/s]

    [contact]
    lost_ticks = 5                   # ticks without a valid contact before re-approaching
    settle_speed = 8e-4              # [m/s] start only once the contact point has stopped sliding
    settle_timeout = 0.3             # [s] ... or this long after the first stable classification

    [fallback]
    normal_push = 0.3                # [N] pressing force of the fallback command

    [tasks.pivot]
    weight = 1e5
    kp = 0.0                         # [1/s^2] (see PivotTask: a sticking contact holds itself)
    ...

    [constraints.friction_pyramid]
    facets = 4
    margin = 0.1

The same recipe (gains and weights) serves every scenario of a suite. :func:`validate_recipe`
checks every name and key and returns a :class:`QPRecipe`; errors list the valid choices.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpfinger.control.qp.base import Constraint, Task
from qpfinger.control.qp.dynamics import DynamicsConstraint
from qpfinger.control.qp.force_direction_task import ForceDirectionTask
from qpfinger.control.qp.friction_pyramid import FrictionPyramid
from qpfinger.control.qp.joint_limits import JointLimits
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.normal_force_task import NormalForceBounds, NormalForceTask
from qpfinger.control.qp.pivot_task import PivotTask
from qpfinger.control.qp.regularization import Regularization
from qpfinger.control.qp.rotation_task import RotationTask
from qpfinger.control.qp.solvers import check_options, valid_backends
from qpfinger.control.qp.torque_bounds import TorqueBounds
from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError

REQUIRED = object()
"""Marker of a key without default."""

# name -> (class, {key: default}); the order here is the order of the blocks in the QP.
TASKS: dict[str, tuple[type[Task], dict[str, Any]]] = {
    "pivot": (PivotTask, {"weight": REQUIRED, "kp": 0.0, "kd": 40.0, "anchor_reset": 0.004}),
    "rotation": (
        RotationTask,
        {"weight": REQUIRED, "k_theta": 20.0, "k_omega": 5.0, "k_orientation": 0.0},
    ),
    "normal_force": (NormalForceTask, {"weight": REQUIRED}),
    "force_direction": (
        ForceDirectionTask,
        {"weight": REQUIRED, "kp": 0.0, "ki": 0.0, "max_correction": 0.5},
    ),
    "regularization": (Regularization, {"qdd": 1e-3, "lam": 1e-4, "tau": 1e-3}),
}
CONSTRAINTS: dict[str, tuple[type[Constraint], dict[str, Any]]] = {
    "dynamics": (DynamicsConstraint, {}),
    "friction_pyramid": (FrictionPyramid, {"facets": 4, "margin": 0.1}),
    "normal_force_bounds": (
        NormalForceBounds,
        {"min_fraction": 0.5, "max_fraction": 2.0, "min_force": 0.05},
    ),
    "torque_bounds": (TorqueBounds, {"fraction": 1.0}),
    "joint_limits": (JointLimits, {"horizon": 0.02, "max_acceleration": 1.0e4}),
}
REQUIRED_CONSTRAINTS = ("dynamics", "friction_pyramid", "torque_bounds")
"""Without these the QP is not a controller of a finger in contact (no physics, no cone,
unbounded torques)."""

SECTIONS: dict[str, dict[str, Any]] = {
    "approach": {"kp": 100.0, "kd": 20.0},
    "contact": {"lost_ticks": 5, "settle_speed": 0.0, "settle_timeout": 0.1},
    "fallback": {"normal_push": 0.3},
}
TOP_LEVEL = (
    "controller", "name", "description", "solver", "approach", "contact", "fallback", "tasks",
    "constraints",
)  # fmt: skip
INTEGER_KEYS = {"facets", "lost_ticks", "max_iter"}


@dataclass(frozen=True)
class QPRecipe:
    """A validated recipe.

    Attributes:
        name: formulation name (reports).
        description: one sentence.
        backend: solver backend name (see :func:`~qpfinger.control.qp.solvers.valid_backends`).
        solver_options: options forwarded to the backend.
        approach: ``{"kp": [1/s^2], "kd": [1/s]}`` of the approach PD.
        contact: ``{"lost_ticks": int, "settle_speed": [m/s], "settle_timeout": [s]}``.
        fallback: ``{"normal_push": [N]}``.
        tasks: task name -> parameters (defaults filled in), in QP order.
        constraints: constraint name -> parameters, in QP order.
    """

    name: str
    description: str
    backend: str
    solver_options: dict[str, Any] = field(default_factory=dict)
    approach: dict[str, float] = field(default_factory=dict)
    contact: dict[str, int] = field(default_factory=dict)
    fallback: dict[str, float] = field(default_factory=dict)
    tasks: dict[str, dict[str, Any]] = field(default_factory=dict)
    constraints: dict[str, dict[str, Any]] = field(default_factory=dict)

    def build(self, layout: VariableLayout) -> tuple[list[Task], list[Constraint]]:
        """Instantiate the tasks and constraints for ``layout``."""
        tasks = [TASKS[n][0](layout, **p) for n, p in self.tasks.items()]
        constraints = [CONSTRAINTS[n][0](layout, **p) for n, p in self.constraints.items()]
        return tasks, constraints


def _number(where: str, key: str, value: Any) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}.{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{where}.{key} must be finite, got {value!r}")
    if key in INTEGER_KEYS:
        if int(value) != value:
            raise ConfigError(f"{where}.{key} must be an integer, got {value!r}")
        return int(value)
    if value < 0.0:
        raise ConfigError(f"{where}.{key} must be >= 0, got {value!r}")
    return float(value)


def _table(where: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"[{where}] must be a table, got {type(value).__name__}")
    return value


def _params(where: str, given: Mapping[str, Any], schema: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(given) - set(schema))
    if unknown:
        valid = ", ".join(schema) or "(none)"
        raise ConfigError(f"unknown key(s) {unknown} in [{where}]; valid: {valid}")
    out: dict[str, Any] = {}
    for key, default in schema.items():
        if key in given:
            out[key] = _number(where, key, given[key])
        elif default is REQUIRED:
            raise ConfigError(f"[{where}] needs '{key}'")
        else:
            out[key] = default
    return out


def _blocks(
    kind: str, given: Mapping[str, Any], registry: Mapping[str, tuple[type, dict[str, Any]]]
) -> dict[str, dict[str, Any]]:
    for name in given:
        if name not in registry:
            raise UnknownNameError(kind[:-1], name, registry)
    return {
        name: _params(f"{kind}.{name}", _table(f"{kind}.{name}", given[name]), registry[name][1])
        for name in registry
        if name in given
    }


def validate_recipe(recipe: Mapping[str, Any], default_name: str = "qp") -> QPRecipe:
    """Check a recipe dict (as read from TOML) and fill in the defaults.

    Raises:
        ConfigError: wrong controller, missing or unknown key, bad value.
        UnknownNameError: unknown task, constraint or solver backend (lists the valid ones).
    """
    if not isinstance(recipe, Mapping):
        raise ConfigError(f"a recipe must be a table, got {type(recipe).__name__}")
    unknown = sorted(set(recipe) - set(TOP_LEVEL))
    if unknown:
        raise ConfigError(f"unknown top-level key(s) {unknown}; valid: {', '.join(TOP_LEVEL)}")
    controller = recipe.get("controller")
    if controller != "qp":
        raise ConfigError(f'controller must be "qp" for a QP recipe, got {controller!r}')
    name = recipe.get("name", default_name)
    description = recipe.get("description", "")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"name must be a non-empty string, got {name!r}")
    if not isinstance(description, str):
        raise ConfigError("description must be a string")
    if "solver" not in recipe:
        raise ConfigError(
            f"[solver] is required, with backend = one of {', '.join(valid_backends())}"
        )
    solver = dict(_table("solver", recipe["solver"]))
    backend = solver.pop("backend", None)
    options = dict(_table("solver.options", solver.pop("options", {})))
    if solver:
        raise ConfigError(f"unknown key(s) {sorted(solver)} in [solver]; valid: backend, options")
    if backend not in valid_backends():
        raise UnknownNameError("solver backend", backend, valid_backends())
    check_options(str(backend), options)
    sections = {
        key: _params(key, _table(key, recipe.get(key, {})), schema)
        for key, schema in SECTIONS.items()
    }
    if sections["contact"]["lost_ticks"] < 1:
        raise ConfigError("contact.lost_ticks must be >= 1")
    tasks = _blocks("tasks", _table("tasks", recipe.get("tasks", {})), TASKS)
    if not tasks:
        raise ConfigError(f"a recipe needs at least one task; valid: {', '.join(TASKS)}")
    constraints = _blocks(
        "constraints", _table("constraints", recipe.get("constraints", {})), CONSTRAINTS
    )
    missing = [c for c in REQUIRED_CONSTRAINTS if c not in constraints]
    if missing:
        raise ConfigError(f"a QP recipe needs the constraints {missing} (give them, even empty)")
    checked = QPRecipe(
        name=name,
        description=description,
        backend=str(backend),
        solver_options=options,
        approach=sections["approach"],
        contact=sections["contact"],
        fallback=sections["fallback"],
        tasks=tasks,
        constraints=constraints,
    )
    checked.build(VariableLayout(4))  # constructors check the remaining ranges
    return checked


def load_recipe(path: str | Path) -> dict[str, Any]:
    """Read a recipe TOML file (a path, or a name inside ``formulations/``).

    Raises:
        DataFileError: the file does not exist.
        ConfigError: the file is not valid TOML.
    """
    from qpfinger.resources import resolve_user_path

    p = resolve_user_path(path, "formulations")
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p.name}: not valid TOML: {exc}") from exc
    except OSError as exc:
        raise DataFileError(f"cannot read recipe {p}: {exc}") from exc
    data.setdefault("name", p.stem)
    return data
