"""The estimator a scenario's sensor calibration asks for, with fitted calibrations cached.

:func:`calibrated_estimator` is the one call of a closed loop: given the fingertip's layout,
the simulated sensor's settings and the scenario's ``[sensor] calibration`` mode, it returns
the ready :class:`~qpfinger.tactile.ContactEstimator` and whether its forces are in Newtons:

* ``"none"``: raw counts (the paper's pseudo-force);
* ``"ideal"``: the ideal sensor's unit gains (the sensor must be built with
  ``calibrated = True``: ``SensorConfig.calibrated``);
* ``"reference"`` / ``"in_situ"``: a calibration fitted for THIS sensor (finger, seed and
  transduction settings) on the calibration rig (:mod:`qpfinger.simulation.calibration_rig`:
  a sphere indenter on a simulated Nano17, a grid of spots, loading and unloading), with the
  reference forces or the in-situ estimates from the joint torques. The rig's contacts are
  its own (a 6 mm sphere, grid spots, staircase levels): disjoint from any episode's and from
  the held-out evaluation's;
* a path: that calibration file (checked against the finger and taxel count).

Fitted calibrations are cached as their JSON files, and the rig's physics (independent of
the sensor) as npz recordings, in the user cache folder: ``$QPFINGER_CACHE_DIR``, else
``$XDG_CACHE_HOME/qpfinger``, else ``~/.cache/qpfinger`` (never the package folder, which may
be read-only). A calibration's key hashes the finger, the sensor settings that shape its
counts (all but ``rate_hz`` and ``latency_s``: a sensor is calibrated once and read at any
rate), the rig and fit settings, the calibration source, the qpfinger version and the source
of the modules that make it. The first
calibration of a finger records the rig (about 4 s), each further one replays and fits (about
1-2 s). Files are written atomically: parallel episodes may fit the same calibration at once.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

from qpfinger.calibration import FitSettings, InSituSettings, TactileCalibration, fit_calibration
from qpfinger.exceptions import CalibrationError, ConfigError, DataFileError, QPFingerError
from qpfinger.hand.hand_model import HandModel
from qpfinger.resources import package_version
from qpfinger.scenario import CALIBRATION_MODES, Scenario
from qpfinger.simulation.calibration_rig import (
    RECORDING_FORMAT_VERSION,
    RigRecording,
    RigSettings,
    record_presses,
    replay,
)
from qpfinger.tactile.contact_estimator import ContactEstimator
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.tactile.xela_sensor import TactileSensorSettings

_RATE_FIELDS = ("rate_hz", "latency_s")
"""Sensor settings that do not change the counts of a sample (not part of a calibration)."""


def cache_dir() -> Path:
    """The user cache folder of qpfinger (see the module docstring); not created here."""
    env = os.environ.get("QPFINGER_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "qpfinger"


def _digest(payload: dict[str, object]) -> str:
    payload = {**payload, "code": _code_digest()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


@functools.cache
def _code_digest() -> str:
    """A hash of the source of the modules that make a calibration (sensor model, rig, map,
    fit, in-situ estimate): a cache entry of another code version is never reused, even
    between two releases."""
    import qpfinger.calibration.fit
    import qpfinger.calibration.in_situ
    import qpfinger.simulation.calibration_rig
    import qpfinger.tactile.taxel_force_map
    import qpfinger.tactile.xela_sensor

    h = hashlib.sha256()
    for mod in (
        qpfinger.tactile.xela_sensor,
        qpfinger.tactile.taxel_force_map,
        qpfinger.simulation.calibration_rig,
        qpfinger.calibration.fit,
        qpfinger.calibration.in_situ,
    ):
        path = getattr(mod, "__file__", None)
        if path:
            with contextlib.suppress(OSError):
                h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]


def rig_recording(
    finger: str,
    rig: RigSettings | None = None,
    hand: HandModel | None = None,
    use_cache: bool = True,
) -> RigRecording:
    """The calibration rig's recording of one fingertip, from the cache or recorded now."""
    cfg = rig or RigSettings()
    key = _digest(
        {
            "finger": finger,
            "rig": cfg.to_json(),
            "format": RECORDING_FORMAT_VERSION,
            "qpfinger": package_version("qpfinger"),
        }
    )
    path = cache_dir() / "calibration" / f"rig_{finger}_{key}.npz"
    if use_cache and path.is_file():
        try:
            return RigRecording.load(path)
        except DataFileError:
            pass  # a stale or broken cache entry: record again
    rec = record_presses(finger, cfg, hand)
    if use_cache:
        with contextlib.suppress(OSError):  # an unwritable cache only costs time
            rec.save(path)
    return rec


