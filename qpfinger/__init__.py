"""qpfinger: tactile fingertip contact-force DIRECTION control for the Allegro hand with Xela
uSkin fingertips, in MuJoCo (the paper's proportional law and a per-tick QP).

The package root is the public facade for scripts, not a layer of the library: it names what
a user calls and imports each name from its own module on first use (PEP 562 ``__getattr__``),
so that ``import qpfinger`` stays fast and loads none of mujoco, pinocchio, numba or
matplotlib. The layers below it (core, hand, tactile, ..., experiments) never import it::

    import qpfinger

    suite = qpfinger.load_suite("default.toml")             # sim/suites/default.toml
    controller = qpfinger.build_controller("qp_direction.toml")
    log = qpfinger.run_episode(suite.get("index_flat_pad"), controller)
    m = qpfinger.episode_metrics(log)
    qpfinger.paper_figure(log, "index_flat_pad.png")

The exceptions (:class:`QPFingerError` and its subclasses) are plain classes of
:mod:`qpfinger.exceptions`, imported eagerly; ``qpfinger.__version__`` is the installed
package's version (its metadata).
"""

from __future__ import annotations

import importlib
from typing import Any

from qpfinger.exceptions import (
    CalibrationError,
    ConfigError,
    DataFileError,
    EpisodeError,
    HardwareError,
    InputError,
    ModelError,
    NoSolutionFound,
    OutputPathError,
    QPFingerError,
    SolverError,
    UnknownNameError,
)

_LAZY: dict[str, str] = {
    "load_suite": "qpfinger.scenario",
    "Scenario": "qpfinger.scenario",
    "Suite": "qpfinger.scenario",
    "build_controller": "qpfinger.control.factory",
    "load_recipe": "qpfinger.control.recipe",
    "run_episode": "qpfinger.simulation.runner",
    "EpisodeLog": "qpfinger.simulation.episode_log",
    "episode_metrics": "qpfinger.experiments.metrics",
    "EpisodeMetrics": "qpfinger.experiments.metrics",
    "paper_figure": "qpfinger.experiments.plots",
}
"""Public name -> the module that defines it (imported on first access)."""

__all__ = [
    "CalibrationError",
    "ConfigError",
    "DataFileError",
    "EpisodeError",
    "EpisodeLog",
    "EpisodeMetrics",
    "HardwareError",
    "InputError",
    "ModelError",
    "NoSolutionFound",
    "OutputPathError",
    "QPFingerError",
    "Scenario",
    "SolverError",
    "Suite",
    "UnknownNameError",
    "__version__",
    "build_controller",
    "episode_metrics",
    "load_recipe",
    "load_suite",
    "paper_figure",
    "run_episode",
]


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("qpfinger")
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str) -> Any:
    """Import a public name from its module on first access, and keep it here."""
    if name == "__version__":
        value: Any = _version()
    elif name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    else:
        raise AttributeError(
            f"module 'qpfinger' has no attribute {name!r}; public names: {', '.join(__all__)}"
        )
    globals()[name] = value  # the next access is a plain attribute lookup
    return value


def __dir__() -> list[str]:
    """The public names only (not this module's own imports: ``importlib``, ``Any``)."""
    return sorted(__all__)
