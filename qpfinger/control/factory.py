"""The controllers that formulation recipes build.

A recipe's ``controller`` key chooses the family: ``"paper_proportional"`` (the baseline) or
``"qp"`` (a QP formulation); the rest of the recipe is the family's parameters, checked by the
family's own validator. Recipes are read by :func:`qpfinger.control.recipe.load_recipe`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from qpfinger.control.controller import Controller
from qpfinger.control.plugins import PLUGIN_KEY, import_plugins
from qpfinger.control.recipe import load_recipe, strip_meta
from qpfinger.exceptions import DataFileError, UnknownNameError
from qpfinger.resources import data_dir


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


def build_controller(recipe: Mapping[str, Any] | str | Path) -> Controller:
    """Build the controller of a recipe (a dict, or a path/name of a recipe file).

    The recipe's ``plugins`` (:mod:`qpfinger.control.plugins`) are imported first.

    Raises:
        UnknownNameError: the ``controller`` family is not one of :data:`CONTROLLER_FAMILIES`.
        ConfigError, DataFileError: see :func:`~qpfinger.control.recipe.load_recipe` and the
            family's validator.
    """
    r = load_recipe(recipe) if isinstance(recipe, (str, Path)) else dict(recipe)
    import_plugins(r.pop(PLUGIN_KEY, []))  # the user's blocks, in this process too
    family = r.get("controller")
    if family not in CONTROLLER_FAMILIES:
        raise UnknownNameError("controller family", family, CONTROLLER_FAMILIES)
    return CONTROLLER_FAMILIES[str(family)](strip_meta(r))


def default_formulations() -> list[Path]:
    """Every recipe shipped in ``formulations/``, sorted by name."""
    paths = sorted(data_dir("formulations").glob("*.toml"))
    if not paths:
        raise DataFileError("no formulation recipes found in formulations/")
    return paths
