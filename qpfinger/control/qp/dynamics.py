"""Equation of motion of a chain of joints in contact, as an equality constraint."""

from __future__ import annotations

from typing import ClassVar

from qpfinger.control.qp.base import Constraint, Kind, Scope
from qpfinger.control.qp.chain import Chain
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def dynamics_rows(
    M: FloatArray, h: FloatArray, bias: FloatArray, J_qdd: FloatArray, r: FloatArray
) -> None:
    """M (nv, nv) on the chain's qdd and -(h - bias) on the right-hand side [N m]."""
    nv = M.shape[0]
    for i in range(nv):
        for j in range(nv):
            J_qdd[i, j] = M[i, j]
        r[i] = bias[i] - h[i]


class DynamicsConstraint(Constraint):
    """Rigid-body dynamics of a chain with its contact forces:

        M qdd + h - b = tau - sum_k J_k^T f_k,

    b the joint torques the model misses (the chain's ``torque_bias``, estimated in free
    motion; zero without an estimate),

    ``f_k`` the force of contact k's fingertip on the object, so the object pushes the chain
    with ``-f_k`` at the contact point, whose linear Jacobian is ``J_k`` (the contact's
    ``kinematics.J_v``, taken at the estimated contact). Written as ``nv`` equality rows over
    the chain's qdd, its tau and the force of each of its contacts:

        [ M | -I | J_1^T ... J_p^T ] = -(h - b),

    with M (nv, nv) [kg m^2], J_k (3, nv) [m], h (nv,) [N m] (Coriolis, centrifugal and
    gravity torques). Each contact writes its own term J_k^T
    (:meth:`~qpfinger.control.qp.FingertipContact.write_dynamics_term`).

    Args:
        chain: the chain (its contacts are the ones registered on it when the formulation is
            built).
    """

    name: ClassVar[str] = "dynamics"
    kind: ClassVar[Kind] = "equality"
    scope: ClassVar[Scope] = "chain"

    def __init__(self, chain: Chain) -> None:
        super().__init__(chain.nv)
        self.chain = chain
        self.contacts = tuple(chain.contacts)

    def variables(self) -> tuple[str, ...]:
        """The chain's qdd and tau, then the force of each of its contacts."""
        return (self.chain.qdd, self.chain.tau, *(c.force for c in self.contacts))

    def initialize(self) -> None:
        """Write the constant ``-I`` on the tau columns."""
        J_tau = self.out[1]
        for i in range(self.dim):
            J_tau[i, i] = -1.0

    def compute(self) -> None:
        """Write ``M``, each contact's ``J_k^T`` and ``-h``."""
        k = self.chain.kinematics
        assert k is not None
        out = self.out
        dynamics_rows(k.M, k.h, self.chain.torque_bias, out[0], out[-1])
        for i, c in enumerate(self.contacts):
            c.write_dynamics_term(out[2 + i])
