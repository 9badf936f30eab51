"""Fitting a per-taxel calibration to frames and the forces that made them (scikit-learn).

The model (:class:`qpfinger.tactile.TaxelForceMap`): each ACTIVE taxel k of a frame (reading
norm above the estimator's activity threshold, so that fit and runtime use the same taxels)
contributes its share f_k = W_k phi(counts_k / scale) in {k}, and the frame's force in {E} is

    F_E = sum_{k active} R_Ek W_k phi_k,

linear in the weights W. Stacking the three components of every sample gives one linear
least-squares problem with 3 n n_features unknowns (900 for 30 taxels and degree 2); the
reference force is the target. It is solved by ridge regression (``sklearn.linear_model.Ridge``)
around a prior W0, the nominal inverse gains (``prior_gains``: a taxel that the data set
hardly touches keeps them instead of shrinking to zero):

    min_W  sum_i w_i |F_i - sum_k R_Ek W_k phi_ik|^2 / s_i^2 + alpha |W - W0|^2

with s_i = max(|F_i|, ``relative_floor``): the loss is on the RELATIVE error above the floor
(the magnitude target is relative) and on the absolute one below. alpha is chosen from
``alphas`` by the error on a validation part of the contact spots (spots, not samples: the
validation contacts are not in the fit), then the model is refitted on all spots. With
``robust``, the sample weights w_i are Huber weights of the residuals (iteratively
reweighted, ``robust_iterations`` times): samples that disagree with the rest (a reference
reading taken while the contact moved, an in-situ estimate hit by joint friction) count less.

The fit refuses data sets that cannot identify the model (:func:`check_dataset`): too few
usable samples or contact spots, force directions that are all (nearly) normal or all in one
tangent direction (the shear gains are then unknown), or magnitudes that span too little
(the non-linearity is then unknown). Each refusal says why and what to collect.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from qpfinger.calibration.dataset import CalibrationDataset
from qpfinger.exceptions import CalibrationError, ConfigError
from qpfinger.tactile.taxel_force_map import MAX_DEGREE, TaxelForceMap, features, n_features
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.types import FloatArray


@dataclass(frozen=True)
class FitSettings:
    """How a calibration is fitted and when a data set is refused.

    Attributes:
        degree: polynomial degree of the per-taxel map (1: linear 3x3 + offset) [-]. 2.
        scale: reading scale of the features [counts]. 1000 (about 1 N on one taxel).
        alphas: ridge strengths [-]. One value: used as is; several: the best on the
            validation spots is kept (each costs a fit). 0.3: the best of 1e-3 to 100 on
            held-out contacts (``docs/calibration.md``).
        relative_floor: the loss is relative above this force and absolute below [N].
        robust: Huber reweighting of the samples.
        robust_iterations: reweighting passes [-].
        huber_k: Huber threshold in robust standard deviations of the residuals [-].
        validation_fraction: fraction of the contact spots held out to choose alpha [-].
        activity_threshold: a taxel takes part when ||counts_k|| exceeds this [counts]
            (the estimator's default: keep them equal).
        prior_gains: nominal (shear, shear, normal) gains of the prior [counts/N].
        min_force: samples with a smaller reference force are not used [N].
        min_samples: fewer usable samples are refused [-].
        min_spots: fewer contact spots are refused [-].
        min_tilt_deg: the 90th percentile of the force's angle from the contact normal must
            reach this [deg] (else the shear gains are unknown).
        min_tangent_spread: the tangential directions must spread over the contact plane:
            the smaller eigenvalue of the covariance of their unit vectors must reach this
            (0.5 when they are spread evenly, 0 when they lie on one line) [-].
        min_magnitude_ratio: the 95th over the 5th percentile of the magnitudes must reach
            this [-] (else the non-linearity is unknown).
        seed: the validation split [-].
    """

    degree: int = 2
    scale: float = 1000.0
    alphas: tuple[float, ...] = (0.3,)
    relative_floor: float = 0.3
    robust: bool = True
    robust_iterations: int = 1
    huber_k: float = 2.0
    validation_fraction: float = 0.2
    activity_threshold: float = 15.0
    prior_gains: tuple[float, float, float] = (1500.0, 1500.0, 1000.0)
    min_force: float = 0.03
    min_samples: int = 200
    min_spots: int = 8
    min_tilt_deg: float = 5.0
    min_tangent_spread: float = 0.1
    min_magnitude_ratio: float = 4.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.degree, int) and 1 <= self.degree <= MAX_DEGREE):
            raise ConfigError(
                f"fit degree must be an integer in 1..{MAX_DEGREE}, got {self.degree!r}"
            )
        if not self.alphas or min(self.alphas) <= 0:
            raise ConfigError(f"fit alphas must be > 0, got {self.alphas}")
        if not (self.scale > 0 and self.relative_floor > 0):
            raise ConfigError("fit scale and relative_floor must be > 0")
        if not (0.0 < self.validation_fraction < 0.5):
            raise ConfigError("fit validation_fraction must be in (0, 0.5)")
        if min(self.prior_gains) <= 0:
            raise ConfigError("fit prior_gains must be > 0 [counts/N]")

    def to_json(self) -> dict[str, Any]:
        """The settings as plain JSON values."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


@dataclass
class FitResult:
    """A fitted map and how it was fitted.

    Attributes:
        force_map: the per-taxel map.
        alpha: the ridge strength kept.
        stats: numbers of the fit (samples, spots, validation errors per alpha, training
            errors, taxels never active).
    """

    force_map: TaxelForceMap
    alpha: float
    stats: dict[str, Any] = field(default_factory=dict)


def usable(data: CalibrationDataset, labels: FloatArray, settings: FitSettings) -> np.ndarray:
    """Mask of the samples a fit uses: a valid raw-count contact estimate, a finite label of
    at least ``min_force``, and an active taxel."""
    norm = np.linalg.norm(labels, axis=1)
    active = np.linalg.norm(data.counts, axis=2) > settings.activity_threshold
    return (
        data.contact_valid
        & np.isfinite(labels).all(axis=1)
        & (norm >= settings.min_force)
        & active.any(axis=1)
    )


def check_dataset(
    data: CalibrationDataset, labels: FloatArray, settings: FitSettings | None = None
) -> np.ndarray:
    """Refuse a data set that cannot identify the model; return the mask of usable samples.

    Args:
        data: the data set.
        labels: (N, 3) the forces to fit in {E} [N] (reference or in-situ).
        settings: thresholds (default :class:`FitSettings`).

    Raises:
        CalibrationError: too few usable samples or spots, degenerate directions or
            magnitudes (the message says which and what to collect).
    """
    cfg = settings or FitSettings()
    lab = np.asarray(labels, dtype=float)
    if lab.shape != (data.n_samples, 3):
        raise CalibrationError(
            f"calibration labels must have shape ({data.n_samples}, 3), got {lab.shape}"
        )
    use = usable(data, lab, cfg)
    n_use = int(use.sum())
    if n_use < cfg.min_samples:
        raise CalibrationError(
            f"calibration data set has {n_use} usable contacts (valid contact estimate, force "
            f">= {cfg.min_force} N) of {data.n_samples} samples; at least {cfg.min_samples} "
            "are needed: collect more presses"
        )
    spots = np.unique(data.spot[use])
    if spots.size < cfg.min_spots:
        raise CalibrationError(
            f"calibration data set has {spots.size} contact spots; at least {cfg.min_spots} "
            "are needed (one spot cannot calibrate the taxels away from it)"
        )
    f = lab[use]
    n = data.normal_E[use]
    fn = np.einsum("ij,ij->i", f, n)
    ft = f - fn[:, None] * n
    tilt = np.degrees(np.arctan2(np.linalg.norm(ft, axis=1), fn))
    p90 = float(np.percentile(tilt, 90))
    if p90 < cfg.min_tilt_deg:
        raise CalibrationError(
            f"calibration forces are all within {p90:.1f} deg of the contact normal (90th "
            f"percentile; at least {cfg.min_tilt_deg} deg needed): the shear gains cannot be "
            "identified; press with tangential forces too"
        )
    tilted = tilt > 0.5 * cfg.min_tilt_deg
    u = ft[tilted] / np.linalg.norm(ft[tilted], axis=1)[:, None]
    # the tangential unit vectors in each sample's contact plane: 2-D covariance
    ref = np.where(np.abs(n[tilted, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = ref - np.einsum("ij,ij->i", ref, n[tilted])[:, None] * n[tilted]
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(n[tilted], e1)
    uv = np.column_stack([np.einsum("ij,ij->i", u, e1), np.einsum("ij,ij->i", u, e2)])
    spread = float(np.linalg.eigvalsh(uv.T @ uv / max(len(uv), 1))[0]) if len(uv) else 0.0
    if spread < cfg.min_tangent_spread:
        raise CalibrationError(
            f"calibration tangential forces all point along one line of the contact plane "
            f"(spread {spread:.3f} < {cfg.min_tangent_spread}): one shear axis cannot be "
            "identified; press with tangential forces in several directions"
        )
    mag = np.linalg.norm(f, axis=1)
    lo, hi = np.percentile(mag, [5, 95])
    if hi < cfg.min_magnitude_ratio * lo:
        raise CalibrationError(
            f"calibration force magnitudes span only {lo:.3f}-{hi:.3f} N (5th-95th "
            f"percentile, a ratio of {hi / lo:.2f} < {cfg.min_magnitude_ratio}): the "
            "silicone's non-linearity cannot be identified; press lightly and hard"
        )
    return use


def _design(
    counts: FloatArray, rotations: FloatArray, degree: int, scale: float, threshold: float
) -> FloatArray:
    """(3 m, 3 n nf) design matrix: row (i, a), column (k, b, j) = [k active in frame i]
    R_Ek[a, b] phi_j(counts_ik / scale)."""
    m, n = counts.shape[:2]
    phi = features(counts, degree, scale)
    active = (np.linalg.norm(counts, axis=2) > threshold).astype(float)
    X = np.einsum("ik,kab,ikj->iakbj", active, rotations, phi)
    return X.reshape(3 * m, 3 * n * phi.shape[2])


def _prior(n: int, degree: int, scale: float, gains: tuple[float, float, float]) -> FloatArray:
    """W0: the nominal inverse gains on the linear terms (scaled features), zeros elsewhere."""
    W = np.zeros((n, 3, n_features(degree)))
    for b in range(3):
        W[:, b, 1 + b] = scale / gains[b]
    return W


def _errors(pred: FloatArray, y: FloatArray) -> dict[str, float]:
    """Median direction [deg] and relative magnitude errors of predictions (m, 3)."""
    ny, npred = np.linalg.norm(y, axis=1), np.linalg.norm(pred, axis=1)
    cos = np.einsum("ij,ij->i", pred, y) / np.maximum(ny * npred, 1e-12)
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    rel = np.abs(npred - ny) / np.maximum(ny, 1e-12)
    return {
        "direction_deg_median": float(np.median(ang)),
        "direction_deg_p95": float(np.percentile(ang, 95)),
        "magnitude_rel_median": float(np.median(rel)),
    }


def _solve(
    X: FloatArray,
    y: FloatArray,
    w0: FloatArray,
    sample_w: FloatArray,
    alpha: float,
    settings: FitSettings,
) -> FloatArray:
    """Ridge around w0 (scikit-learn), with Huber reweighting of the samples."""
    from sklearn.linear_model import Ridge

    m = y.shape[0] // 3
    target = y - X @ w0
    robust_w = np.ones(m)
    w = w0.copy()
    for it in range(1 + (settings.robust_iterations if settings.robust else 0)):
        sw = np.repeat(sample_w * robust_w, 3)
        model = Ridge(alpha=alpha, fit_intercept=False, solver="cholesky")
        model.fit(X, target, sample_weight=sw)
        w = w0 + model.coef_
        if it == settings.robust_iterations or not settings.robust:
            break
        res = np.linalg.norm((y - X @ w).reshape(m, 3), axis=1) * np.sqrt(sample_w)
        robust_w = huber_weights(res, settings.huber_k)
    return w


def huber_weights(residuals: FloatArray, huber_k: float) -> FloatArray:
    """Huber weights of an iteratively reweighted least-squares step: 1 where the residual
    is at most k = huber_k sigma, k / r beyond, sigma = 1.4826 median(r) (the residuals'
    robust scale, [their unit])."""
    k = huber_k * (1.4826 * float(np.median(residuals)) + 1e-12)
    return np.where(residuals <= k, 1.0, k / np.maximum(residuals, 1e-12))


def fit_force_map(
    data: CalibrationDataset,
    labels: FloatArray,
    layout: TaxelLayout,
    settings: FitSettings | None = None,
) -> FitResult:
    """Fit the per-taxel map of one fingertip (see the module docstring).

    Args:
        data: the data set (its counts, contact estimates and spots).
        labels: (N, 3) forces of the fingertip on the object in {E} [N]: the reference
            sensor's (:attr:`CalibrationDataset.force_E`) or the in-situ estimates.
        layout: the fingertip's taxel layout (taxel rotations R_Ek).
        settings: fit settings.

    Raises:
        CalibrationError: a data set the fit refuses (:func:`check_dataset`), or a layout of
            another finger or taxel count.
    """
    cfg = settings or FitSettings()
    if layout.finger != data.finger or layout.n_taxels != data.n_taxels:
        raise CalibrationError(
            f"layout of {layout.finger} ({layout.n_taxels} taxels) given for calibration "
            f"data of {data.finger} ({data.n_taxels} taxels)"
        )
    lab = np.asarray(labels, dtype=float)
    use = check_dataset(data, lab, cfg)
    counts, y = data.counts[use], lab[use]
    spots = data.spot[use]
    n, nf = data.n_taxels, n_features(cfg.degree)
    X = _design(counts, layout.rotations, cfg.degree, cfg.scale, cfg.activity_threshold)
    w0 = _prior(n, cfg.degree, cfg.scale, cfg.prior_gains).reshape(-1)
    sample_w = 1.0 / np.maximum(np.linalg.norm(y, axis=1), cfg.relative_floor) ** 2
    uniq = np.unique(spots)
    scores: dict[str, dict[str, float]] = {}
    best = cfg.alphas[0]
    n_val = 0
    if len(cfg.alphas) > 1:  # alpha on held-out spots
        rng = np.random.default_rng(cfg.seed)
        n_val = max(1, math.ceil(cfg.validation_fraction * uniq.size))
        val = np.isin(spots, rng.choice(uniq, n_val, replace=False))
        rows_tr, rows_va = np.repeat(~val, 3), np.repeat(val, 3)
        best_score = math.inf
        for alpha in cfg.alphas:
            w = _solve(X[rows_tr], y[~val].reshape(-1), w0, sample_w[~val], alpha, cfg)
            err = _errors((X[rows_va] @ w).reshape(-1, 3), y[val])
            scores[f"{alpha:g}"] = err
            score = err["direction_deg_median"] / 2.0 + err["magnitude_rel_median"] / 0.05
            if score < best_score:
                best, best_score = alpha, score
    w = _solve(X, y.reshape(-1), w0, sample_w, best, cfg)
    train = _errors((X @ w).reshape(-1, 3), y)
    active = (np.linalg.norm(counts, axis=2) > cfg.activity_threshold).any(axis=0)
    stats = {
        "samples": int(use.sum()),
        "samples_total": data.n_samples,
        "spots": int(uniq.size),
        "validation_spots": int(n_val),
        "validation": scores,
        "training": train,
        "taxels_never_active": [int(k) for k in np.flatnonzero(~active)],
    }
    fmap = TaxelForceMap(data.finger, w.reshape(n, 3, nf), cfg.degree, cfg.scale)
    return FitResult(force_map=fmap, alpha=float(best), stats=stats)
