"""The interface every controller implements: ``Observation -> Command``.

The same interface serves the paper's proportional law, every QP formulation, and would serve
a real hand: the runner does not care where the observation came from.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from qpfinger.types import Command, FingerLimits, FloatArray, Observation


class Controller(ABC):
    """Base class of the finger controllers.

    Subclasses implement :meth:`compute`; :meth:`reset` clears per-episode state (integrators,
    warm starts, the first stable direction). ``name`` identifies the formulation in reports.
    """

    name: str = "controller"

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget per-episode state. Called by the runner before each episode."""

    @abstractmethod
    def compute(self, obs: Observation) -> Command:
        """Return the joint torques of ``obs.finger`` for this tick.

        Implementations must return finite torques within ``obs.limits.tau_max``; use
        :func:`safe_torque` as the last step.
        """

    def describe(self) -> dict[str, Any]:
        """Parameters of the controller, for reports."""
        return {"name": self.name}


def safe_torque(tau: FloatArray, limits: FingerLimits) -> tuple[FloatArray, bool]:
    """Clip torques to ``[-tau_max, tau_max]`` and replace non-finite entries by 0.

    A torque vector of the wrong shape becomes zeros; a non-finite or non-positive limit
    allows no torque on its joint. The result is always finite and within the limits.

    Returns:
        (tau_safe, was_modified): ``was_modified`` is True when any entry was clipped or
        replaced, so callers can record it.
    """
    # plain floats: a finger has 4 joints, and numpy's per-call cost would dominate this check,
    # which runs at every tick of every controller
    limit_values = np.asarray(limits.tau_max, dtype=float).reshape(-1).tolist()
    lim = [x if 0.0 < x < math.inf else 0.0 for x in limit_values]  # a bad limit allows nothing
    try:
        t = np.asarray(tau, dtype=float).reshape(-1).tolist()
    except (TypeError, ValueError):
        return np.zeros(len(lim)), True
    if len(t) != len(lim):
        return np.zeros(len(lim)), True
    out: list[float] = []
    modified = False
    for x, m in zip(t, lim, strict=True):
        if not -math.inf < x < math.inf:  # NaN fails the comparison
            out.append(0.0)
            modified = True
        elif x > m:
            out.append(m)
            modified = True
        elif x < -m:
            out.append(-m)
            modified = True
        else:
            out.append(x)
    return np.array(out), modified
