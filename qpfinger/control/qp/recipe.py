"""QP recipes: which tasks and constraints, their weights and gains, and the solver.

A QP recipe is a TOML table (see ``formulations/qp_direction.toml``; read by
:func:`qpfinger.control.recipe.load_recipe`, which resolves ``extends``)::

    controller = "qp"
    name = "qp_direction"
    description = "..."

    [solver]
    backend = "daqp_warm"            # or "daqp", "proxsuite_warm", "proxsuite_cold",
                                     # "qpsolvers:<name>"
    options = {}                     # optional, forwarded to the backend (proxsuite:
                                     # eps_abs, max_iter, ...; DAQP takes none)

    [approach]                       # PD with gravity compensation before stable contact
    kp = 400.0                       # [1/s^2]
    kd = 40.0                        # [1/s]

    [contact]
    lost_time = 0.015                # [s] without a valid contact before re-approaching
    settle_speed = 8e-4              # [m/s] start only once the contact point has stopped sliding
    settle_timeout = 0.3             # [s] ... or this long after the first stable classification

    [fallback]
    normal_push = 0.3                # [N] pressing force of the fallback command

    [tasks.pivot]                    # a block, by name, with its parameters
    weight = 1e5
    kp = 0.0                         # [1/s^2]

    [constraints.friction_pyramid]
    facets = 4

Blocks are found BY NAME in the registry (:func:`block_registry`: the shipped blocks, found in
the package's modules, and any registered with :func:`register_block`); their parameters and
defaults are their constructor's (one place: the class), so a new block needs no schema and
no list entry here: a new task is its file, its test and its table in a recipe. The order of the
blocks is the recipe's (tasks, then constraints). :func:`validate_recipe` checks every name and
key and returns a :class:`QPRecipe`; errors list the valid choices.

The contacts are found by name the same way (:func:`contact_types`): a recipe depends on the
contact protocol (:class:`~qpfinger.control.qp.chain.FormulationContact`) only, and builds
the shipped ``"fingertip"`` contact (:class:`~qpfinger.control.qp.FingertipContact`, a class
with ``contact_type = "fingertip"`` in the package's modules) unless it is given another
name (:func:`register_contact_type`) or a factory (:meth:`QPRecipe.build`).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

from qpfinger.control.qp.base import Block
from qpfinger.control.qp.chain import Chain, ContactFactory, FormulationContact
from qpfinger.control.qp.formulation import Formulation
from qpfinger.control.qp.grasp_object import GraspObject
from qpfinger.control.qp.solvers import check_options, valid_backends
from qpfinger.control.recipe import META_KEYS
from qpfinger.exceptions import ConfigError, UnknownNameError

REQUIRED = inspect.Parameter.empty
"""Marker of a parameter without default."""

ORDER = (
    "pivot", "rotation", "normal_force", "force_direction", "regularization", "object_pose",
    "dynamics", "friction_pyramid", "normal_force_bounds", "torque_bounds", "joint_limits",
    "object_dynamics", "contact_hold",
)  # fmt: skip
"""The order in which the shipped blocks are listed (errors, docs); other blocks follow."""
_EXTRA: dict[str, type[Block]] = {}
"""Blocks registered by users (:func:`register_block`)."""
_SHIPPED: dict[str, type[Block]] = {}
_CONTACTS: dict[str, ContactFactory] = {}
"""Contact types registered by users (:func:`register_contact_type`)."""
_SHIPPED_CONTACTS: dict[str, ContactFactory] = {}
DEFAULT_CONTACT = "fingertip"
"""The contact type a recipe builds unless told otherwise."""


def _package_modules() -> list[ModuleType]:
    """Every module of this package (imported)."""
    import importlib
    import pkgutil

    package = __name__.rsplit(".", 1)[0]
    return [
        importlib.import_module(f"{package}.{info.name}")
        for info in pkgutil.iter_modules(importlib.import_module(package).__path__)
    ]


def _is_block(obj: Any, module: str) -> bool:
    return (
        isinstance(obj, type)
        and issubclass(obj, Block)
        and obj.__module__ == module
        and not inspect.isabstract(obj)
        and isinstance(getattr(obj, "name", None), str)
        and obj.name != Block.name
    )


def shipped_blocks() -> dict[str, type[Block]]:
    """Every block class of this package, found in its modules (a new block is one file: no
    list to edit), the blocks of :data:`ORDER` first, in that order."""
    if not _SHIPPED:
        found: dict[str, type[Block]] = {}
        for module in _package_modules():
            for obj in vars(module).values():
                if _is_block(obj, module.__name__):
                    found[obj.name] = obj
        for name in (*[n for n in ORDER if n in found], *sorted(set(found) - set(ORDER))):
            _SHIPPED[name] = found[name]
    return _SHIPPED


def shipped_contact_types() -> dict[str, ContactFactory]:
    """Every contact class of this package by its ``contact_type`` (found in its modules, as
    the blocks are: a new contact type is one file)."""
    if not _SHIPPED_CONTACTS:
        for module in _package_modules():
            for obj in vars(module).values():
                kind = getattr(obj, "contact_type", None)
                if (
                    isinstance(obj, type)
                    and obj.__module__ == module.__name__
                    and isinstance(kind, str)
                ):
                    _SHIPPED_CONTACTS[kind] = obj
    return _SHIPPED_CONTACTS


def contact_types() -> dict[str, ContactFactory]:
    """Every contact type a recipe may build by name: the shipped ones, then the registered
    ones."""
    return {**shipped_contact_types(), **_CONTACTS}


def register_contact_type(name: str, factory: ContactFactory) -> ContactFactory:
    """Make a contact type (a class or callable ``(name, chain) -> contact`` that implements
    :class:`~qpfinger.control.qp.chain.FormulationContact` and the attributes its blocks
    read, :class:`~qpfinger.control.qp.chain.ContactLike`) buildable by ``name``.

    Raises:
        ConfigError: an empty name, a name of a shipped type or taken by another factory, or
            a factory that is not callable.
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"a contact type needs a non-empty name, got {name!r}")
    if not callable(factory):
        raise ConfigError(f"contact type {name!r} needs a callable factory, got {factory!r}")
    if name in shipped_contact_types():
        raise ConfigError(f"contact type {name!r} is a shipped one's; choose another")
    known = _CONTACTS.get(name)
    if known is not None and known is not factory:
        raise ConfigError(f"contact type {name!r} is already registered by {known!r}")
    _CONTACTS[name] = factory
    return factory


