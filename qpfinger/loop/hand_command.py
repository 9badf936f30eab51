"""What the loop commands at one tick: torques of all 16 joints, and each finger's command."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from qpfinger.types import Command, FloatArray

Verdict = Literal["ok", "clipped", "nonfinite"]


@dataclass(slots=True)
class HandCommand:
    """The torques a world sends, and how they came about (read-only by convention: a
    slotted dataclass, cheap to build at every tick).

    Attributes:
        tau: (16,) joint torques [N m] in the project's joint order: finite and within the
            hand's limits (the safety guard's output, the held fingers' hold torques).
        commands: each controlled finger's controller command (before the guard).
        verdicts: the guard's verdict per controlled finger (``ok``, ``clipped``:
            out-of-limit torques clipped, ``nonfinite``: replaced by gravity compensation).
        applied: each controlled finger's guarded torques [N m] (its entries of ``tau``).
    """

    tau: FloatArray
    commands: Mapping[str, Command]
    verdicts: Mapping[str, Verdict]
    applied: Mapping[str, FloatArray]
