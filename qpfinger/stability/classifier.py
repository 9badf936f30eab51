"""Contact-stability classifier: logistic regression on the tactile window.

The paper's classifier (section "Slippage Detection"): a logistic regression on hand-crafted
tactile features outputs the probability p that the contact is stable, and

    y = 1 if p >= 0.5 (stable),   y = 0 otherwise (slip or contact loss).

With x the feature vector of the window (:mod:`qpfinger.stability.features`), mu and sigma the
scaler's mean and scale, beta and beta_0 the coefficients and intercept,

    p = 1 / (1 + exp(-(beta . (x - mu) / sigma + beta_0))),

exactly what scikit-learn's ``Pipeline(StandardScaler, LogisticRegression).predict_proba``
computes, here folded into one dot product (w = beta / sigma, b = beta_0 - w . mu). Per frame,
the features and p come from one compiled call
(:meth:`~qpfinger.stability.features.FeatureExtractor.push_and_classify`); the batch path
(:meth:`StabilityModel.probability`) is numpy.

Model file (JSON, transparent parameters, no pickle)::

    {"format": "qpfinger-stability-model", "format_version": 1,
     "feature_schema": {"name": ..., "version": ..., "features": [...]},
     "features": {window, activity_threshold, signal_scale, min_contact_weight},
     "scaler": {"mean": [...], "scale": [...]},
     "logistic": {"coef": [...], "intercept": b0, "threshold": 0.5},
     "timing": {"sample_period": s, "max_gap": s, "stale_after": s},
     "versions": {"qpfinger": ..., "scikit-learn": ..., "numpy": ..., "python": ...},
     "training": {...}, "evaluation": {...}}

Inside the control loop the classifier never raises on bad DATA: a window that is not full
yet, a NaN frame, a frame out of order, a gap in the frames or stale data give ``y = 0`` (and
``p = 0``) with the reason in :attr:`Stability.reason`. Bad USE (a frame of the wrong shape or
of another finger) and bad model files raise :mod:`qpfinger.exceptions`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from math import isfinite as _isfinite
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import DataFileError, InputError
from qpfinger.resources import write_atomic
from qpfinger.stability.features import (
    FEATURE_SCHEMA,
    FEATURE_SCHEMA_NAME,
    FEATURE_SCHEMA_VERSION,
    FeatureExtractor,
    FeatureSettings,
)
from qpfinger.types import FINGERS, FloatArray, Stability, TactileFrame

MODEL_FORMAT = "qpfinger-stability-model"
MODEL_FORMAT_VERSION = 1
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "default.json"
"""The bundled model (``qpfinger/stability/models/default.json``)."""

REASON_NO_FRAME = "no tactile frame yet"
REASON_SHORT = "window too short"
REASON_NAN = "non-finite tactile frame (window restarted)"
REASON_ORDER = "tactile frame out of order (window restarted)"
REASON_GAP = "gap in the tactile frames (window restarted)"
REASON_STALE = "tactile data stale"
REASON_NAN_P = "non-finite probability"


@dataclass(frozen=True)
class StabilityModel:
    """The parameters of a trained classifier (what the model file holds).

    Attributes:
        features: extractor settings the model was trained with.
        mean: (n_features,) scaler mean mu.
        scale: (n_features,) scaler scale sigma (> 0).
        coef: (n_features,) logistic coefficients beta.
        intercept: logistic intercept beta_0.
        threshold: p at and above which y = 1 (0.5, the paper's).
        sample_period: nominal tactile period [s].
        max_gap: a larger time between consecutive frames restarts the window [s].
        stale_after: with no new frame for longer than this (after the latest one's
            ``received`` time), y = 0 [s].
        feature_names: the schema's feature names.
        schema_name: the schema's name.
        schema_version: the schema's version.
        metadata: versions, training settings and evaluation (informative).
    """

    features: FeatureSettings
    mean: FloatArray
    scale: FloatArray
    coef: FloatArray
    intercept: float
    threshold: float = 0.5
    sample_period: float = 1.0 / 150.0
    max_gap: float = 2.5 / 150.0
    stale_after: float = 3.0 / 150.0
    feature_names: tuple[str, ...] = FEATURE_SCHEMA
    schema_name: str = FEATURE_SCHEMA_NAME
    schema_version: int = FEATURE_SCHEMA_VERSION
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.feature_names)
        for name in ("mean", "scale", "coef"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise DataFileError(
                    f"stability model: {name} must hold {n} finite numbers, got shape {a.shape}"
                )
            object.__setattr__(self, name, a)
        if np.any(self.scale <= 0):
            raise DataFileError("stability model: every scaler scale must be > 0")
        for name in ("intercept", "threshold", "sample_period", "max_gap", "stale_after"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise DataFileError(f"stability model: {name} must be a finite number, got {v!r}")
        if not (0.0 < self.threshold < 1.0):
            raise DataFileError(
                f"stability model: threshold must be in (0, 1), got {self.threshold}"
            )
        if min(self.sample_period, self.max_gap, self.stale_after) <= 0:
            raise DataFileError("stability model: sample_period, max_gap, stale_after must be > 0")

    @property
    def n_features(self) -> int:
        """Number of features."""
        return len(self.feature_names)

    def check_schema(self) -> None:
        """Raise :class:`DataFileError` unless the model's feature schema is this code's."""
        _check_schema(self.schema_name, self.schema_version, self.feature_names, "stability model")

    def weights(self) -> tuple[list[float], float]:
        """Folded weights w = beta / sigma and bias b = beta_0 - w . mu of the logit."""
        w = self.coef / self.scale
        return [float(v) for v in w], float(self.intercept - float(w @ self.mean))

    def probability(self, x: FloatArray) -> FloatArray:
        """p for feature rows x (n, n_features) or one row, in numpy (the batch path)."""
        X = np.asarray(x, dtype=float)
        z = ((X - self.mean) / self.scale) @ self.coef + self.intercept
        return np.asarray(_expit(z))

    # -- files -------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The model file's content."""
        return {
            "format": MODEL_FORMAT,
            "format_version": MODEL_FORMAT_VERSION,
            "feature_schema": {
                "name": self.schema_name,
                "version": self.schema_version,
                "features": list(self.feature_names),
            },
            "features": self.features.to_json(),
            "scaler": {"mean": self.mean.tolist(), "scale": self.scale.tolist()},
            "logistic": {
                "coef": self.coef.tolist(),
                "intercept": float(self.intercept),
                "threshold": float(self.threshold),
            },
            "timing": {
                "sample_period": self.sample_period,
                "max_gap": self.max_gap,
                "stale_after": self.stale_after,
            },
            **self.metadata,
        }

    def save(self, path: str | Path) -> Path:
        """Write the model file (JSON) atomically, with the usual file mode.

        Raises:
            OutputPathError: ``path`` is a folder or cannot be written.
        """
        return write_atomic(path, json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def from_json(cls, d: dict[str, Any], source: str = "model") -> StabilityModel:
        """Build a model from a model file's content; checks format and feature schema.

        Raises:
            DataFileError: another format, a missing field, bad numbers or another feature
                schema.
        """
        if not isinstance(d, dict) or d.get("format") != MODEL_FORMAT:
            fmt = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise DataFileError(f"{source} is not a {MODEL_FORMAT} file (format {fmt!r})")
        if d.get("format_version") != MODEL_FORMAT_VERSION:
            raise DataFileError(
                f"{source} has model format version {d.get('format_version')!r}; this qpfinger "
                f"reads version {MODEL_FORMAT_VERSION}"
            )
        try:
            schema = d["feature_schema"]
            _check_schema(
                str(schema["name"]),
                int(schema["version"]),
                tuple(str(n) for n in schema["features"]),
                source,
            )
            fs = d["features"]
            known = set(FeatureSettings.__dataclass_fields__)
            if set(fs) - known:
                raise DataFileError(
                    f"{source}: unknown feature settings {sorted(set(fs) - known)}; valid: "
                    f"{', '.join(sorted(known))}"
                )
            timing = d.get("timing", {})
            meta = {
                k: v
                for k, v in d.items()
                if k
                not in (
                    "format",
                    "format_version",
                    "feature_schema",
                    "features",
                    "scaler",
                    "logistic",
                    "timing",
                )
            }
            model = cls(
                features=FeatureSettings(**fs),
                mean=np.asarray(d["scaler"]["mean"], dtype=float),
                scale=np.asarray(d["scaler"]["scale"], dtype=float),
                coef=np.asarray(d["logistic"]["coef"], dtype=float),
                intercept=float(d["logistic"]["intercept"]),
                threshold=float(d["logistic"].get("threshold", 0.5)),
                sample_period=float(timing.get("sample_period", 1.0 / 150.0)),
                max_gap=float(timing.get("max_gap", 2.5 / 150.0)),
                stale_after=float(timing.get("stale_after", 3.0 / 150.0)),
                feature_names=tuple(str(n) for n in schema["features"]),
                schema_name=str(schema["name"]),
                schema_version=int(schema["version"]),
                metadata=meta,
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, DataFileError):
                raise
            raise DataFileError(f"{source} is malformed: {type(exc).__name__}: {exc}") from exc
        model.check_schema()
        return model

    @classmethod
    def load(cls, path: str | Path | None = None) -> StabilityModel:
        """Read a model file (default: the bundled model).

        Raises:
            DataFileError: missing, unreadable or invalid file, or another feature schema.
        """
        p = Path(path) if path is not None else DEFAULT_MODEL_PATH
        if not p.is_file():
            raise DataFileError(f"stability model {p} does not exist")
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError) as exc:
            raise DataFileError(f"stability model {p} is not readable JSON: {exc}") from exc
        return cls.from_json(d, source=f"stability model {p}")


def _check_schema(name: str, version: int, features: Any, source: str) -> None:
    if (
        name != FEATURE_SCHEMA_NAME
        or version != FEATURE_SCHEMA_VERSION
        or tuple(features) != FEATURE_SCHEMA
    ):
        raise DataFileError(
            f"{source} uses feature schema {name!r} v{version} ({len(features)} features), this "
            f"qpfinger computes {FEATURE_SCHEMA_NAME!r} v{FEATURE_SCHEMA_VERSION} "
            f"({len(FEATURE_SCHEMA)} features: {', '.join(FEATURE_SCHEMA)}); retrain it with "
            "`qpfinger stability train`"
        )


def _expit(z: Any) -> Any:
    """The logistic function, without overflow for large |z|."""
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    pos = z >= 0
    out[pos] = 1.0 / (1.0 + np.exp(-z[pos]))
    ez = np.exp(z[~pos])
    out[~pos] = ez / (1.0 + ez)
    return out


class StabilityClassifier:
    """Streaming contact-stability classifier of one fingertip.

    Args:
        model: the trained parameters (:meth:`default` loads the bundled ones).
        finger: the fingertip; None takes the finger of the first frame.

    Usage per control tick (``frame`` the latest delivered frame, possibly the same as at the
    previous tick, or None)::

        s = classifier.update(frame, t)   # Stability(p, y, reason)

    Raises:
        DataFileError: the model's feature schema is not this code's.
        UnknownNameError: unknown finger.
    """

    def __init__(self, model: StabilityModel, finger: str | None = None) -> None:
        model.check_schema()
        self.model = model
        w, b = model.weights()
        self._wb = np.array([*w, b], dtype=float)  # the logit's weights, then its bias
        self._threshold = model.threshold
        self._max_gap = model.max_gap
        self._stale_after = model.stale_after
        self._extractors: dict[str, FeatureExtractor] = {}
        self.finger: str | None = None
        if finger is not None:
            self._select(finger)
        self.reset()

    @classmethod
    def default(cls, finger: str | None = None) -> StabilityClassifier:
        """The classifier with the bundled model."""
        return cls(StabilityModel.load(), finger)

    @classmethod
    def from_file(cls, path: str | Path, finger: str | None = None) -> StabilityClassifier:
        """The classifier with the model file at ``path``."""
        return cls(StabilityModel.load(path), finger)

    # -- state -------------------------------------------------------------------------
    @property
    def window(self) -> int:
        """Frames per window N."""
        return self.model.features.window

    def _select(self, finger: str) -> FeatureExtractor:
        from qpfinger.exceptions import UnknownNameError

        if finger not in FINGERS:
            raise UnknownNameError("finger", finger, FINGERS)
        if finger not in self._extractors:
            self._extractors[finger] = FeatureExtractor.for_finger(finger, self.model.features)
        self.finger = finger
        self._fx = self._extractors[finger]
        return self._fx

    def reset(self) -> None:
        """Forget the window and the last output (start of an episode)."""
        for fx in self._extractors.values():
            fx.reset()
        self._last_ts = -math.inf
        self._last_received = -math.inf
        self._last = Stability(0.0, 0, REASON_NO_FRAME)

    @property
    def last(self) -> Stability:
        """The latest output."""
        return self._last

    # -- per tick ----------------------------------------------------------------------
    def update(self, frame: TactileFrame | None, t: float) -> Stability:
        """Classify the window after the latest frame.

        Args:
            frame: the latest delivered tactile frame (None before the first one). A frame
                already seen (same timestamp) is not added again.
            t: controller time [s], for the staleness check.

        Returns:
            Stability(p, y, reason); y = 0 and p = 0 with a reason when the window cannot be
            trusted (see the module docstring).

        Raises:
            InputError: a frame of another finger than the classifier's, or counts of the
                wrong shape.
        """
        if frame is not None and frame.timestamp != self._last_ts:
            self._last = self._add(frame)
        elif frame is None and self._last_ts == -math.inf:
            return self._last
        if t - self._last_received > self._stale_after:
            return Stability(0.0, 0, REASON_STALE)
        return self._last

    def _add(self, frame: TactileFrame) -> Stability:
        if frame.finger != self.finger:
            if self.finger is None:
                self._select(frame.finger)
            else:
                raise InputError(
                    f"tactile frame of finger {frame.finger!r} given to the classifier of "
                    f"{self.finger!r}; use one classifier per finger"
                )
        fx = self._fx
        ts = frame.timestamp
        rec = frame.received if frame.received > ts else ts
        if rec > self._last_received:
            self._last_received = rec
        if ts < self._last_ts:
            fx.reset()
            self._last_ts = ts
            fx.push(frame.counts, ts)
            return Stability(0.0, 0, REASON_ORDER)
        gap = ts - self._last_ts > self._max_gap and fx.filled > 0
        if gap:
            fx.reset()
        self._last_ts = ts
        code, p = fx.push_and_classify(frame.counts, ts, self._wb)
        if code < 0:
            return Stability(0.0, 0, REASON_NAN)
        if code == 0:
            why = REASON_GAP if gap else REASON_SHORT
            return Stability(0.0, 0, f"{why}: {fx.filled} of {fx.window} frames")
        if not _isfinite(p):
            return Stability(0.0, 0, REASON_NAN_P)
        return Stability(p, 1 if p >= self._threshold else 0)

    def features(self) -> FloatArray:
        """The current window's feature vector (for inspection).

        Raises:
            InputError: no finger yet or the window is not full.
        """
        if self.finger is None:
            raise InputError("the classifier has seen no frame yet")
        return self._fx.features()
