"""In-situ force estimates: the contact force from the hand's own joint torques.

Most labs with an Allegro have no force/torque sensor at the fingertip. In quasi-static
contact a finger's torques balance gravity and the contact force:

    tau_i - g(q_i) = J_c(q_i)^T f_i + b + e_i

with f_i the force of the fingertip on the object [N], J_c the linear Jacobian (3 x 4, in
{W}) of the contact point that the taxels estimate (pinocchio, :class:`qpfinger.hand.HandModel`),
b a torque bias common to all samples (the joints' torque offsets and the mean of their
friction) [N m], and e_i what remains (friction that changes sign with the direction of
motion, model errors) [N m]. A 4-joint finger gives 4 equations for the 3 unknowns of f_i:
one redundant equation per pose, along the null direction of J_c (P_i = I - J_c^T (J_c
J_c^T)^-1 J_c, rank 1). Over MANY poses those directions span the joint space, so that the
bias is identified by least squares from the redundant parts alone,

    b = (sum_i w_i P_i + lambda I)^-1 sum_i w_i P_i (tau_i - g_i),

and then each force by least squares, f_i = (J_c J_c^T)^-1 J_c (tau_i - g_i - b). Robust to
joint friction: the calibration protocol presses every level on loading and on unloading, so
that the friction torque, opposite to the motion, enters with both signs and its mean goes
into b; samples whose redundant residual |P_i (tau_i - g_i - b)| is large (a friction torque
or a motion the model does not explain) are down-weighted by Huber weights w_i
(iteratively reweighted), and their forces are flagged. lambda (``bias_ridge``) keeps b near
zero when the poses do not span the joint space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpfinger.calibration.dataset import CalibrationDataset
from qpfinger.calibration.fit import huber_weights
from qpfinger.exceptions import CalibrationError, ConfigError
from qpfinger.hand.hand_model import HandModel
from qpfinger.types import FloatArray


@dataclass(frozen=True)
class InSituSettings:
    """How the in-situ forces are estimated.

    Attributes:
        estimate_bias: estimate the common torque bias b (else b = 0).
        bias_ridge: lambda, the ridge on b [-] (relative to the mean weight).
        robust_iterations: Huber reweighting passes [-].
        huber_k: Huber threshold in robust standard deviations of the residuals [-].
        min_poses: fewer distinct poses (contact spots) are refused [-].
    """

    estimate_bias: bool = True
    bias_ridge: float = 1e-3
    robust_iterations: int = 3
    huber_k: float = 2.0
    min_poses: int = 8

    def __post_init__(self) -> None:
        if self.bias_ridge < 0 or self.huber_k <= 0 or self.robust_iterations < 0:
            raise ConfigError("in-situ bias_ridge and robust_iterations must be >= 0, huber_k > 0")


@dataclass
class InSituEstimate:
    """Forces estimated from the joint torques.

    Attributes:
        force_E: (N, 3) force of the fingertip on the object in {E} [N] (the labels of an
            in-situ calibration).
        force_W: (N, 3) the same in {W} [N].
        bias: (4,) the common torque bias b [N m].
        residual: (N,) |P_i (tau_i - g_i - b)|, the part of each sample's torques that no
            contact force explains [N m].
        weight: (N,) the final Huber weight of each sample [-].
    """

    force_E: FloatArray
    force_W: FloatArray
    bias: FloatArray
    residual: FloatArray
    weight: FloatArray


def in_situ_forces(
    data: CalibrationDataset, hand: HandModel, settings: InSituSettings | None = None
) -> InSituEstimate:
    """Estimate every sample's contact force from its joint torques (module docstring).

    Args:
        data: the data set (q, tau and the raw-count contact point of each sample).
        hand: the hand's model (the controller's: pinocchio, nominal).
        settings: estimation settings.

    Raises:
        CalibrationError: fewer distinct poses than ``min_poses``.
    """
    cfg = settings or InSituSettings()
    finger = data.finger
    n = data.n_samples
    poses = np.unique(data.spot).size
    if poses < cfg.min_poses:
        raise CalibrationError(
            f"in-situ calibration needs at least {cfg.min_poses} poses (contact spots) to "
            f"separate the torque bias from the contact forces; the data set has {poses}"
        )
    pinv = np.empty((n, 3, 4))  # (J J^T)^-1 J
    proj = np.empty((n, 4, 4))  # I - J^T (J J^T)^-1 J
    rhs = np.empty((n, 4))  # tau - g
    R = np.empty((n, 3, 3))
    zero = np.zeros(16)
    for i in range(n):
        hand.update(data.q[i], zero)
        kin = hand.finger_kinematics(finger, data.contact_E[i])
        J = kin.J_v
        A = np.linalg.solve(J @ J.T, J)
        pinv[i] = A
        proj[i] = np.eye(4) - J.T @ A
        rhs[i] = data.tau[i] - kin.g
        R[i] = kin.R_WE
    w = np.ones(n)
    bias = np.zeros(4)
    for it in range(cfg.robust_iterations + 1):
        if cfg.estimate_bias:
            M = np.einsum("i,iab->ab", w, proj) + cfg.bias_ridge * w.mean() * np.eye(4)
            v = np.einsum("i,iab,ib->a", w, proj, rhs)
            bias = np.linalg.solve(M, v)
        res = np.linalg.norm(np.einsum("iab,ib->ia", proj, rhs - bias), axis=1)
        if it == cfg.robust_iterations:
            break
        w = huber_weights(res, cfg.huber_k)
    force_W = np.einsum("iab,ib->ia", pinv, rhs - bias)
    force_E = np.einsum("iba,ib->ia", R, force_W)
    return InSituEstimate(force_E=force_E, force_W=force_W, bias=bias, residual=res, weight=w)