def unregister_contact_type(name: str) -> None:
    """Forget a contact type registered with :func:`register_contact_type` (no error if it
    was not)."""
    _CONTACTS.pop(name, None)


def contact_factory(contact: str | ContactFactory) -> ContactFactory:
    """The factory of a contact type given by name (:func:`contact_types`) or itself.

    Raises:
        UnknownNameError: an unknown name (lists the valid ones).
        ConfigError: neither a name nor a callable.
    """
    if isinstance(contact, str):
        types = contact_types()
        if contact not in types:
            raise UnknownNameError("contact type", contact, types)
        return types[contact]
    if not callable(contact):
        raise ConfigError(
            f"a contact type is a name ({', '.join(contact_types())}) or a factory "
            f"(name, chain) -> contact, got {contact!r}"
        )
    return contact


def __getattr__(name: str) -> Any:
    """``TASKS`` and ``CONSTRAINTS``: the shipped tasks and constraints by recipe name (found
    lazily, once every module of the package is importable)."""
    if name in ("TASKS", "CONSTRAINTS"):
        want_task = name == "TASKS"
        return {n: c for n, c in shipped_blocks().items() if (c.kind == "task") == want_task}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


REQUIRED_CONSTRAINTS = ("dynamics", "friction_pyramid", "torque_bounds")
"""Without these the QP is not a controller of a finger in contact (no physics, no cone,
unbounded torques)."""

GRASP_CONSTRAINTS = ("object_dynamics", "contact_hold")
"""Without these a grasp QP does not hold an object (no object physics, contacts that may
slide over it)."""

