"""Scenarios: what one episode is (finger, object, approach, target, sensor, mismatch, rates,
faults, seed; or, for a grasp, several fingers holding a free object with one target per
contact), as validated TOML data. Consumed by ``simulation/`` (and by the studies of
``experiments/``); it depends on the core only."""

from qpfinger.scenario.grasp import (
    GraspContactConfig,
    GraspFaultsConfig,
    GraspObjectConfig,
    GraspScenario,
    GraspSuite,
    is_grasp_suite,
    load_grasp_suite,
    parse_grasp_suite,
)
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
    "GraspContactConfig",
    "GraspFaultsConfig",
    "GraspObjectConfig",
    "GraspScenario",
    "GraspSuite",
    "MismatchConfig",
    "ObjectConfig",
    "Scenario",
    "SensorConfig",
    "Suite",
    "TargetConfig",
    "contact_point_on_tip",
    "default_suite_path",
    "is_grasp_suite",
    "load_grasp_suite",
    "load_suite",
    "parse_grasp_suite",
    "parse_suite",
]
