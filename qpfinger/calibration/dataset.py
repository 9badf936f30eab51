"""A tactile calibration data set: taxel counts paired with the force that made them.

One data set is one fingertip pressed by a rig (:mod:`qpfinger.simulation.calibration_rig`,
or a real one): per quasi-static sample i, the frame's counts, the reference force of the
fingertip on the object measured by a force/torque sensor, and what an in-situ calibration
needs instead of that sensor (the hand's joint positions and torques, and the contact point
estimated from the taxels). The class knows nothing of how the samples were made.

File format (a folder; :meth:`CalibrationDataset.save`, :meth:`CalibrationDataset.load`):
``calibration_data.npz`` (``numpy.savez_compressed``, read with ``allow_pickle=False``) with

==============  ============  ======================================================
key             shape         meaning
==============  ============  ======================================================
counts          (N, n, 3)     the frames' counts (taxel, axis x/y/z) [counts]
force_E         (N, 3)        reference force of the fingertip on the object in {E} [N]
R_WE            (N, 3, 3)     fingertip rotation in {W} at the sample [-]
q               (N, 16)       hand joint positions, project order [rad]
tau             (N, 4)        torques applied to the finger's joints [N m]
contact_E       (N, 3)        contact point estimated from the raw counts, in {E} [m]
normal_E        (N, 3)        contact normal estimated from the raw counts, in {E} [-]
contact_valid   (N,)          whether that estimate was valid [bool]
spot            (N,)          contact spot (object placement) of the sample [-]
branch          (N,)          +1 loading, -1 unloading, 0 neither [-]
timestamp       (N,)          sample time [s]
==============  ============  ======================================================

and ``calibration_data.json`` beside it: ``format`` ("qpfinger-calibration-data"),
``format_version``, ``finger``, ``n_taxels``, ``n_samples`` and the free-form ``metadata``
(sensor and rig settings, qpfinger version) that made it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import CalibrationError, DataFileError, UnknownNameError
from qpfinger.resources import output_dir, write_atomic
from qpfinger.types import FINGERS, FloatArray

DATA_FORMAT = "qpfinger-calibration-data"
DATA_FORMAT_VERSION = 1
DATA_FILE = "calibration_data.npz"
META_FILE = "calibration_data.json"

_SHAPES: dict[str, tuple[int | str, ...]] = {
    "counts": ("N", "n", 3),
    "force_E": ("N", 3),
    "R_WE": ("N", 3, 3),
    "q": ("N", 16),
    "tau": ("N", 4),
    "contact_E": ("N", 3),
    "normal_E": ("N", 3),
    "contact_valid": ("N",),
    "spot": ("N",),
    "branch": ("N",),
    "timestamp": ("N",),
}
"""Array shapes of a data set (N samples, n taxels)."""


@dataclass
class CalibrationDataset:
    """Samples of one fingertip (see the module docstring for the arrays and units).

    Raises:
        UnknownNameError: unknown finger.
        CalibrationError: arrays of inconsistent shapes or non-finite values.
    """

    finger: str
    counts: FloatArray
    force_E: FloatArray
    R_WE: FloatArray
    q: FloatArray
    tau: FloatArray
    contact_E: FloatArray
    normal_E: FloatArray
    contact_valid: np.ndarray
    spot: np.ndarray
    branch: np.ndarray
    timestamp: FloatArray
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.finger not in FINGERS:
            raise UnknownNameError("finger", self.finger, FINGERS)
        counts = np.asarray(self.counts, dtype=np.float64)
        if counts.ndim != 3 or counts.shape[2] != 3:
            raise CalibrationError(
                f"calibration data counts must have shape (N, n_taxels, 3), got {counts.shape}"
            )
        n_samples, n_taxels = counts.shape[:2]
        sizes = {"N": n_samples, "n": n_taxels}
        for f in fields(self):
            if f.name not in _SHAPES:
                continue
            dtype = {"contact_valid": bool, "spot": np.int64, "branch": np.int8}.get(
                f.name, np.float64
            )
            arr = np.asarray(getattr(self, f.name), dtype=dtype)
            want = tuple(sizes[d] if isinstance(d, str) else d for d in _SHAPES[f.name])
            if arr.shape != want:
                raise CalibrationError(
                    f"calibration data {f.name} must have shape {want}, got {arr.shape}"
                )
            if arr.dtype == np.float64 and not np.isfinite(arr).all():
                raise CalibrationError(f"calibration data {f.name} contains NaN or Inf")
            setattr(self, f.name, arr)

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.counts.shape[0])

    @property
    def n_taxels(self) -> int:
        """Number of taxels n."""
        return int(self.counts.shape[1])

    def subset(self, mask: np.ndarray) -> CalibrationDataset:
        """The samples selected by a boolean mask or index array (same metadata)."""
        kw = {name: getattr(self, name)[mask] for name in _SHAPES}
        return CalibrationDataset(finger=self.finger, metadata=dict(self.metadata), **kw)

    # -- files -------------------------------------------------------------------------
    def save(self, folder: str | Path) -> Path:
        """Write the data set into ``folder`` (created): the npz and its JSON description.

        Raises:
            OutputPathError: ``folder`` is a file or not writable.
        """
        out = output_dir(folder, "calibration data folder")
        arrays = {name: getattr(self, name) for name in _SHAPES}
        write_atomic(out / DATA_FILE, lambda p: np.savez_compressed(p, **arrays))
        meta = {
            "format": DATA_FORMAT,
            "format_version": DATA_FORMAT_VERSION,
            "finger": self.finger,
            "n_taxels": self.n_taxels,
            "n_samples": self.n_samples,
            "metadata": self.metadata,
        }
        write_atomic(out / META_FILE, json.dumps(meta, indent=1) + "\n")
        return out

    @classmethod
    def load(cls, folder: str | Path) -> CalibrationDataset:
        """Read a data set written by :meth:`save`.

        Raises:
            DataFileError: the folder or a file is missing or unreadable.
            CalibrationError: another format or version, or arrays that do not match.
        """
        root = Path(folder).expanduser()
        if not root.is_dir():
            raise DataFileError(f"calibration data folder {root} does not exist")
        meta_path, data_path = root / META_FILE, root / DATA_FILE
        for p in (meta_path, data_path):
            if not p.is_file():
                raise DataFileError(
                    f"calibration data folder {root} has no {p.name} (write one with "
                    "`qpfinger calibrate collect`)"
                )
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DataFileError(f"{meta_path} cannot be read: {exc}") from None
        if not isinstance(meta, dict) or meta.get("format") != DATA_FORMAT:
            got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
            raise CalibrationError(
                f"{meta_path} is not a calibration data set: format {got!r}, expected "
                f"{DATA_FORMAT!r}"
            )
        if meta.get("format_version") != DATA_FORMAT_VERSION:
            raise CalibrationError(
                f"{meta_path}: calibration data format version {meta.get('format_version')!r}, "
                f"this qpfinger reads version {DATA_FORMAT_VERSION}"
            )
        try:
            with np.load(data_path, allow_pickle=False) as npz:
                missing = sorted(set(_SHAPES) - set(npz.files))
                if missing:
                    raise CalibrationError(f"{data_path} lacks the arrays {missing}")
                arrays = {name: npz[name] for name in _SHAPES}
        except (OSError, ValueError) as exc:
            raise DataFileError(f"{data_path} cannot be read: {exc}") from None
        data = cls(
            finger=str(meta.get("finger")), metadata=dict(meta.get("metadata", {})), **arrays
        )
        for key, got in (("n_taxels", data.n_taxels), ("n_samples", data.n_samples)):
            if meta.get(key) != got:
                raise CalibrationError(
                    f"{meta_path} says {key} = {meta.get(key)!r}, {data_path} holds {got}"
                )
        return data