SECTIONS: dict[str, dict[str, Any]] = {
    "approach": {
        "kp": 100.0,
        "kd": 20.0,
        "stiffness_floor": 0.0,
        "damping_floor": 0.0,
        "floor_error_limit": 0.1,
    },
    "contact": {"lost_time": 0.015, "settle_speed": 0.0, "settle_timeout": 0.1},
    "fallback": {"normal_push": 0.3},
}
"""The controller's own settings and their defaults (the one place they are set)."""
TOP_LEVEL = (
    "controller", "name", "description", "solver", "approach", "contact", "fallback", "tasks",
    "constraints",
)  # fmt: skip
INTEGER_KEYS = {"max_iter", "max_iter_in", "reinit_after"}
"""Integer settings of the sections and solver options (a block's are its ``int``
parameters)."""


def register_block(block: type[Block]) -> type[Block]:
    """Make a block class (a :class:`Task` or a constraint) available to recipes by its
    ``name``; usable as a class decorator.

    Raises:
        ConfigError: the name is a shipped block's, or taken by another class.
    """
    name = getattr(block, "name", "")
    if not isinstance(name, str) or not name or name == Block.name:
        raise ConfigError(f"block class {block.__name__} needs a class attribute 'name'")
    if name in shipped_blocks():
        raise ConfigError(f"block name {name!r} is a shipped block's; choose another")
    known = _EXTRA.get(name)
    if known is not None and known is not block:
        raise ConfigError(f"block name {name!r} is already registered by {known.__name__}")
    _EXTRA[name] = block
    return block


def unregister_block(name: str) -> None:
    """Forget a block registered with :func:`register_block` (no error if it was not)."""
    _EXTRA.pop(name, None)


_entry_points_loaded = False


def load_entry_points() -> bool:
    """Load the blocks of the ``qpfinger.blocks`` entry points
    (:data:`qpfinger.control.plugins.ENTRY_POINT_GROUP`) once per process: a block class is
    registered, a module is imported (its ``@register_block`` classes register themselves).
    Returns True when this call loaded them (False: already loaded).

    Raises:
        ConfigError: an entry point that cannot be loaded.
    """
    global _entry_points_loaded
    if _entry_points_loaded:
        return False
    _entry_points_loaded = True
    from importlib import metadata

    group = "qpfinger.blocks"
    for ep in metadata.entry_points(group=group):
        try:
            obj = ep.load()
        except Exception as exc:
            raise ConfigError(
                f"entry point {ep.name!r} = {ep.value!r} of {group!r} failed to load: "
                f"{type(exc).__name__}: {exc}"
            ) from exc
        if isinstance(obj, type) and block_registry().get(getattr(obj, "name", "")) is not obj:
            register_block(obj)
    return True


def block_registry() -> dict[str, type[Block]]:
    """Every block a recipe may name: the shipped ones, then the registered ones."""
    return {**shipped_blocks(), **_EXTRA}


def _registry(kind: str) -> dict[str, type[Block]]:
    """The blocks a recipe may name in its ``[tasks]`` or ``[constraints]``."""
    is_task = kind == "tasks"
    return {n: c for n, c in block_registry().items() if (c.kind == "task") == is_task}


def parameters(block: type[Block]) -> dict[str, tuple[Any, bool]]:
    """A block's recipe parameters: name -> (default or :data:`REQUIRED`, is an integer),
    from its constructor (every parameter after its contact, chain or variables)."""
    sig = inspect.signature(block.__init__)
    params = list(sig.parameters.values())[2:]  # self, then the owner
    return {p.name: (p.default, p.annotation in (int, "int")) for p in params}


