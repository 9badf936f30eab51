"""The desired force direction of a scenario, fixed when the contact first becomes stable."""

from __future__ import annotations

import numpy as np

from qpfinger.exceptions import EpisodeError
from qpfinger.geometry import any_perpendicular, axis_angle_to_matrix, unit
from qpfinger.scenario.schema import Scenario
from qpfinger.types import ContactEstimate, FloatArray


def desired_direction(scenario: Scenario, contact: ContactEstimate, R_WE: FloatArray) -> FloatArray:
    """f_d of the scenario (see :class:`~qpfinger.scenario.schema.TargetConfig`), from the
    first stable contact estimate and the fingertip orientation at that moment.

    ``world``: the given direction. ``relative``/``normal``: the first stable MEASURED force
    direction / the estimated contact normal, rotated by ``angle`` about ``axis`` (an axis of
    {E}, or a vector in {W}) made perpendicular to it (any perpendicular when the axis is
    parallel to it).

    Raises:
        EpisodeError: a world target without a direction.
        InputError: a zero or non-finite direction, normal or measured force.
    """
    tg = scenario.target
    if tg.frame == "world":
        if tg.direction is None:
            raise EpisodeError(
                f"scenario {scenario.name}: target.frame = 'world' needs target.direction"
            )
        return unit(np.asarray(tg.direction, dtype=float), "target.direction")
    if tg.frame == "normal":
        u = unit(contact.normal_W, "estimated contact normal")
    else:
        u = unit(contact.force_W, "first stable measured force")
    if isinstance(tg.axis, str):
        axis = R_WE[:, "xyz".index(tg.axis[-1])]
    else:
        axis = np.asarray(tg.axis, dtype=float)
    axis = axis - (axis @ u) * u
    if np.linalg.norm(axis) < 1e-6:
        axis = any_perpendicular(u)
    return axis_angle_to_matrix(axis, tg.angle) @ u
