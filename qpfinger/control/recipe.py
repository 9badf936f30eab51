"""Formulation recipes (``formulations/*.toml``): the one loader, with ``extends``.

A recipe is a TOML table whose ``controller`` key names the controller family
(``"paper_proportional"`` or ``"qp"``); the rest are the family's parameters. A recipe may
extend another and override some of its values::

    extends = "qp_direction"          # a recipe name (formulations/) or a path, relative
                                      # to this file first
    name = "qp_no_pivot"
    remove = ["tasks.pivot"]          # tables of the parent this recipe drops

    [tasks.rotation]
    k_theta = 10.0                    # overrides one value; the others are the parent's

Tables merge key by key (the child's values win); the order of the parent's tables is kept
and the child's new ones come after them (the order of a QP recipe's blocks is the order of
its rows). ``name`` and ``description`` are never inherited: a recipe without a name takes its
file's name. Each family validates the merged table (:func:`qpfinger.control.build_controller`).
``plugins`` lists Python files and modules to import before the controller is built (the
blocks of one's own: :mod:`qpfinger.control.plugins`); a child's come after its parents'.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qpfinger.control.plugins import PLUGIN_KEY, plugin_files, resolve_plugins
from qpfinger.exceptions import ConfigError, DataFileError
from qpfinger.resources import read_toml, resolve_user_path

META_KEYS = ("_path", "_sources", "_swept")
"""Keys the loader adds: the recipe's file and every file it was merged from (itself and
the recipes it extends, parents first, with their plugin files); a sweep's recipe variant
adds the values its recipe axes set (:meth:`qpfinger.scenario.sweep.SweepSpec.recipe_variants`)."""


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        old = out.get(k)
        out[k] = _merge(old, v) if isinstance(v, Mapping) and isinstance(old, Mapping) else v
    return out


def _parent_path(name: Any, child: Path) -> Path:
    if not isinstance(name, str) or not name:
        raise ConfigError(f"recipe {child}: 'extends' must be a recipe name or path, got {name!r}")
    for candidate in (child.parent / name, child.parent / f"{name}.toml"):
        if candidate.is_file():
            return candidate.resolve()
    return resolve_user_path(name, "formulations")


def _remove(data: dict[str, Any], remove: Any, where: Path) -> None:
    if not isinstance(remove, list) or not all(isinstance(r, str) for r in remove):
        raise ConfigError(f"recipe {where}: 'remove' must be a list of table names, got {remove!r}")
    for dotted in remove:
        node: Any = data
        keys = dotted.split(".")
        for k in keys[:-1]:
            node = node.get(k) if isinstance(node, Mapping) else None
        if not isinstance(node, dict) or keys[-1] not in node:
            present = [f"{s}.{b}" for s in ("tasks", "constraints") for b in data.get(s, {})]
            raise ConfigError(
                f"recipe {where}: cannot remove {dotted!r}, the recipe it extends has no such "
                f"table; it has: {', '.join(present) or 'none'}"
            )
        del node[keys[-1]]


def _load(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    if path in chain:
        cycle = " -> ".join(str(p) for p in (*chain, path))
        raise ConfigError(f"recipes extend each other in a cycle: {cycle}")
    data = read_toml(path, "formulation")
    parent = data.pop("extends", None)
    remove = data.pop("remove", None)
    plugins = resolve_plugins(data.pop(PLUGIN_KEY), path) if PLUGIN_KEY in data else []
    sources = [str(path), *plugin_files(plugins)]
    if parent is not None:
        base = _load(_parent_path(parent, path), (*chain, path))
        sources = list(dict.fromkeys([*base.pop("_sources"), *sources]))
        plugins = list(dict.fromkeys([*base.pop(PLUGIN_KEY, []), *plugins]))
        for key in ("name", "description", *META_KEYS):
            base.pop(key, None)
        data = _merge(base, data)
    if plugins:
        data[PLUGIN_KEY] = plugins
    if remove is not None:
        if parent is None:
            raise ConfigError(f"recipe {path}: 'remove' needs 'extends' (nothing to remove from)")
        _remove(data, remove, path)
    data["_sources"] = sources
    return data


def load_recipe(path: str | Path) -> dict[str, Any]:
    """Read a recipe TOML (a path, or a name inside ``formulations/``), resolving ``extends``.

    Returns:
        The merged recipe table, with ``name`` (the file's name when it has none), ``_path``
        and ``_sources`` (see :data:`META_KEYS`).

    Raises:
        DataFileError: a missing file (the shipped recipes are listed).
        ConfigError: malformed TOML, no ``controller`` key, a bad ``extends`` or ``remove``,
            recipes that extend each other in a cycle.
    """
    p = resolve_user_path(path, "formulations")
    if not p.is_file():
        raise DataFileError(f"formulation {p} is not a file")
    data = _load(p, ())
    if not isinstance(data.get("controller"), str):
        raise ConfigError(f"formulation {p}: needs a 'controller' key (the controller family)")
    data.setdefault("name", p.stem)
    data["_path"] = str(p)
    return data


def strip_meta(recipe: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe without the loader's keys (:data:`META_KEYS`)."""
    return {k: v for k, v in recipe.items() if k not in META_KEYS}