@dataclass(frozen=True)
class QPRecipe:
    """A validated QP recipe.

    Attributes:
        name: formulation name (reports).
        description: one sentence.
        backend: solver backend name (see :func:`~qpfinger.control.qp.solvers.valid_backends`).
        solver_options: options forwarded to the backend.
        approach: ``{"kp": [1/s^2], "kd": [1/s], "stiffness_floor": [N m/rad],
            "damping_floor": [N m s/rad], "floor_error_limit": [rad]}`` of the approach PD.
        contact: ``{"lost_time": [s], "settle_speed": [m/s], "settle_timeout": [s]}``.
        fallback: ``{"normal_push": [N]}``.
        tasks: task name -> parameters (defaults filled in), in QP order.
        constraints: constraint name -> parameters, in QP order.
    """

    name: str
    description: str
    backend: str
    solver_options: dict[str, Any] = field(default_factory=dict)
    approach: dict[str, float] = field(default_factory=dict)
    contact: dict[str, Any] = field(default_factory=dict)
    fallback: dict[str, float] = field(default_factory=dict)
    tasks: dict[str, dict[str, Any]] = field(default_factory=dict)
    constraints: dict[str, dict[str, Any]] = field(default_factory=dict)

    def build(
        self,
        chains: Sequence[tuple[str, int]] = (("finger", 4),),
        contacts: Sequence[tuple[str, str]] | None = None,
        objects: Sequence[tuple[str, Sequence[str]]] = (),
        contact_type: str | ContactFactory = DEFAULT_CONTACT,
    ) -> Formulation:
        """The recipe's formulation for some chains, contacts and held objects: every block is
        built once per contact, per chain, per object, or once (its ``scope``), in the
        recipe's order (tasks, then constraints).

        Args:
            chains: (name, number of joints) of each chain.
            contacts: (contact name, chain name) of each contact; default: one contact per
                chain, named after it.
            objects: (object name, names of the contacts that hold it) of each held object
                of a grasp (its estimated inertia is set on the
                :class:`~qpfinger.control.qp.GraspObject` afterwards:
                :meth:`~qpfinger.control.qp.GraspObject.set_inertia`).
            contact_type: what makes each contact: a name of :func:`contact_types` (default
                ``"fingertip"``, :class:`~qpfinger.control.qp.FingertipContact`) or a factory
                ``(name, chain) -> contact`` (:data:`~qpfinger.control.qp.chain.ContactFactory`);
                the contact must offer what the recipe's blocks read
                (:class:`~qpfinger.control.qp.chain.ContactLike`).

        Raises:
            ConfigError, UnknownNameError: an unknown contact type, a contact on an unknown
                chain, an object held by an
                unknown contact, an object block without an object, or a block's parameters
                out of range (its constructor says which).
        """
        registry = block_registry()
        make_contact = contact_factory(contact_type)
        chain_objs = {name: Chain(name, nv) for name, nv in chains}
        pairs = contacts if contacts is not None else [(n, n) for n, _ in chains]
        contact_objs: list[FormulationContact] = []
        for name, chain in pairs:
            if chain not in chain_objs:
                raise UnknownNameError("chain", chain, chain_objs)
            contact_objs.append(make_contact(name, chain_objs[chain]))
        by_name: dict[str, Any] = {c.name: c for c in contact_objs}  # ContactLike to blocks
        held: list[GraspObject] = []
        for name, names in objects:
            for c in names:
                if c not in by_name:
                    raise UnknownNameError("contact", c, by_name)
            held.append(GraspObject(name, [by_name[c] for c in names]))
        variables = Formulation.variables_of(list(chain_objs.values()), contact_objs, held)
        blocks: list[Block] = []
        for section in (self.tasks, self.constraints):
            for name, params in section.items():
                make: Any = registry[name]  # a block class: its owner, then its parameters
                if make.scope == "contact":
                    blocks += [make(c, **params) for c in contact_objs]
                elif make.scope == "chain":
                    blocks += [make(c, **params) for c in chain_objs.values()]
                elif make.scope == "object":
                    if not held:
                        raise ConfigError(
                            f"block {name!r} acts on a held object: build the formulation "
                            "with objects (a grasp)"
                        )
                    blocks += [make(o, **params) for o in held]
                else:
                    blocks.append(make(variables, **params))
        return Formulation(list(chain_objs.values()), contact_objs, blocks, held)

    @property
    def is_grasp(self) -> bool:
        """True when the recipe has blocks of a held object (it builds with objects only)."""
        registry = block_registry()
        return any(
            registry[n].scope == "object" for section in (self.tasks, self.constraints)
            for n in section
        )  # fmt: skip


