"""Scenario and suite files: validation, placement geometry, the shipped suites."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError
from qpfinger.hand import HandModel
from qpfinger.resources import data_dir, read_toml
from qpfinger.scenario import (
    contact_point_on_tip,
    is_grasp_suite,
    load_grasp_suite,
    load_suite,
    parse_suite,
)
from qpfinger.simulation.scenario_world import build_episode

MINIMAL = {"name": "s", "finger": "index", "approach": {"q_contact": [0, 0.6, 0.6, 0.5]}}


def _suite(**over: object) -> dict:
    return {"scenario": [{**MINIMAL, **over}]}


def test_default_suite_covers_what_it_promises() -> None:
    suite = load_suite("default.toml")
    sc = suite.scenarios
    assert len(sc) >= 12
    assert {"index", "thumb"} <= {s.finger for s in sc}
    assert {"box", "cylinder", "sphere"} <= {s.object.shape for s in sc}
    assert {"pad_centre", "near_tip", "side"} <= {s.approach.contact_location for s in sc}
    assert sum(s.sensor.calibrated for s in sc) >= 3
    assert sum(not s.sensor.calibrated for s in sc) > len(sc) / 2
    assert all(0.5 <= s.object.friction <= 1.0 for s in sc)
    outside = [
        s
        for s in sc
        if s.target.frame == "normal" and abs(s.target.angle) > math.atan(s.friction_estimate)
    ]
    relative = [s for s in sc if s.target.frame == "relative"]
    assert len(outside) >= 2
    assert all(0.2 <= abs(s.target.angle) <= 0.6 for s in relative)
    assert all(abs(s.target.angle) < math.atan(s.friction_estimate) for s in relative)


def test_every_shipped_suite_loads() -> None:
    paths = sorted((data_dir("sim") / "suites").glob("*.toml"))
    assert paths
    for p in paths:  # a grasp suite (kind = "grasp") through its own loader
        suite = load_grasp_suite(p) if is_grasp_suite(read_toml(p, "suite")) else load_suite(p)
        assert suite.scenarios


def test_unknown_key_lists_the_valid_keys() -> None:
    with pytest.raises(ConfigError, match=r"unknown key 'object.colour'.*friction"):
        parse_suite(_suite(object={"colour": "red"}))
    with pytest.raises(ConfigError, match=r"unknown key 'speed'.*finger"):
        parse_suite(_suite(speed=3))
    with pytest.raises(ConfigError, match="valid: kind, name, description, defaults, scenario"):
        parse_suite({"scenarios": []})


def test_out_of_range_values_are_rejected() -> None:
    with pytest.raises(ConfigError, match=r"object\.friction"):
        parse_suite(_suite(object={"friction": -0.2}))
    with pytest.raises(ConfigError, match="duration"):
        parse_suite(_suite(duration=0.0))
    with pytest.raises(ConfigError, match="finger"):
        parse_suite(_suite(finger="pinky"))
    with pytest.raises(ConfigError, match=r"sensor\.rate_hz"):
        parse_suite(_suite(sensor={"rate_hz": -5}))
    with pytest.raises(ConfigError, match="missing key 'approach'"):
        parse_suite({"scenario": [{"name": "x", "finger": "index"}]})
    with pytest.raises(ConfigError, match="duplicate"):
        parse_suite({"scenario": [MINIMAL, MINIMAL]})


def test_files_errors(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match="not found"):
        load_suite(tmp_path / "nope.toml")
    with pytest.raises(DataFileError, match="shipped ones are: default, faults, grasp, regression"):
        load_suite("defualt")

    bad = tmp_path / "bad.toml"
    bad.write_text("[[scenario]\nname = ")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_suite(bad)
    with pytest.raises(UnknownNameError, match="index_flat_pad"):
        load_suite("default.toml").get("nope")


def test_defaults_merge_under_scenarios() -> None:
    suite = parse_suite(
        {
            "defaults": {"duration": 2.0, "sensor": {"calibrated": True}},
            "scenario": [MINIMAL, {**MINIMAL, "name": "t", "duration": 3.0}],
        }
    )
    assert [s.duration for s in suite.scenarios] == [2.0, 3.0]
    assert all(s.sensor.calibrated for s in suite.scenarios)


@pytest.mark.parametrize("location", ["pad_centre", "near_tip", "side"])
def test_contact_points_lie_on_the_capsule(location: str) -> None:
    r, hl, zc = 0.012, 0.010, -0.0077
    p, n = contact_point_on_tip(location, r, hl, zc)
    axis_pt = np.array([0.0, 0.0, np.clip(p[2], zc - hl, zc + hl)])
    assert np.linalg.norm(p - axis_pt) == pytest.approx(r)
    np.testing.assert_allclose(n, (p - axis_pt) / r, atol=1e-12)
    assert n[0] > 0.5  # on the palmar (sensorised) side


@pytest.mark.parametrize(
    "shape,size",
    [
        ("box", (0.02, 0.02, 0.01)),
        ("sphere", (0.02,)),
        ("cylinder", (0.015, 0.03)),
        ("capsule", (0.01, 0.02)),
    ],
)
def test_object_is_placed_touching_the_fingertip(
    hand_model: HandModel, shape: str, size: tuple
) -> None:
    suite = parse_suite(_suite(object={"shape": shape, "size": list(size), "gap": -1e-4}))
    sc = suite.scenarios[0]
    setup = build_episode(sc, hand_model)
    q = setup.q_start.copy()
    q[:4] = sc.approach.q_contact
    setup.world.reset(q)
    import mujoco

    d = setup.world.data
    mujoco.mj_forward(setup.world.model, d)
    dists = [d.contact[i].dist for i in range(d.ncon)]
    assert dists, "at q_contact the fingertip must touch the object"
    assert all(abs(x + 1e-4) < 2e-5 for x in dists), dists  # the planned 0.1 mm penetration
    setup.world.reset(setup.q_start)  # the start is open: no contact yet
    assert setup.world.contacts("index") == []


def test_shipped_files_by_bare_name() -> None:
    from qpfinger.control.factory import build_controller

    assert load_suite("default").get("index_flat_pad").finger == "index"
    assert build_controller("qp_no_pivot").name == "qp_no_pivot"


@pytest.mark.parametrize("mode", ["none", "ideal", "reference", "in_situ"])
def test_sensor_calibration_modes(mode: str) -> None:
    sc = parse_suite(_suite(sensor={"calibration": mode})).scenarios[0]
    assert sc.sensor.calibration == mode
    assert sc.sensor.calibrated == (mode == "ideal")  # the old meaning: the ideal sensor
    assert sc.sensor.in_newtons == (mode != "none")
    assert sc.model_dump()["sensor"]["calibration"] == mode
    assert parse_suite(_suite()).scenarios[0].sensor.calibration == "none"


def test_sensor_calibration_file_and_bad_values(tmp_path: Path) -> None:
    f = tmp_path / "cal.json"
    f.write_text("{}")
    assert parse_suite(_suite(sensor={"calibration": str(f)})).scenarios[0].sensor.calibration == (
        str(f)
    )
    with pytest.raises(ConfigError, match="none, ideal, reference, in_situ nor an existing"):
        parse_suite(_suite(sensor={"calibration": "refrence"}))
    with pytest.raises(ConfigError, match="contradicts calibration = 'reference'"):
        parse_suite(_suite(sensor={"calibrated": True, "calibration": "reference"}))
    with pytest.raises(ConfigError, match="true or false"):
        parse_suite(_suite(sensor={"calibrated": "yes"}))


def test_the_old_calibrated_key_is_an_alias_per_table() -> None:
    """calibrated = true | false still reads as "ideal" | "none"; a scenario's key overrides
    the defaults' whichever of the two each uses."""
    assert parse_suite(_suite(sensor={"calibrated": True})).scenarios[0].sensor.calibration == (
        "ideal"
    )
    over = parse_suite(
        {"defaults": {"sensor": {"calibrated": False}}, **_suite(sensor={"calibration": "in_situ"})}
    )
    assert over.scenarios[0].sensor.calibration == "in_situ"
    back = parse_suite(
        {
            "defaults": {"sensor": {"calibration": "reference"}},
            **_suite(sensor={"calibrated": True}),
        }
    )
    assert back.scenarios[0].sensor.calibration == "ideal"
    shipped = load_suite("default.toml")
    assert {s.sensor.calibration for s in shipped.scenarios} == {"none", "ideal"}
