"""The contact force fused from the joints and the taxels, each with its uncertainty.

Two measurements of the force f [N] the fingertip presses on the world ({W}):

- the joints: the momentum observer's external torque r (the world's force on the finger
  through J_v^T, less the identified constant the model misses), so that
  -r = J_v^T f + e_tau, e_tau ~ N(0, diag(sigma_tau^2)); sigma_tau per joint from the friction
  identification (the Coulomb friction a sticking joint may hold, the fit's residual) and the
  model. Its information about f is I_j = J_v W J_v^T (W = diag(1/sigma_tau^2)), singular in
  the directions where J_v^T loses rank (the joints are blind there);
- the taxels: the estimator's force f_t with the covariance
  S_t = s_0^2 I + (s_rel |f_t|)^2 I + (k_edge e |f_t|)^2 u u^T, u = f_t / |f_t|, e the edge
  share: a contact whose load lies partly beside the array reads low along its own direction,
  by an amount the sensor cannot see (``k_edge`` scales it), while its direction stays good.

The fused estimate is the information-weighted mean

    f = (I_j + S_t^-1)^-1 (J_v W (-r) + S_t^-1 f_t),   cov f = (I_j + S_t^-1)^-1,

which needs no inverse of I_j: where the joints are blind the taxels alone set f, where the
taxels see part of the contact the joints set its magnitude. ``joint_share`` is the joints'
part of the information along the contact normal (0: taxels only, 1: joints only).

The two sources are checked against each other in joint-torque space: with
e = -r - J_v^T f_t and its covariance C = W^-1 + J_v^T S_t J_v, chi2 = e^T C^-1 e has n degrees
of freedom; above ``gate`` the sources disagree beyond their uncertainties (a collision
elsewhere on the finger, a model far from the hand): the fused estimate then falls back on
the taxels alone and says so (``agree`` False).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FloatArray


@dataclass(frozen=True)
class FusedForce:
    """One tick's fused contact force.

    Attributes:
        force_W: the fused force [N] (the taxels' own when the sources disagree).
        covariance: (3, 3) its covariance [N^2].
        joint_force_W: the joints' least-squares force [N] (a pseudo-inverse where J_v^T
            loses rank: only its seen part is meaningful).
        joint_share: the joints' share of the information along the normal [-].
        chi2: the sources' disagreement statistic (n degrees of freedom).
        agree: chi2 within the gate.
    """

    force_W: FloatArray
    covariance: FloatArray
    joint_force_W: FloatArray
    joint_share: float
    chi2: float
    agree: bool


class ForceFusion:
    """Fusion of the joints' and the taxels' contact force (see the module docstring).

    Args:
        sigma_0: the taxels' absolute uncertainty [N].
        sigma_rel: their relative uncertainty from the calibration [-] (0.05: the fitted
            calibrations' few-degree direction error).
        k_edge: the magnitude uncertainty per unit of edge share [-].
        gate: chi2 above which the sources disagree (18.5: 0.1 % for 4 degrees of freedom).
    """

    def __init__(
        self, sigma_0: float = 0.01, sigma_rel: float = 0.05, k_edge: float = 1.0,
        gate: float = 18.5,
    ) -> None:  # fmt: skip
        vals = (sigma_0, sigma_rel, k_edge, gate)
        if not all(math.isfinite(x) for x in vals) or sigma_0 <= 0 or sigma_rel < 0 or k_edge < 0 \
                or gate <= 0:  # fmt: skip
            raise InputError(
                "ForceFusion needs sigma_0 > 0 [N], sigma_rel >= 0, k_edge >= 0, gate > 0; got "
                f"{vals}"
            )
        self.sigma_0 = float(sigma_0)
        self.sigma_rel = float(sigma_rel)
        self.k_edge = float(k_edge)
        self.gate = float(gate)

    def tactile_covariance(self, force_W: FloatArray, edge_share: float) -> FloatArray:
        """S_t [N^2] of a tactile force (module docstring)."""
        f = np.asarray(force_W, dtype=float)
        mag = float(np.linalg.norm(f))
        iso = self.sigma_0**2 + (self.sigma_rel * mag) ** 2
        S = iso * np.eye(3)
        if mag > 0.0:
            u = f / mag
            S += (self.k_edge * min(max(edge_share, 0.0), 1.0) * mag) ** 2 * np.outer(u, u)
        return S

    def fuse(
        self,
        J_v: FloatArray,
        external_torque: FloatArray,
        sigma_tau: FloatArray,
        force_W: FloatArray,
        edge_share: float,
        normal_W: FloatArray,
    ) -> FusedForce:
        """The fused force of one tick.

        Args:
            J_v: (3, n) contact point Jacobian.
            external_torque: (n,) r, the world's torque on the finger [N m] (bias removed).
            sigma_tau: (n,) its uncertainty per joint [N m] (> 0).
            force_W: the taxels' force [N] (in newtons: a calibrated estimate).
            edge_share: the taxels' edge share [-].
            normal_W: the contact normal (for ``joint_share``).
        """
        J = np.asarray(J_v, dtype=float)
        sig = np.asarray(sigma_tau, dtype=float)
        if not (np.all(np.isfinite(sig)) and np.all(sig > 0)):
            raise InputError(f"sigma_tau must be finite and > 0 [N m], got {sigma_tau!r}")
        w = 1.0 / (sig * sig)
        tau_press = -np.asarray(external_torque, dtype=float)
        f_t = np.asarray(force_W, dtype=float)
        S_t = self.tactile_covariance(f_t, edge_share)
        I_t = np.linalg.inv(S_t)
        JW = J * w[None, :]
        I_j = JW @ J.T
        info = I_j + I_t
        cov = np.linalg.inv(info)
        fused = cov @ (JW @ tau_press + I_t @ f_t)
        # the joints' own force: a pseudo-inverse (the blind directions get zero)
        f_j = np.linalg.lstsq(J.T, tau_press, rcond=1e-6)[0]
        e = tau_press - J.T @ f_t
        C = np.diag(1.0 / w) + J.T @ S_t @ J
        chi2 = float(e @ np.linalg.solve(C, e))
        agree = chi2 <= self.gate
        n = np.asarray(normal_W, dtype=float)
        n = n / float(np.linalg.norm(n))
        share = float(n @ cov @ I_j @ n)
        if not agree:
            return FusedForce(f_t.copy(), S_t, f_j, 0.0, chi2, False)
        return FusedForce(fused, cov, f_j, min(max(share, 0.0), 1.0), chi2, True)
