"""The interface every controller implements: ``Observation -> Command``.

The same interface serves the paper's proportional law, every QP formulation, and would serve
a real hand: the runner does not care where the observation came from.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from qpfinger.jit import kernel
from qpfinger.types import Command, FingerLimits, FloatArray, Observation


class Controller(ABC):
    """Base class of the finger controllers.

    Subclasses implement :meth:`compute`; :meth:`reset` clears per-episode state (integrators,
    warm starts, the first stable direction). ``name`` identifies the formulation in reports.
    """

    name: str = "controller"

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget per-episode state. Called by the runner before each episode."""

    def configure(self, finger: str, nv: int) -> None:  # noqa: B027 - optional hook
        """Told once by the control loop which finger it drives and its joint count (the
        model's); a controller whose arrays depend on it resizes them here."""

    @abstractmethod
    def compute(self, obs: Observation) -> Command:
        """Return the joint torques of ``obs.finger`` for this tick.

        Implementations must return finite torques within ``obs.limits.tau_max``; use
        :func:`safe_torque` as the last step.
        """

    def describe(self) -> dict[str, Any]:
        """Parameters of the controller, for reports."""
        return {"name": self.name}


@kernel
def _clip_torques(tau: FloatArray, tau_max: FloatArray, out: FloatArray) -> bool:
    """out = tau clipped to [-m, m] per joint, 0 where tau is not finite; m = tau_max where it
    is finite and > 0, else 0 (a bad limit allows no torque). True when anything changed."""
    modified = False
    for i in range(tau.shape[0]):
        m = tau_max[i]
        if not 0.0 < m < math.inf:
            m = 0.0
        x = tau[i]
        if not -math.inf < x < math.inf:  # NaN fails the comparison
            out[i] = 0.0
            modified = True
        elif x > m:
            out[i] = m
            modified = True
        elif x < -m:
            out[i] = -m
            modified = True
        else:
            out[i] = x
    return modified


def safe_torque(tau: FloatArray, limits: FingerLimits) -> tuple[FloatArray, bool]:
    """Clip torques to ``[-tau_max, tau_max]`` and replace non-finite entries by 0.

    A torque vector of the wrong shape becomes zeros; a non-finite or non-positive limit
    allows no torque on its joint. The result is always finite and within the limits.

    Returns:
        (tau_safe, was_modified): ``was_modified`` is True when any entry was clipped or
        replaced, so callers can record it.
    """
    lim = limits.tau_max
    if not (type(lim) is np.ndarray and lim.dtype == np.float64 and lim.ndim == 1):
        lim = np.asarray(lim, dtype=float).reshape(-1)
    n = lim.shape[0]
    if not (type(tau) is np.ndarray and tau.dtype == np.float64 and tau.shape == lim.shape):
        try:
            tau = np.asarray(tau, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return np.zeros(n), True
        if tau.shape != lim.shape:
            return np.zeros(n), True
    out = np.empty(n)
    return out, bool(_clip_torques(tau, lim, out))
