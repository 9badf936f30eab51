"""User code that recipes load: a recipe's ``plugins`` key, and the ``qpfinger.blocks``
entry-point group.

A block of one's own (docs/extending.md) must be registered before a recipe can name it. From
a script, importing the module that defines it (``@register_block``) is enough; from the
command line, where no user code runs first, a recipe names the code to import::

    controller = "qp"
    extends = "qp_direction"
    name = "qp_damped"
    plugins = ["my_blocks.py", "mypackage.blocks"]   # a file (relative to this recipe), or
                                                     # an importable module
    [tasks.tangential_damping]
    weight = 1.0e3

A file is imported under a module name of its own (``qpfinger_plugin_<stem>_<digest>``), once
per process; a dotted name with :func:`importlib.import_module` (it must be on the path: an
installed package, or ``PYTHONPATH``). ``plugins`` of the recipes a recipe extends are kept
(parents first). Every process that builds the controller imports them again, the workers of
a comparison or a sweep included, so a recipe with its plugins is all a run needs.

An installed package may instead declare its blocks in the entry-point group
:data:`ENTRY_POINT_GROUP` (``[project.entry-points."qpfinger.blocks"]`` in its
``pyproject.toml``: ``tangential_damping = "mypackage.blocks:TangentialDamping"``, or a
module); they are loaded the first time a recipe names a block that is not known.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, DataFileError

PLUGIN_KEY = "plugins"
"""The recipe key that lists the Python files and modules to import before building."""
ENTRY_POINT_GROUP = "qpfinger.blocks"
"""The entry-point group of installed packages' blocks (loaded by
:func:`qpfinger.control.qp.recipe.load_entry_points`)."""

_MODULE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def _is_file(entry: str) -> bool:
    return entry.endswith(".py") or "/" in entry or "\\" in entry


def resolve_plugins(value: Any, recipe: Path) -> list[str]:
    """A recipe's ``plugins`` as absolute file paths and module names.

    Args:
        value: the recipe's ``plugins`` value (a list of strings).
        recipe: the recipe file (relative file paths are relative to its folder).

    Raises:
        ConfigError: not a list of strings, or an entry that is neither a ``.py`` file nor a
            dotted module name.
        DataFileError: a plugin file that does not exist.
    """
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise ConfigError(
            f"recipe {recipe}: '{PLUGIN_KEY}' must be a list of Python files (.py, relative to "
            f"the recipe) or module names, got {value!r}"
        )
    out = []
    for entry in value:
        if _is_file(entry):
            p = Path(entry).expanduser()
            p = (p if p.is_absolute() else recipe.parent / p).resolve()
            if not p.is_file():
                raise DataFileError(f"recipe {recipe}: plugin file {p} does not exist")
            out.append(str(p))
        elif _MODULE_NAME.match(entry):
            out.append(entry)
        else:
            raise ConfigError(
                f"recipe {recipe}: plugin {entry!r} is neither a Python file (.py) nor a module "
                "name (dotted identifiers)"
            )
    return out


def plugin_files(plugins: Sequence[str]) -> list[str]:
    """The entries of a resolved ``plugins`` list that are files (for run manifests)."""
    return [p for p in plugins if _is_file(p)]


def import_plugins(plugins: Sequence[str]) -> None:
    """Import the resolved plugins (each once per process: a second call does nothing).

    Raises:
        ConfigError: a module that cannot be found, or a plugin that raises on import (its
            exception named).
    """
    for entry in plugins:
        try:
            if _is_file(entry):
                _import_file(Path(entry))
            else:
                importlib.import_module(entry)
        except ModuleNotFoundError as exc:
            raise ConfigError(
                f"plugin {entry!r}: {exc}; a plugin is a Python file (relative to its recipe) or "
                "a module on the Python path"
            ) from exc
        except ConfigError:
            raise
        except Exception as exc:
            raise ConfigError(
                f"plugin {entry!r} failed on import: {type(exc).__name__}: {exc}"
            ) from exc


def _import_file(path: Path) -> None:
    digest = hashlib.sha256(str(path).encode()).hexdigest()[:10]
    name = f"qpfinger_plugin_{re.sub(r'[^A-Za-z0-9_]', '_', path.stem)}_{digest}"
    if name in sys.modules:
        return
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"plugin {path} cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
