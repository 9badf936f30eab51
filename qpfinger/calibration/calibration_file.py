"""A fitted tactile calibration and its transparent, versioned file (JSON, no pickle).

File format (``format = "qpfinger-tactile-calibration"``, ``format_version = 1``)::

    {
      "format": "qpfinger-tactile-calibration",
      "format_version": 1,
      "finger": "index",                       # the fingertip it calibrates
      "n_taxels": 30,
      "source": "reference",                   # or "in_situ": where the forces came from
      "model": {
        "kind": "per_taxel_polynomial",
        "degree": 2,
        "scale": 1000.0,                       # [counts]: x = counts / scale
        "features": ["1", "x0", "x1", ...],    # the monomials, in the order of the weights
        "weights": [[[...], [...], [...]], ...] # n_taxels x 3 (share axes x, y, z of {k}) x
                                               # features [N]: f_k = W_k phi(counts_k / scale)
      },
      "activity_threshold": 15.0,              # [counts]: the taxels the map was fitted on
      "sensor": {...},                         # settings of the sensor it was fitted for
      "fit": {...},                            # fit settings and statistics
      "qpfinger_version": "0.1.0"
    }

:meth:`TactileCalibration.load` checks the format, its version, the model kind and the
shapes, and, when asked, the finger and the taxel count; every mismatch is a
:class:`~qpfinger.exceptions.CalibrationError` naming what differs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import CalibrationError, DataFileError, InputError
from qpfinger.resources import package_version, write_atomic
from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.taxel_force_map import MAX_DEGREE, TaxelForceMap, monomial_exponents
from qpfinger.tactile.taxel_layout import TaxelLayout

CALIBRATION_FORMAT = "qpfinger-tactile-calibration"
CALIBRATION_FORMAT_VERSION = 1
MODEL_KIND = "per_taxel_polynomial"
SOURCES = ("reference", "in_situ")


def feature_names(degree: int) -> list[str]:
    """Names of the monomials of a degree, in order ("1", "x0", "x0^2", "x0*x1", ...)."""
    out = []
    for exps in monomial_exponents(degree):
        parts = [f"x{i}" + (f"^{e}" if e > 1 else "") for i, e in enumerate(exps) if e]
        out.append("*".join(parts) or "1")
    return out


@dataclass(frozen=True)
class TactileCalibration:
    """A fitted calibration of one fingertip.

    Attributes:
        force_map: the per-taxel map counts -> Newtons.
        source: "reference" (a force/torque sensor) or "in_situ" (the hand's torques).
        activity_threshold: the taxels the map was fitted on [counts]; give the estimator
            the same.
        sensor: settings of the sensor it was fitted for (informative).
        fit: fit settings and statistics (informative).
        qpfinger_version: the version that fitted it.
    """

    force_map: TaxelForceMap
    source: str
    activity_threshold: float = 15.0
    sensor: dict[str, Any] = field(default_factory=dict)
    fit: dict[str, Any] = field(default_factory=dict)
    qpfinger_version: str = field(default_factory=lambda: package_version("qpfinger"))

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise CalibrationError(
                f"calibration source must be one of {', '.join(SOURCES)}, got {self.source!r}"
            )

    @property
    def finger(self) -> str:
        """The fingertip it calibrates."""
        return self.force_map.finger

    @property
    def n_taxels(self) -> int:
        """Number of taxels."""
        return self.force_map.n_taxels

    def estimator(self, layout: TaxelLayout, full_scale: float | None = 5000.0) -> ContactEstimator:
        """A contact estimator that applies this calibration (forces in Newtons).

        Raises:
            CalibrationError: the layout is of another finger or taxel count.
        """
        self.check_layout(layout)
        return ContactEstimator(
            layout,
            force_map=self.force_map,
            activity_threshold=self.activity_threshold,
            full_scale=full_scale,
        )

    def check_layout(self, layout: TaxelLayout, where: str = "calibration") -> None:
        """Raise :class:`CalibrationError` when ``layout`` is of another finger or taxel
        count than the calibration."""
        if layout.finger != self.finger:
            raise CalibrationError(f"{where} is for finger {self.finger!r}, not {layout.finger!r}")
        if layout.n_taxels != self.n_taxels:
            raise CalibrationError(
                f"{where} has {self.n_taxels} taxels, the {layout.finger} fingertip has "
                f"{layout.n_taxels}"
            )

    # -- file --------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The file's content (see the module docstring)."""
        m = self.force_map
        return {
            "format": CALIBRATION_FORMAT,
            "format_version": CALIBRATION_FORMAT_VERSION,
            "finger": self.finger,
            "n_taxels": self.n_taxels,
            "source": self.source,
            "model": {
                "kind": MODEL_KIND,
                "degree": m.degree,
                "scale": m.scale,
                "features": feature_names(m.degree),
                "weights": m.weights.tolist(),
            },
            "activity_threshold": self.activity_threshold,
            "sensor": self.sensor,
            "fit": self.fit,
            "qpfinger_version": self.qpfinger_version,
        }

    def save(self, path: str | Path) -> Path:
        """Write the calibration file (JSON).

        Raises:
            OutputPathError: ``path`` is a folder or not writable.
        """
        return write_atomic(path, json.dumps(self.to_json(), indent=1, allow_nan=False) + "\n")

    @classmethod
    def from_json(
        cls,
        data: Any,
        where: str = "calibration",
        finger: str | None = None,
        n_taxels: int | None = None,
    ) -> TactileCalibration:
        """Validate a calibration file's content (see :meth:`load`)."""
        if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise CalibrationError(
                f"{where} is not a qpfinger tactile calibration: format {got!r}, expected "
                f"{CALIBRATION_FORMAT!r}"
            )
        version = data.get("format_version")
        if version != CALIBRATION_FORMAT_VERSION:
            raise CalibrationError(
                f"{where} has calibration format version {version!r}; this qpfinger reads "
                f"version {CALIBRATION_FORMAT_VERSION}"
            )
        model = data.get("model")
        if not isinstance(model, dict) or model.get("kind") != MODEL_KIND:
            kind = model.get("kind") if isinstance(model, dict) else None
            raise CalibrationError(
                f"{where} has a model of kind {kind!r}; this qpfinger knows {MODEL_KIND!r}"
            )
        file_finger = data.get("finger")
        if finger is not None and file_finger != finger:
            raise CalibrationError(f"{where} is for finger {file_finger!r}, not {finger!r}")
        file_taxels = data.get("n_taxels")
        if n_taxels is not None and file_taxels != n_taxels:
            raise CalibrationError(
                f"{where} has {file_taxels} taxels, the {finger or file_finger} fingertip has "
                f"{n_taxels}"
            )
        degree = model.get("degree")
        if not (isinstance(degree, int) and 1 <= degree <= MAX_DEGREE):
            raise CalibrationError(f"{where}: model degree must be 1..{MAX_DEGREE}, got {degree!r}")
        names = feature_names(degree)
        if model.get("features") != names:
            raise CalibrationError(
                f"{where}: model features {model.get('features')!r} are not those of degree "
                f"{degree} ({names})"
            )
        try:
            weights = np.asarray(model.get("weights"), dtype=np.float64)
        except (TypeError, ValueError):
            raise CalibrationError(f"{where}: model weights are not an array of numbers") from None
        want = (file_taxels, 3, len(names))
        if weights.shape != want:
            raise CalibrationError(
                f"{where}: model weights have shape {weights.shape}, expected {want} "
                "(taxels x 3 x features)"
            )
        threshold = data.get("activity_threshold", 15.0)
        if not (isinstance(threshold, int | float) and math.isfinite(threshold) and threshold >= 0):
            raise CalibrationError(f"{where}: activity_threshold must be >= 0, got {threshold!r}")
        scale = model.get("scale")
        if not (isinstance(scale, int | float) and not isinstance(scale, bool)):
            raise CalibrationError(f"{where}: model scale must be a number, got {scale!r}")
        try:
            fmap = TaxelForceMap(str(file_finger), weights, degree, float(scale))
        except (InputError, KeyError) as exc:
            raise CalibrationError(f"{where}: {exc}") from None
        return cls(
            force_map=fmap,
            source=str(data.get("source")),
            activity_threshold=float(threshold),
            sensor=dict(data.get("sensor", {})),
            fit=dict(data.get("fit", {})),
            qpfinger_version=str(data.get("qpfinger_version", "unknown")),
        )

    @classmethod
    def load(
        cls, path: str | Path, finger: str | None = None, n_taxels: int | None = None
    ) -> TactileCalibration:
        """Read and check a calibration file.

        Args:
            path: the JSON file.
            finger: when given, the file must be for this finger.
            n_taxels: when given, the file must have this many taxels.

        Raises:
            DataFileError: missing or not JSON.
            CalibrationError: another format, version or model kind, another finger or taxel
                count, inconsistent shapes or values (the message names what differs).
        """
        p = Path(path).expanduser()
        if not p.is_file():
            raise DataFileError(f"calibration file {p} does not exist")
        try:
            data = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataFileError(f"calibration file {p} cannot be read as JSON: {exc}") from None
        return cls.from_json(data, f"calibration file {p}", finger, n_taxels)
