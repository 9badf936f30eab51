"""One call from a calibration data set to a :class:`TactileCalibration`: the labels (the
reference sensor's forces, or the in-situ estimates from the joint torques), the fit, and the
record of how it was made."""

from __future__ import annotations

from qpfinger.calibration.calibration_file import SOURCES, TactileCalibration
from qpfinger.calibration.dataset import CalibrationDataset
from qpfinger.calibration.fit import FitSettings, fit_force_map
from qpfinger.calibration.in_situ import InSituSettings, in_situ_forces
from qpfinger.exceptions import UnknownNameError
from qpfinger.hand.hand_model import HandModel
from qpfinger.tactile.taxel_layout import TaxelLayout


def fit_calibration(
    data: CalibrationDataset,
    source: str = "reference",
    layout: TaxelLayout | None = None,
    hand: HandModel | None = None,
    fit: FitSettings | None = None,
    in_situ: InSituSettings | None = None,
) -> TactileCalibration:
    """Fit the calibration of a data set's fingertip.

    Args:
        data: the data set.
        source: "reference" (fit to the force/torque sensor's forces) or "in_situ" (fit to
            the forces estimated from the joint torques, :func:`in_situ_forces`).
        layout: the fingertip's taxel layout (default: the bundled one).
        hand: the hand model of the in-situ estimates (default: the bundled hand).
        fit, in_situ: settings.

    Raises:
        UnknownNameError: unknown source.
        CalibrationError: a data set the fit refuses (the message says why).
    """
    if source not in SOURCES:
        raise UnknownNameError("calibration source", source, SOURCES)
    fit = fit or FitSettings()
    if layout is None:
        layout = TaxelLayout.load(data.finger)
    stats: dict[str, object] = {}
    if source == "reference":
        labels = data.force_E
    else:
        hand = hand or HandModel()
        est = in_situ_forces(data, hand, in_situ)
        labels = est.force_E
        stats["in_situ"] = {
            "torque_bias": est.bias.tolist(),
            "residual_median": float(sorted(est.residual)[len(est.residual) // 2]),
            "settings": (in_situ or InSituSettings()).__dict__,
        }
    result = fit_force_map(data, labels, layout, fit)
    stats.update({"settings": fit.to_json(), "alpha": result.alpha, "stats": result.stats})
    return TactileCalibration(
        force_map=result.force_map,
        source=source,
        activity_threshold=fit.activity_threshold,
        sensor=dict(data.metadata.get("sensor", {})),
        fit=stats,
    )
