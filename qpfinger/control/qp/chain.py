"""A chain of controlled joints (a finger) and its dynamics at the current tick, and what a
contact on it offers its blocks (:class:`ContactLike`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FingerKinematics, FingerLimits, FloatArray

if TYPE_CHECKING:
    from qpfinger.control.qp.base import Block
    from qpfinger.geometry import Vec3


class PyramidLike(Protocol):
    """What a contact's blocks read of its friction pyramid (implemented by
    :class:`~qpfinger.control.qp.FrictionPyramid`)."""

    @property
    def margin(self) -> float:
        """Safety margin subtracted from the friction estimate [-]."""
        ...

    @property
    def headroom(self) -> float:
        """Ratio by which the model's force may leave the estimated cone [-]."""
        ...

    @property
    def cos_half(self) -> float:
        """cos(pi/N) [-]."""
        ...

    @property
    def facet_table(self) -> FloatArray:
        """The facets' (cos, sin) table the kernels read."""
        ...


_F64 = np.dtype(np.float64)
_VEC3 = (3,)
_MAT3 = (3, 3)


class ContactLike(Protocol):
    """What the blocks of a contact read (implemented by
    :class:`~qpfinger.control.qp.FingertipContact`; see its attributes)."""

    name: str
    chain: Chain
    normal: FloatArray
    tangents: FloatArray
    ratio: FloatArray
    ratio_offset: FloatArray
    theta: float
    axis: FloatArray
    orientation: FloatArray
    friction: float
    normal_force: float
    normal_force_target: float
    target: Vec3
    basis: tuple[Vec3, Vec3, Vec3]

    @property
    def anchor(self) -> FloatArray:
        """(3,) the pivot anchor p_c0 in {W} [m] (writable in place)."""
        ...

    @property
    def pyramid(self) -> PyramidLike:
        """The contact's friction pyramid."""
        ...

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


class FormulationContact(Protocol):
    """What a :class:`~qpfinger.control.qp.Formulation` needs of a contact (implemented by
    :class:`~qpfinger.control.qp.FingertipContact`): its name, its chain, its force
    variable, and where its blocks register (:meth:`attach`)."""

    name: str
    chain: Chain

    @property
    def force(self) -> str:
        """Name of the contact's force variable."""
        ...

    def attach(self, block: Block) -> None:
        """Register one of the contact's blocks."""
        ...


ContactFactory = Callable[[str, "Chain"], FormulationContact]
"""What makes a contact of a formulation: (contact name, its chain) -> the contact, which
registers itself on the chain (a contact class such as
:class:`~qpfinger.control.qp.FingertipContact`, or any callable; see
:func:`~qpfinger.control.qp.register_contact_type`)."""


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
        torque_bias: (nv,) the joint torques the model misses [N m] (zero without an
            estimate).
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
        self.torque_bias = np.zeros(self.nv)
        self._shapes = ((self.nv, self.nv), (self.nv,), (3, self.nv))

    @property
    def qdd(self) -> str:
        """Name of its joint-acceleration variable."""
        return f"qdd:{self.name}"

    @property
    def tau(self) -> str:
        """Name of its torque variable."""
        return f"tau:{self.name}"

    def update(
        self,
        kinematics: FingerKinematics,
        limits: FingerLimits,
        torque_bias: FloatArray | None = None,
    ) -> None:
        """This tick's dynamics and limits (the limits are checked when they change: pass the
        same :class:`~qpfinger.types.FingerLimits` object at every tick), and the joint torques
        the model misses (``torque_bias`` [N m]: the dynamics then ask
        tau = M qdd + h - bias + J^T f; None or a malformed bias: zero).

        Raises:
            InputError: an array is not a float64 array of the shape of a chain of ``nv``
                joints (nothing is kept then).
        """
        k = kinematics
        nd, f64 = np.ndarray, _F64
        M, h, J_v, J_w, dJv, dJw = k.M, k.h, k.J_v, k.J_w, k.dJv_v, k.dJw_v
        q, v, p, R = k.q, k.v, k.p_point, k.R_WE
        # float64 arrays of the right shapes only: any other type would make numba compile
        # for it, any other shape would make the kernels read or write past the arrays.
        # One expression of plain comparisons: this runs at every tick.
        square, joints, jacobian = self._shapes
        if not (
            type(M) is nd and type(h) is nd and type(J_v) is nd and type(J_w) is nd
            and type(dJv) is nd and type(dJw) is nd and type(q) is nd and type(v) is nd
            and type(p) is nd and type(R) is nd
            and M.dtype is f64 and h.dtype is f64 and J_v.dtype is f64 and J_w.dtype is f64
            and dJv.dtype is f64 and dJw.dtype is f64 and q.dtype is f64 and v.dtype is f64
            and p.dtype is f64 and R.dtype is f64
            and M.shape == square and h.shape == joints and J_v.shape == jacobian
            and J_w.shape == jacobian and dJv.shape == _VEC3 and dJw.shape == _VEC3
            and q.shape == joints and v.shape == joints and p.shape == _VEC3
            and R.shape == _MAT3
        ):  # fmt: skip
            raise InputError(self._shape_message())
        changed = limits is not self.limits
        if changed:
            for a in (limits.tau_max, limits.q_min, limits.q_max, limits.v_max):
                if type(a) is not nd or a.dtype is not f64 or a.shape != joints:
                    raise InputError(self._shape_message())
        self.limits_changed = changed
        self.kinematics = kinematics
        self.limits = limits
        b = torque_bias
        if b is None:
            self.torque_bias[:] = 0.0
        elif type(b) is nd and b.dtype is f64 and b.shape == joints and b.dot(b) < 1.0:
            self.torque_bias[:] = b  # (finite and below 1 N m: a bias, not garbage)
        else:
            self.torque_bias[:] = 0.0

    def _shape_message(self) -> str:
        n = self.nv
        return (
            f"chain {self.name!r}: the tick's kinematics and limits do not have the shapes of "
            f"a chain of {n} joints (float64 arrays: M ({n}, {n}), J_v and J_w (3, {n}), q, v, "
            f"h and the limits ({n},), dJv_v, dJw_v and p_point (3,), R_WE (3, 3))"
        )
