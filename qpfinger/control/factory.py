"""The controllers that formulation recipes build.

A recipe's ``controller`` key chooses the family: ``"paper_proportional"`` (the baseline) or
``"qp"`` (a QP formulation) for one finger, ``"qp_grasp"`` (the whole-hand grasp QP) for
several; the rest of the recipe is the family's parameters, checked by the family's own
validator. Recipes are read by :func:`qpfinger.control.recipe.load_recipe`. On a grasp,
:func:`build_grasp_controller` runs a one-finger family on each finger independently (the
per-finger baseline).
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


GRASP_FAMILIES = ("qp_grasp",)
"""The families whose controllers hold an object with several fingers in one controller."""
GRASP_BASELINES = ("paper_proportional",)
"""The one-finger families a grasp comparison runs finger by finger by default."""


def recipe_family(path: str | Path) -> str:
    """The ``controller`` family a recipe file names."""
    return str(load_recipe(path).get("controller"))


def default_formulations(grasp: bool = False) -> list[Path]:
    """The recipes shipped in ``formulations/``, sorted by name: those of one finger, or with
    ``grasp`` those a grasp comparison runs (the grasp families and the per-finger
    baselines, :data:`GRASP_BASELINES`)."""
    paths = sorted(data_dir("formulations").glob("*.toml"))
    if not paths:
        raise DataFileError("no formulation recipes found in formulations/")
    families = {p: recipe_family(p) for p in paths}
    if grasp:
        return [p for p in paths if families[p] in (*GRASP_FAMILIES, *GRASP_BASELINES)]
    return [p for p in paths if families[p] in CONTROLLER_FAMILIES]


def build_grasp_controller(recipe: Mapping[str, Any] | str | Path, fingers: Any) -> Any:
    """The controller of a grasp of ``fingers``: a :class:`~qpfinger.control.qp.HandQPController`
    for a grasp family, else a dict finger -> one controller of the recipe each (the
    per-finger baseline).

    Raises:
        UnknownNameError: an unknown family. ConfigError: see the family's validator.
    """
    r = load_recipe(recipe) if isinstance(recipe, (str, Path)) else dict(recipe)
    family = r.get("controller")
    if family in GRASP_FAMILIES:
        from qpfinger.control.qp.hand_qp_controller import HandQPController

        return HandQPController.from_recipe(strip_meta(r), list(fingers))
    if family not in CONTROLLER_FAMILIES:
        raise UnknownNameError("controller family", family, [*CONTROLLER_FAMILIES, *GRASP_FAMILIES])
    return {f: CONTROLLER_FAMILIES[str(family)](strip_meta(r)) for f in fingers}
