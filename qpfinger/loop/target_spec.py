"""The desired force direction as data: a :class:`TargetSpec` and its rule.

The rule fixes f_d the first time a contact is stable (:meth:`TargetSpec.desired_direction`):

* ``world``: f_d = ``direction`` (unit);
* ``relative``: the first stable MEASURED force direction u = f_W / |f_W|, rotated by
  ``angle`` about ``axis``;
* ``normal``: the same rotation of the first stable ESTIMATED contact normal u = n_W (so
  ``angle`` is the target's angle from the normal, which decides whether it lies in the
  friction cone).

``axis`` is an axis of the fingertip frame {E} at that moment (``tip_x``, ``tip_y``,
``tip_z``: a column of R_WE) or a vector in {W}; it is made perpendicular to u, a = axis -
(axis . u) u (any perpendicular when it is parallel to u), and f_d = Rot(a, angle) u (Rodrigues,
:func:`~qpfinger.geometry.axis_angle_to_matrix`). The scenario's ``[target]`` table is one
source of a spec (the simulation converts it); a real hand's task is another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.geometry import any_perpendicular, axis_angle_to_matrix, unit
from qpfinger.types import ContactEstimate, FloatArray

TARGET_FRAMES: tuple[str, ...] = ("relative", "normal", "world")
"""The valid values of :attr:`TargetSpec.frame`."""
TIP_AXES: tuple[str, ...] = ("tip_x", "tip_y", "tip_z")
"""The named axes of :attr:`TargetSpec.axis` (axes of {E})."""


@dataclass(frozen=True)
class TargetSpec:
    """What one finger is asked to do (see the module docstring).

    Attributes:
        frame: ``relative``, ``normal`` or ``world``.
        angle: rotation of the first stable direction [rad], sign about +axis.
        axis: ``tip_x``/``tip_y``/``tip_z`` or a 3-vector in {W}.
        direction: the desired direction in {W} for ``frame = "world"``.
        normal_force: desired normal force [N].
    """

    frame: Literal["relative", "normal", "world"] = "relative"
    angle: float = 0.3
    axis: str | tuple[float, float, float] = "tip_y"
    direction: tuple[float, float, float] | None = None
    normal_force: float = 0.5

    def __post_init__(self) -> None:
        if self.frame not in TARGET_FRAMES:
            raise InputError(
                f"target frame {self.frame!r} is unknown; valid: {', '.join(TARGET_FRAMES)}"
            )
        if not (math.isfinite(self.angle) and abs(self.angle) <= math.pi / 2 + 1e-12):
            raise InputError(
                f"target angle must be finite and within +-pi/2 [rad], got {self.angle!r}"
            )
        if isinstance(self.axis, str):
            if self.axis not in TIP_AXES:
                raise InputError(f"target axis {self.axis!r} is unknown; valid: "
                                 f"{', '.join(TIP_AXES)} or a 3-vector in {{W}}")  # fmt: skip
        else:
            a = np.asarray(self.axis, dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise InputError(f"target axis must be one of {', '.join(TIP_AXES)} or a finite "
                                 f"3-vector, got {self.axis!r}")  # fmt: skip
        if self.frame == "world":
            d = None if self.direction is None else np.asarray(self.direction, dtype=float)
            if d is None or d.shape != (3,) or not (np.all(np.isfinite(d)) and d @ d > 0.0):
                raise InputError(
                    "target frame 'world' needs a finite non-zero direction (3-vector in {W}), "
                    f"got {self.direction!r}"
                )
        if not (math.isfinite(self.normal_force) and self.normal_force > 0.0):
            raise InputError(
                f"target normal_force must be finite and > 0 [N], got {self.normal_force!r}"
            )

    @property
    def needs_measured_force(self) -> bool:
        """The rule reads the measured force (``relative``; ``normal`` reads the normal): it
        waits for a contact whose estimated force is non-zero."""
        return self.frame != "world"

    def desired_direction(self, contact: ContactEstimate, R_WE: FloatArray) -> FloatArray:
        """f_d (unit, {W}) from the first stable contact estimate and the fingertip
        orientation R_WE at that moment (see the module docstring).

        Raises:
            InputError: a zero or non-finite normal or measured force.
        """
        if self.frame == "world":
            return unit(np.asarray(self.direction, dtype=float), "target.direction")
        if self.frame == "normal":
            u = unit(contact.normal_W, "estimated contact normal")
        else:
            u = unit(contact.force_W, "first stable measured force")
        if isinstance(self.axis, str):
            axis = R_WE[:, "xyz".index(self.axis[-1])]
        else:
            axis = np.asarray(self.axis, dtype=float)
        axis = axis - (axis @ u) * u
        if np.linalg.norm(axis) < 1e-6:
            axis = any_perpendicular(u)
        return axis_angle_to_matrix(axis, self.angle) @ u
