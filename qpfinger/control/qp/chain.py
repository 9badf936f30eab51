"""A chain of controlled joints (a finger) and its dynamics at the current tick, and what a
contact on it offers its blocks (:class:`ContactLike`)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.jit import kernel
from qpfinger.types import FingerKinematics, FingerLimits, FloatArray

_F64 = np.dtype(np.float64)


_KINEMATICS_NDIM = (2, 1, 2, 2, 1, 1, 1, 1, 1, 2)
"""Dimensions of (M, h, J_v, J_w, dJv_v, dJw_v, q, v, p_point, R_WE)."""


@kernel
def _kinematics_shapes_ok(
    nv: int, M: FloatArray, h: FloatArray, J_v: FloatArray, J_w: FloatArray,
    dJv_v: FloatArray, dJw_v: FloatArray, q: FloatArray, v: FloatArray, p_point: FloatArray,
    R_WE: FloatArray,
) -> bool:  # fmt: skip
    """True when the kinematic arrays have the shapes the compiled blocks index for ``nv``
    joints (the kernels do not check bounds: a wrong shape must not reach them)."""
    ok = M.shape[0] == nv and M.shape[1] == nv and J_v.shape[0] == 3 and J_v.shape[1] == nv
    ok = ok and J_w.shape[0] == 3 and J_w.shape[1] == nv and R_WE.shape[0] == 3
    ok = ok and R_WE.shape[1] == 3 and h.shape[0] == nv and q.shape[0] == nv
    ok = ok and v.shape[0] == nv and dJv_v.shape[0] == 3 and dJw_v.shape[0] == 3
    return ok and p_point.shape[0] == 3


class ContactLike(Protocol):
    """What the blocks of a contact read (implemented by
    :class:`~qpfinger.control.qp.FingertipContact`; see its attributes)."""

    name: str
    chain: Chain
    normal: FloatArray
    tangents: FloatArray
    ratio: FloatArray
    theta: float
    axis: FloatArray
    anchor: FloatArray
    orientation: FloatArray
    friction: float
    normal_force: float

    @property
    def force(self) -> str:
        """Name of the contact's force variable."""
        ...

    @property
    def kinematics(self) -> FingerKinematics:
        """The chain's terms at this tick, taken at the contact point."""
        ...

    def write_dynamics_term(self, out: FloatArray) -> None:
        """Write J_c^T into the contact's columns of its chain's dynamics rows."""
        ...


class Chain:
    """The joints of one kinematic chain of the formulation, and their terms at this tick.

    The formulation's variables ``qdd:<name>`` and ``tau:<name>`` are this chain's joint
    accelerations and torques. At every tick :meth:`update` gives it the finger's dynamics
    (:class:`~qpfinger.types.FingerKinematics`: M, h, the Jacobians at the contact point, q,
    v) and limits, which its blocks read.

    Args:
        name: the chain's name (a finger's name).
        nv: its number of joints.

    Attributes:
        kinematics, limits: the terms of the last :meth:`update` (None before it).
        contacts: the contacts on this chain (the formulation registers them).
        limits_changed: True when the last :meth:`update` brought another limits object.
    """

    def __init__(self, name: str, nv: int = 4) -> None:
        self.name = str(name)
        self.nv = int(nv)
        self.kinematics: FingerKinematics | None = None
        self.limits: FingerLimits | None = None
        self.contacts: list[ContactLike] = []
        self.limits_changed = True

    @property
    def qdd(self) -> str:
        """Name of its joint-acceleration variable."""
        return f"qdd:{self.name}"

    @property
    def tau(self) -> str:
        """Name of its torque variable."""
        return f"tau:{self.name}"

    def update(self, kinematics: FingerKinematics, limits: FingerLimits) -> None:
        """This tick's dynamics and limits (the limits are checked when they change: pass the
        same :class:`~qpfinger.types.FingerLimits` object at every tick).

        Raises:
            InputError: an array is not a float64 array of the shape of a chain of ``nv``
                joints (nothing is kept then).
        """
        k = kinematics
        arrays = (k.M, k.h, k.J_v, k.J_w, k.dJv_v, k.dJw_v, k.q, k.v, k.p_point, k.R_WE)
        # float64 arrays of the right dimensions only: any other type would make numba
        # compile for it
        for a, ndim in zip(arrays, _KINEMATICS_NDIM, strict=True):
            if type(a) is not np.ndarray or a.dtype != _F64 or a.ndim != ndim:
                raise InputError(self._shape_message())
        if not _kinematics_shapes_ok(self.nv, *arrays):
            raise InputError(self._shape_message())
        changed = limits is not self.limits
        if changed:
            shape = (self.nv,)
            for a in (limits.tau_max, limits.q_min, limits.q_max, limits.v_max):
                if type(a) is not np.ndarray or a.dtype != _F64 or a.shape != shape:
                    raise InputError(self._shape_message())
        self.limits_changed = changed
        self.kinematics = kinematics
        self.limits = limits

    def _shape_message(self) -> str:
        n = self.nv
        return (
            f"chain {self.name!r}: the tick's kinematics and limits do not have the shapes of "
            f"a chain of {n} joints (float64 arrays: M ({n}, {n}), J_v and J_w (3, {n}), q, v, "
            f"h and the limits ({n},), dJv_v, dJw_v and p_point (3,), R_WE (3, 3))"
        )

    def arrays(self) -> tuple[FloatArray, ...]:
        """(M, h, J_v, J_w, dJv_v, dJw_v, q, v, p_point, R_WE) of the last update."""
        k = self.kinematics
        assert k is not None, "Chain.update() first"
        return (k.M, k.h, k.J_v, k.J_w, k.dJv_v, k.dJw_v, k.q, k.v, k.p_point, k.R_WE)
