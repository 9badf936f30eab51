"""Tactile fingertips: taxel layout, simulated Xela uSkin sensor, contact estimation.

Data flow: ground-truth contacts of a fingertip (from the simulation) --> :class:`XelaSensor`
(150 Hz, latency, noise, uncalibrated gains) --> :class:`qpfinger.types.TactileFrame` (30 x 3
counts) --> :class:`ContactEstimator` --> :class:`qpfinger.types.ContactEstimate` (contact
frame {C} in {E}, pseudo-force in {C} and {W}, valid flag).

The accuracy evaluation against MuJoCo is a study of :mod:`qpfinger.experiments.tactile_evaluation`
(it runs the simulator); the picture of a frame is in :mod:`qpfinger.tactile.plot` (imported on
demand: it pulls in matplotlib).
"""

from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.sensor_spec import SensorSpec
from qpfinger.tactile.taxel_force_map import TaxelForceMap
from qpfinger.tactile.taxel_layout import (
    CSV_COLUMNS,
    N_TAXELS,
    CapsuleSurface,
    TaxelLayout,
    generate_layout,
    read_layout_csv,
    render_layout_csv,
)
from qpfinger.tactile.taxel_region import TaxelRegion
from qpfinger.tactile.xela_sensor import TactileSensorSettings, XelaSensor

__all__ = [
    "CSV_COLUMNS",
    "N_TAXELS",
    "CapsuleSurface",
    "ContactEstimator",
    "SensorSpec",
    "TactileSensorSettings",
    "TaxelForceMap",
    "TaxelLayout",
    "TaxelRegion",
    "XelaSensor",
    "generate_layout",
    "read_layout_csv",
    "render_layout_csv",
]
