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
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def _inv3(A: FloatArray, out: FloatArray) -> None:
    """out = A^-1 of a 3x3 matrix (cofactors; A symmetric positive definite here)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    inv = 1.0 / det
    out[0, 0] = c00 * inv
    out[1, 0] = c01 * inv
    out[2, 0] = c02 * inv
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) * inv
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) * inv
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) * inv
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) * inv
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) * inv
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) * inv


@kernel
def _tactile_cov(
    f: FloatArray, edge: float, s0: float, s_rel: float, k_edge: float, S: FloatArray
) -> None:
    """S = (s0^2 + (s_rel |f|)^2) I + (k_edge edge |f|)^2 u u^T, u = f / |f|."""
    mag2 = f[0] * f[0] + f[1] * f[1] + f[2] * f[2]
    iso = s0 * s0 + s_rel * s_rel * mag2
    k = k_edge * edge
    for a in range(3):
        for b in range(3):
            S[a, b] = (iso if a == b else 0.0) + k * k * f[a] * f[b]  # (k |f|)^2 u u^T


@kernel
def _fuse_kernel(
    out: FloatArray, J: FloatArray, r: FloatArray, sigma: FloatArray, f_t: FloatArray,
    edge: float, s0: float, s_rel: float, k_edge: float, normal_in: FloatArray,
) -> int:  # fmt: skip
    """The fused force (module docstring) into ``out``: [0:3] f, [3:12] cov (row-major),
    [12:15] the joints' regularised least-squares force, [15] joint share along the normal,
    [16] chi2, [17:26] S_t. Returns 0, or 1 for a sigma that is not finite and > 0, 2 for a
    zero or non-finite normal."""
    n = r.shape[0]
    for i in range(n):
        if not (sigma[i] > 0.0 and sigma[i] < 1e300):
            return 1
    nn = math.sqrt(normal_in[0] ** 2 + normal_in[1] ** 2 + normal_in[2] ** 2)
    if not (nn > 0.0 and nn < 1e300):
        return 2
    normal = np.empty(3)
    for a in range(3):
        normal[a] = normal_in[a] / nn
    S_t = np.empty((3, 3))
    _tactile_cov(f_t, min(max(edge, 0.0), 1.0), s0, s_rel, k_edge, S_t)
    for a in range(3):
        for b in range(3):
            out[17 + 3 * a + b] = S_t[a, b]
    I_t = np.empty((3, 3))
    _inv3(S_t, I_t)
    info = np.empty((3, 3))
    I_j = np.empty((3, 3))
    z = np.empty(3)
    for a in range(3):
        z[a] = 0.0
        for b in range(3):
            acc = 0.0
            for i in range(n):
                acc += J[a, i] * J[b, i] / (sigma[i] * sigma[i])
            I_j[a, b] = acc
            info[a, b] = acc + I_t[a, b]
        zj = 0.0
        for i in range(n):
            zj += J[a, i] * (-r[i]) / (sigma[i] * sigma[i])
        zt = I_t[a, 0] * f_t[0] + I_t[a, 1] * f_t[1] + I_t[a, 2] * f_t[2]
        z[a] = zj + zt
        out[12 + a] = zj  # the joints' information vector, solved below
    cov = np.empty((3, 3))
    _inv3(info, cov)
    for a in range(3):
        out[a] = cov[a, 0] * z[0] + cov[a, 1] * z[1] + cov[a, 2] * z[2]
        for b in range(3):
            out[3 + 3 * a + b] = cov[a, b]
    # the joints' own force: (I_j + eps I)^-1 J W (-r), eps a 1e-9 share of the trace
    tr = I_j[0, 0] + I_j[1, 1] + I_j[2, 2]
    reg = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            reg[a, b] = I_j[a, b] + (1e-9 * tr if a == b else 0.0)
    reg_inv = np.empty((3, 3))
    _inv3(reg, reg_inv)
    zj0, zj1, zj2 = out[12], out[13], out[14]
    for a in range(3):
        out[12 + a] = reg_inv[a, 0] * zj0 + reg_inv[a, 1] * zj1 + reg_inv[a, 2] * zj2
    # joint share along the normal: n^T cov I_j n
    share = 0.0
    for a in range(3):
        t = 0.0
        for b in range(3):
            u = 0.0
            for c in range(3):
                u += I_j[b, c] * normal[c]
            t += cov[a, b] * u
        share += normal[a] * t
    out[15] = share
    # chi2 = e^T (W^-1 + J^T S_t J)^-1 e, e = -r - J^T f_t
    C = np.empty((n, n))
    e = np.empty(n)
    for i in range(n):
        e[i] = -r[i] - (J[0, i] * f_t[0] + J[1, i] * f_t[1] + J[2, i] * f_t[2])
        for k in range(n):
            acc = 0.0
            for a in range(3):
                for b in range(3):
                    acc += J[a, i] * S_t[a, b] * J[b, k]
            C[i, k] = acc + (sigma[i] * sigma[i] if i == k else 0.0)
    # Cholesky C = L L^T, then |L^-1 e|^2
    L = np.zeros((n, n))
    for j in range(n):
        d = C[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            x = C[i, j]
            for k in range(j):
                x -= L[i, k] * L[j, k]
            L[i, j] = x / L[j, j]
    zz = np.empty(n)
    q = 0.0
    for i in range(n):
        x = e[i]
        for k in range(i):
            x -= L[i, k] * zz[k]
        zz[i] = x / L[i, i]
        q += zz[i] * zz[i]
    out[16] = q
    return 0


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
        S = np.empty((3, 3))
        _tactile_cov(f, min(max(float(edge_share), 0.0), 1.0), self.sigma_0, self.sigma_rel,
                     self.k_edge, S)  # fmt: skip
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
        f_t = np.asarray(force_W, dtype=float)
        out = np.empty(26)
        code = _fuse_kernel(out, np.asarray(J_v, dtype=float), np.asarray(external_torque, float),
                            np.asarray(sigma_tau, dtype=float), f_t, float(edge_share),
                            self.sigma_0, self.sigma_rel, self.k_edge,
                            np.asarray(normal_W, dtype=float))  # fmt: skip
        if code == 1:
            raise InputError(f"sigma_tau must be finite and > 0 [N m], got {sigma_tau!r}")
        if code == 2:
            raise InputError(f"the contact normal must be finite and non-zero, got {normal_W!r}")
        chi2 = float(out[16])
        agree = chi2 <= self.gate  # NaN (a singular covariance) fails: the taxels' own
        f_j = out[12:15].copy()
        if not agree:
            return FusedForce(f_t.copy(), out[17:26].reshape(3, 3).copy(), f_j, 0.0, chi2, False)
        share = min(max(float(out[15]), 0.0), 1.0)
        return FusedForce(out[0:3].copy(), out[3:12].reshape(3, 3).copy(), f_j, share, chi2, True)
