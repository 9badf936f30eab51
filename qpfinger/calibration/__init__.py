"""Tactile calibration: from uSkin counts to Newtons.

A calibration learns, from frames paired with the forces that made them, a per-taxel map
counts -> Newtons (:class:`qpfinger.tactile.TaxelForceMap`) that the contact estimator applies
per frame. The forces come from a reference force/torque sensor, or, in situ, from the hand's
own joint torques (J_c^T f = tau - g over many quasi-static poses). This package learns from
and applies to frames, whoever made them: the rig that makes them in simulation is
:mod:`qpfinger.simulation.calibration_rig`.

* :class:`CalibrationDataset`: the samples (counts, reference force, q, tau, contact point).
* :func:`fit_calibration`: labels and fit (scikit-learn ridge), a :class:`TactileCalibration`.
* :class:`TactileCalibration`: the fitted map and its JSON file (schema-checked on load).
* :func:`in_situ_forces`: the contact forces from the joint torques.
"""

from qpfinger.calibration.calibrate import fit_calibration
from qpfinger.calibration.calibration_file import (
    CALIBRATION_FORMAT,
    CALIBRATION_FORMAT_VERSION,
    SOURCES,
    TactileCalibration,
)
from qpfinger.calibration.dataset import CalibrationDataset
from qpfinger.calibration.fit import FitResult, FitSettings, check_dataset, fit_force_map
from qpfinger.calibration.in_situ import InSituEstimate, InSituSettings, in_situ_forces

__all__ = [
    "CALIBRATION_FORMAT",
    "CALIBRATION_FORMAT_VERSION",
    "SOURCES",
    "CalibrationDataset",
    "FitResult",
    "FitSettings",
    "InSituEstimate",
    "InSituSettings",
    "TactileCalibration",
    "check_dataset",
    "fit_calibration",
    "fit_force_map",
    "in_situ_forces",
]
