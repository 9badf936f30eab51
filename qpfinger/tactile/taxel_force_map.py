"""A per-taxel map from counts to Newtons: the runtime form of a tactile calibration.

Each taxel k maps its reading r_k [counts] to its force share f_k in its own frame {k} [N]
through a polynomial of degree d in the scaled reading x = r_k / scale:

    f_k = W_k phi_d(x),   phi_d(x) = all monomials x_0^a x_1^b x_2^c with a + b + c <= d

in the order of increasing degree, then lexicographic in (a, b, c) from the highest power of
x_0: degree 1 gives (1, x0, x1, x2), degree 2 adds (x0^2, x0 x1, x0 x2, x1^2, x1 x2, x2^2), and
so on; ``n_features(d)`` = (d + 1)(d + 2)(d + 3)/6 of them. The constant term is the taxel's
offset, the linear terms its inverse gain matrix and cross-talk, the higher ones the
silicone's non-linearity. W_k is (3, n_features) [N]. The map is linear in W, so that it can be
fitted by ridge regression (:mod:`qpfinger.calibration`), and cheap to apply (30 taxels x 3
axes x 10 features for d = 2, under a microsecond compiled).

The monomials are one compiled function (:func:`monomials_into`) used both by the batch
feature builder of the fit (:func:`features`) and by the contact estimator's per-frame
kernel, so that fit and runtime compute the same features.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import InputError, UnknownNameError
from qpfinger.jit import kernel
from qpfinger.types import FINGERS, FloatArray

MAX_DEGREE = 3
"""Highest polynomial degree of a map."""


def n_features(degree: int) -> int:
    """Number of monomials of degree <= ``degree`` in 3 variables [-]."""
    return (degree + 1) * (degree + 2) * (degree + 3) // 6


def monomial_exponents(degree: int) -> list[tuple[int, int, int]]:
    """The exponents (a, b, c) of the features, in their order (see the module docstring)."""
    out: list[tuple[int, int, int]] = []
    for d in range(degree + 1):
        for a in range(d, -1, -1):
            for b in range(d - a, -1, -1):
                out.append((a, b, d - a - b))
    return out


@dataclass(frozen=True)
class TaxelForceMap:
    """The per-taxel polynomial map of one fingertip (see the module docstring).

    Attributes:
        finger: the fingertip's finger.
        weights: (n, 3, n_features(degree)) coefficients W_k [N].
        degree: polynomial degree d (1 to :data:`MAX_DEGREE`).
        scale: reading scale [counts]: x = counts / scale.

    Raises:
        UnknownNameError: unknown finger.
        InputError: a degree out of range, a scale not > 0, weights of the wrong shape or
            not finite.
    """

    finger: str
    weights: FloatArray
    degree: int
    scale: float

    def __post_init__(self) -> None:
        if self.finger not in FINGERS:
            raise UnknownNameError("finger", self.finger, FINGERS)
        if not (isinstance(self.degree, int) and 1 <= self.degree <= MAX_DEGREE):
            raise InputError(
                f"force map degree must be an integer in 1..{MAX_DEGREE}, got {self.degree!r}"
            )
        if not (isinstance(self.scale, int | float) and math.isfinite(self.scale)):
            raise InputError(f"force map scale must be a finite number, got {self.scale!r}")
        if self.scale <= 0:
            raise InputError(f"force map scale must be > 0 [counts], got {self.scale}")
        w = np.asarray(self.weights, dtype=np.float64)
        nf = n_features(self.degree)
        if w.ndim != 3 or w.shape[1:] != (3, nf):
            raise InputError(
                f"force map weights must have shape (n_taxels, 3, {nf}) for degree "
                f"{self.degree}, got {w.shape}"
            )
        if not np.isfinite(w).all():
            raise InputError("force map weights must be finite")
        object.__setattr__(self, "weights", np.ascontiguousarray(w))
        object.__setattr__(self, "scale", float(self.scale))

    @property
    def n_taxels(self) -> int:
        """Number of taxels n."""
        return int(self.weights.shape[0])

    def shares(self, counts: FloatArray) -> FloatArray:
        """Force shares f_k [N] in {k} of every taxel of one or many frames' counts.

        Args:
            counts: (n, 3) or (m, n, 3) readings [counts].

        Returns:
            The shares, the shape of ``counts`` [N].
        """
        c = np.asarray(counts, dtype=np.float64)
        if c.shape[-2:] != (self.n_taxels, 3):
            raise InputError(f"counts must end with shape ({self.n_taxels}, 3), got {c.shape}")
        phi = features(c.reshape(-1, self.n_taxels, 3), self.degree, self.scale)
        out = np.einsum("kaj,mkj->mka", self.weights, phi)
        return np.asarray(out.reshape(c.shape))


def features(counts: FloatArray, degree: int, scale: float) -> FloatArray:
    """(m, n, n_features(degree)) monomials phi_d(counts / scale) of (m, n, 3) counts."""
    c = np.ascontiguousarray(counts, dtype=np.float64)
    if c.ndim != 3 or c.shape[2] != 3:
        raise InputError(f"counts must have shape (m, n, 3), got {c.shape}")
    out = np.empty((c.shape[0], c.shape[1], n_features(degree)))
    _features_kernel(c, degree, 1.0 / scale, out)
    return out


@kernel
def monomials_into(x0: float, x1: float, x2: float, degree: int, out: FloatArray) -> None:
    """The monomials of (x0, x1, x2) up to ``degree`` (at most 3), in the order of
    :func:`monomial_exponents`, into ``out[:n_features(degree)]``."""
    out[0] = 1.0
    if degree < 1:
        return
    out[1] = x0
    out[2] = x1
    out[3] = x2
    if degree < 2:
        return
    out[4] = x0 * x0
    out[5] = x0 * x1
    out[6] = x0 * x2
    out[7] = x1 * x1
    out[8] = x1 * x2
    out[9] = x2 * x2
    if degree < 3:
        return
    out[10] = x0 * x0 * x0
    out[11] = x0 * x0 * x1
    out[12] = x0 * x0 * x2
    out[13] = x0 * x1 * x1
    out[14] = x0 * x1 * x2
    out[15] = x0 * x2 * x2
    out[16] = x1 * x1 * x1
    out[17] = x1 * x1 * x2
    out[18] = x1 * x2 * x2
    out[19] = x2 * x2 * x2


@kernel
def _features_kernel(counts: FloatArray, degree: int, inv_scale: float, out: FloatArray) -> None:
    """:func:`monomials_into` of every taxel of every frame of ``counts`` (m, n, 3) scaled by
    ``inv_scale``, into ``out`` (m, n, n_features)."""
    for i in range(counts.shape[0]):
        for k in range(counts.shape[1]):
            monomials_into(
                counts[i, k, 0] * inv_scale,
                counts[i, k, 1] * inv_scale,
                counts[i, k, 2] * inv_scale,
                degree,
                out[i, k],
            )
