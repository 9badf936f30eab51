"""The last check between a controller and the motors: finite torques within the limits."""

from __future__ import annotations

from typing import Literal

import numpy as np

from qpfinger.control.controller import safe_torque
from qpfinger.types import FingerLimits, FloatArray

Verdict = Literal["ok", "clipped", "nonfinite"]


def guard_torques(
    tau: object, limits: FingerLimits, fallback: FloatArray
) -> tuple[FloatArray, Verdict]:
    """The torques to send for a controller's command ``tau`` [N m].

    A command that is not a finite vector of the finger's joint torques (a non-finite entry,
    another length, not numbers) is replaced by ``fallback`` (e.g. gravity compensation)
    clipped to the limits; an out-of-limit one is clipped
    (:func:`~qpfinger.control.safe_torque`). The result is always finite and within
    ``limits.tau_max``, whatever the controller (or the fallback) holds.

    Returns:
        (torques, verdict): ``"ok"``, ``"clipped"`` or ``"nonfinite"`` (the fallback was sent).
    """
    safe, modified = safe_torque(tau, limits)  # type: ignore[arg-type]
    if not modified:  # safe_torque modifies every non-finite entry and every bad shape
        return safe, "ok"
    try:
        arr = np.asarray(tau, dtype=float).reshape(-1)
        usable = arr.shape == safe.shape and bool(np.all(np.isfinite(arr)))
    except (TypeError, ValueError):
        usable = False
    if not usable:
        return safe_torque(fallback, limits)[0], "nonfinite"
    return safe, "clipped"
