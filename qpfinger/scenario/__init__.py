"""Scenarios: what one episode is (finger, object, approach, target, sensor, mismatch, rates,
faults, seed), as validated TOML data. Consumed by ``simulation/`` (and by the studies of
``experiments/``); it depends on the core only."""

from qpfinger.scenario.schema import (
    CALIBRATION_MODES,
    ApproachConfig,
    ControlConfig,
    FaultsConfig,
    MismatchConfig,
    ObjectConfig,
    Scenario,
    SensorConfig,
    Suite,
    TargetConfig,
    contact_point_on_tip,
    default_suite_path,
    load_suite,
    parse_suite,
)

__all__ = [
    "CALIBRATION_MODES",
    "ApproachConfig",
    "ControlConfig",
    "FaultsConfig",
    "MismatchConfig",
    "ObjectConfig",
    "Scenario",
    "SensorConfig",
    "Suite",
    "TargetConfig",
    "contact_point_on_tip",
    "default_suite_path",
    "load_suite",
    "parse_suite",
]
