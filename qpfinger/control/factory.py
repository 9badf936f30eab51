"""Formulation recipes (``formulations/*.toml``) and the controllers they build.

A recipe's ``controller`` key chooses the family: ``"paper_proportional"`` (the baseline) or
``"qp"`` (a QP formulation); the rest of the recipe is the family's parameters.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from qpfinger.control.controller import Controller
from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError
from qpfinger.resources import data_dir, read_toml, resolve_user_path


def _paper(recipe: dict[str, Any]) -> Controller:
    from qpfinger.control.paper_controller import PaperController

    return PaperController.from_recipe(recipe)


def _qp(recipe: dict[str, Any]) -> Controller:
    from qpfinger.control.qp.qp_controller import QPController

    return QPController.from_recipe(recipe)


CONTROLLER_FAMILIES: dict[str, Callable[[dict[str, Any]], Controller]] = {
    "paper_proportional": _paper,
    "qp": _qp,
}


def load_formulation(path: str | Path) -> dict[str, Any]:
    """Read a recipe TOML (a path, or a file name inside ``formulations/``).

    Raises:
        DataFileError: missing file.
        ConfigError: malformed TOML or no valid ``controller`` key.
    """
    p = resolve_user_path(path, "formulations")
    recipe = read_toml(p, "formulation")
    family = recipe.get("controller")
    if family not in CONTROLLER_FAMILIES:
        raise ConfigError(
            f"formulation {p}: 'controller' must be one of {', '.join(CONTROLLER_FAMILIES)}, "
            f"got {family!r}"
        )
    recipe.setdefault("name", p.stem)
    recipe["_path"] = str(p)
    return recipe


def build_controller(recipe: dict[str, Any] | str | Path) -> Controller:
    """Build the controller of a recipe (a dict, or a path/name of a recipe file)."""
    r = load_formulation(recipe) if isinstance(recipe, (str, Path)) else dict(recipe)
    family = r.get("controller")
    if family not in CONTROLLER_FAMILIES:
        raise UnknownNameError("controller family", family, CONTROLLER_FAMILIES)
    r.pop("_path", None)
    return CONTROLLER_FAMILIES[str(family)](r)


def default_formulations() -> list[Path]:
    """Every recipe shipped in ``formulations/``, sorted by name."""
    paths = sorted(data_dir("formulations").glob("*.toml"))
    if not paths:
        raise DataFileError("no formulation recipes found in formulations/")
    return paths