def sensor_calibration(
    finger: str,
    settings: TactileSensorSettings,
    source: str,
    rig: RigSettings | None = None,
    fit: FitSettings | None = None,
    in_situ: InSituSettings | None = None,
    hand: HandModel | None = None,
    use_cache: bool = True,
) -> TactileCalibration:
    """The calibration of one sensor (finger + settings) from the rig, cached.

    Args:
        finger: the fingertip.
        settings: the (uncalibrated) sensor's settings, its seed included.
        source: "reference" or "in_situ".
        rig, fit, in_situ: protocol and fit settings (defaults: the package's).
        hand: the hand model (default: the bundled hand).
        use_cache: read and write the cache folder.

    Raises:
        CalibrationError: the rig's data cannot be fitted (it can with the defaults).
    """
    rig = rig or RigSettings()
    fit = fit or FitSettings()
    sensor = {k: v for k, v in asdict(settings).items() if k not in _RATE_FIELDS}
    key = _digest(
        {
            "finger": finger,
            "sensor": sensor,
            "rig": rig.to_json(),
            "fit": fit.to_json(),
            "in_situ": asdict(in_situ or InSituSettings()) if source == "in_situ" else None,
            "source": source,
            "qpfinger": package_version("qpfinger"),
        }
    )
    path = cache_dir() / "calibration" / f"{source}_{finger}_seed{settings.seed}_{key}.json"
    if use_cache and path.is_file():
        try:
            return TactileCalibration.load(path, finger=finger)
        except (DataFileError, ValueError):
            pass  # stale or broken: fit again
    hand = hand or HandModel()
    layout = TaxelLayout.load(finger, description=hand.description)
    data = replay(rig_recording(finger, rig, hand, use_cache), settings, layout)
    cal = fit_calibration(data, source, layout, hand, fit, in_situ)
    if use_cache:
        with contextlib.suppress(OSError):
            cal.save(path)
    return cal


def calibrated_estimator(
    layout: TaxelLayout,
    settings: TactileSensorSettings,
    mode: str,
    hand: HandModel | None = None,
    use_cache: bool = True,
) -> tuple[ContactEstimator, bool]:
    """The contact estimator of a sensor read in a calibration mode (module docstring).

    Args:
        layout: the fingertip's taxel layout.
        settings: the settings of the simulated sensor that makes the frames (for
            ``"ideal"`` it must be the ideal sensor, ``calibrated = True``).
        mode: ``"none"``, ``"ideal"``, ``"reference"``, ``"in_situ"`` or a calibration file.
        hand: the hand model of the rig and of the in-situ estimates (default: bundled).
        use_cache: read and write the cache folder.

    Returns:
        (estimator, True when its forces are in Newtons).

    Raises:
        ConfigError: ``"ideal"`` with an uncalibrated sensor, or an empty mode.
        DataFileError, CalibrationError: a calibration file that is missing, of another
            format, finger or taxel count.
    """
    full_scale = settings.full_scale
    if mode == "none":
        return ContactEstimator(layout, full_scale=full_scale), False
    if mode == "ideal":
        if not settings.calibrated:
            raise ConfigError(
                "calibration 'ideal' reads the ideal sensor: build it with "
                "TactileSensorSettings(calibrated=True)"
            )
        return ContactEstimator(layout, settings.gain_normal, full_scale=full_scale), True
    if mode in ("reference", "in_situ"):
        cal = sensor_calibration(layout.finger, settings, mode, hand=hand, use_cache=use_cache)
        return cal.estimator(layout, full_scale), True
    if not mode.strip():
        raise ConfigError(f"calibration must be one of {', '.join(CALIBRATION_MODES)} or a file")
    cal = TactileCalibration.load(mode, finger=layout.finger, n_taxels=layout.n_taxels)
    return cal.estimator(layout, full_scale), True


def check_calibrations(scenarios: Iterable[Scenario]) -> None:
    """Check, before any episode runs, that every calibration file the scenarios name fits
    the scenario's fingertip (format, finger and taxel count), as :func:`calibrated_estimator`
    would check it in the episode: a comparison or a sweep refuses such a run up front
    instead of recording an error row for every episode.

    Raises:
        CalibrationError: the first file that cannot be read or does not fit, with the
            scenario that names it.
    """
    seen: set[tuple[str, str]] = set()
    for sc in scenarios:
        mode = sc.sensor.calibration
        if mode in CALIBRATION_MODES or (mode, sc.finger) in seen:
            continue
        seen.add((mode, sc.finger))
        layout = TaxelLayout.load(sc.finger)
        try:
            TactileCalibration.load(mode, finger=layout.finger, n_taxels=layout.n_taxels)
        except QPFingerError as exc:
            raise CalibrationError(f"scenario {sc.name!r}: {exc}") from exc