def _number(where: str, key: str, value: Any, integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}.{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{where}.{key} must be finite, got {value!r}")
    if integer:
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


def _params(
    where: str, given: Mapping[str, Any], schema: Mapping[str, tuple[Any, bool]]
) -> dict[str, Any]:
    unknown = sorted(set(given) - set(schema))
    if unknown:
        valid = ", ".join(schema) or "(none)"
        raise ConfigError(f"unknown key(s) {unknown} in [{where}]; valid: {valid}")
    out: dict[str, Any] = {}
    for key, (default, integer) in schema.items():
        if key in given:
            out[key] = _number(where, key, given[key], integer)
        elif default is REQUIRED:
            raise ConfigError(f"[{where}] needs '{key}'")
        else:
            out[key] = default
    return out


def _blocks(kind: str, given: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    registry = _registry(kind)
    out = {}
    for name, table in given.items():  # the recipe's order
        if name not in registry and load_entry_points():  # installed packages' blocks, once
            registry = _registry(kind)
        if name not in registry:
            exc = UnknownNameError(kind[:-1], name, registry)
            exc.args = (
                f"{exc.args[0]} (a block of your own: name the Python file or module that "
                "defines it in the recipe's plugins = [...])",
            )
            raise exc
        where = f"{kind}.{name}"
        out[name] = _params(where, _table(where, table), parameters(registry[name]))
    return out


def _section(key: str, value: Any) -> dict[str, Any]:
    schema = {k: (d, k in INTEGER_KEYS) for k, d in SECTIONS[key].items()}
    return _params(key, _table(key, value), schema)


def validate_recipe(
    recipe: Mapping[str, Any], default_name: str = "qp", family: str = "qp"
) -> QPRecipe:
    """Check a recipe dict (as :func:`~qpfinger.control.recipe.load_recipe` gives it) and
    fill in the defaults; the blocks are built once on a probe formulation, so that their
    constructors check the remaining ranges.

    ``family`` is the controller family the recipe must name: ``"qp"`` (one finger) or
    ``"qp_grasp"`` (several fingers holding an object: it needs the object's blocks
    ``object_dynamics`` and ``contact_hold``, and is probed on a two-finger pinch).

    Raises:
        ConfigError: wrong controller, missing or unknown key, bad value.
        UnknownNameError: unknown task, constraint or solver backend (lists the valid ones).
    """
    if not isinstance(recipe, Mapping):
        raise ConfigError(f"a recipe must be a table, got {type(recipe).__name__}")
    unknown = sorted(set(recipe) - set(TOP_LEVEL) - set(META_KEYS))
    if unknown:
        raise ConfigError(f"unknown top-level key(s) {unknown}; valid: {', '.join(TOP_LEVEL)}")
    controller = recipe.get("controller")
    if controller != family:
        raise ConfigError(f'controller must be "{family}" for a QP recipe, got {controller!r}')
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
    contact = recipe.get("contact", {})
    if isinstance(contact, Mapping) and "lost_ticks" in contact:
        raise ConfigError(
            "contact.lost_ticks is now contact.lost_time [s], a duration on the controller's "
            "clock (lost_ticks x the control period: 5 ticks at 333 Hz = 0.015)"
        )
    sections = {key: _section(key, recipe.get(key, {})) for key in SECTIONS}
    lost = sections["contact"]["lost_time"]
    if not (math.isfinite(lost) and lost > 0.0):
        raise ConfigError(f"contact.lost_time must be finite and > 0 [s], got {lost!r}")
    for key, value in sections["approach"].items():
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"approach.{key} must be finite and >= 0, got {value!r}")
    tasks = _blocks("tasks", _table("tasks", recipe.get("tasks", {})))
    if not tasks:
        raise ConfigError(
            f"a recipe needs at least one task; valid: {', '.join(_registry('tasks'))}"
        )
    constraints = _blocks("constraints", _table("constraints", recipe.get("constraints", {})))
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
    if family == "qp_grasp":
        lacking = [c for c in GRASP_CONSTRAINTS if c not in constraints]
        if lacking:
            raise ConfigError(
                f"a grasp recipe needs the constraints {lacking} (give them, even empty)"
            )
    elif checked.is_grasp:
        raise ConfigError(
            'a recipe with blocks of a held object is a grasp recipe: controller = "qp_grasp"'
        )
    # the constructors check the remaining ranges (a grasp recipe: on a two-finger pinch)
    if checked.is_grasp:
        checked.build(chains=[("thumb", 4), ("index", 4)], objects=[("object", ["thumb", "index"])])
    else:
        checked.build()
    return checked
