"""Grasp scenarios: the schema's bad input, the pre-grasp in which every fingertip touches the
free object in MuJoCo, the object's pose and twist in the world, the checks said before
running (a pre-grasp that does not touch, an object too heavy for the torques)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from qpfinger.exceptions import ConfigError
from qpfinger.hand import HandModel
from qpfinger.scenario import GraspScenario, load_grasp_suite, load_suite, parse_grasp_suite
from qpfinger.simulation.grasp_world import build_grasp_episode, check_torques

PINCH = {
    "name": "pinch",
    "fingers": ["thumb", "index"],
    "object": {"shape": "sphere", "size": [0.02], "mass": 0.05, "friction": 0.8},
    "contacts": {
        "thumb": {"target": {"frame": "normal", "angle": 0.0, "normal_force": 1.0}},
        "index": {"target": {"frame": "normal", "angle": 0.1, "normal_force": 1.0}},
    },
}


def grasp(**over: object) -> GraspScenario:
    return parse_grasp_suite({"kind": "grasp", "scenario": [{**PINCH, **over}]}).scenarios[0]


@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel.load()


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"fingers": ["thumb", "thumb"]}, r"fingers \['thumb'\] are named twice"),
        ({"fingers": ["thumb", "index", "middle"]}, r"finger\(s\) \['middle'\] have no target"),
        ({"fingers": ["thumb"]}, r"contacts \['index'\] are not fingers of the grasp"),
        ({"fingers": ["thumb", "pinky"]}, "fingers.1"),
        ({"object": {"shape": "sphere", "size": [0.02, 0.01]}}, "a sphere takes 1 size"),
        ({"object": {"shape": "sphere", "mass": -1.0}}, "object.mass"),
        ({"contacts": {"thumb": {"target": {}, "grip": 1}, "index": {"target": {}}}},
         "unknown key 'contacts.thumb.grip'; valid keys here: location, target, q_pregrasp"),
        ({"faults": {"finger": "ring"}}, "faults.finger 'ring' is not a finger of the grasp"),
        ({"colour": "red"}, "unknown key 'colour'"),
    ],
)  # fmt: skip
def test_bad_grasp_scenarios_are_refused_with_the_key_named(over: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        grasp(**over)


def test_grasp_and_finger_suites_are_told_apart(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r'kind must be "finger" here.*load_grasp_suite'):
        load_suite("grasp")
    with pytest.raises(ConfigError, match='a grasp suite says kind = "grasp"'):
        parse_grasp_suite({"scenario": [PINCH]})


def test_the_grasp_suite_covers_the_grasp_space() -> None:
    suite = load_grasp_suite("grasp")
    assert len(suite.scenarios) >= 12
    sets = {tuple(sorted(s.fingers)) for s in suite.scenarios}
    assert {("index", "thumb"), ("middle", "thumb"), ("index", "middle", "thumb"),
            ("index", "middle", "ring", "thumb")} <= sets  # fmt: skip
    assert {s.object.shape for s in suite.scenarios} == {"box", "cylinder", "sphere", "capsule"}
    masses = [s.object.mass for s in suite.scenarios]
    frictions = [s.object.friction for s in suite.scenarios]
    # 20-120 g: heavier objects need more than the thumb's medial joint gives (0.225 N m) in
    # these pre-grasps, and are refused before running (test below)
    assert min(masses) == 0.02 and max(masses) >= 0.1
    assert min(frictions) >= 0.4 and max(frictions) <= 1.2
    calibrations = {s.sensor.calibration for s in suite.scenarios}
    assert {"none", "ideal", "reference"} <= calibrations
    assert any(s.faults.bump_at > 0 for s in suite.scenarios)
    assert any(s.faults.friction_drop_at > 0 for s in suite.scenarios)
    assert any(s.faults.finger == "index" and s.faults.freeze_sensor_at > 0
               for s in suite.scenarios)  # fmt: skip


@pytest.mark.parametrize("name", ["pinch_thumb_index_box", "tripod_capsule",
                                  "four_finger_sphere_120g"])  # fmt: skip
def test_every_fingertip_touches_the_free_object_at_the_pregrasp(
    hand: HandModel, name: str
) -> None:
    sc = load_grasp_suite("grasp").get(name)
    setup = build_grasp_episode(sc, hand)
    check_torques(sc, hand, setup)
    world = setup.world
    world.reset(setup.q_start)
    for f in sc.fingers:
        cs = world.contacts(f)
        assert cs, f"{f} does not touch"
        n = np.mean([c.normal for c in cs], axis=0)
        # MuJoCo's contact normal agrees with the planned surface normal (into the object)
        assert float(n @ -setup.surface_normals[f]) >= 0.9
    # the object's pose and twist, from the world: at rest where it was placed
    pos, R = world.object_pose("object")
    np.testing.assert_allclose(pos, setup.obj.position, atol=1e-12)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    v, w = world.object_twist("object")
    assert np.all(v == 0.0) and np.all(w == 0.0)
    # a bump moves it: the twist is the free body's
    world.push_object("object", np.array([0.0, 5.0, 0.0]))
    world.set_torques(np.zeros(16))
    world.step_physics(5)
    v, w = world.object_twist("object")
    body = world.object_body["object"]
    assert v[1] > 0.0
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(world.model, world.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
    np.testing.assert_allclose(np.concatenate([w, v]), vel, rtol=0.0, atol=0.0)


def test_a_pregrasp_that_does_not_touch_is_refused_before_running(hand: HandModel) -> None:
    far = grasp(object={"shape": "sphere", "size": [0.02], "position": [0.3, 0.0, 0.0]})
    with pytest.raises(ConfigError, match=r"pre-grasp does not touch: finger \w+'s fingertip"):
        build_grasp_episode(far, hand)


def test_an_object_too_heavy_for_the_torques_is_refused_before_running(hand: HandModel) -> None:
    heavy = grasp(
        object={"shape": "sphere", "size": [0.02], "mass": 0.3, "friction": 1.2},
        contacts={f: {"target": {"frame": "normal", "angle": 0.0, "normal_force": 3.0}}
                  for f in ("thumb", "index")},
    )  # fmt: skip
    setup = build_grasp_episode(heavy, hand)
    with pytest.raises(ConfigError, match=r"needs at least \d\.\d{3} N m on \w+ joint \d \(its "
                                          r"limit is \d\.\d{3} N m\)"):  # fmt: skip
        check_torques(heavy, hand, setup)
    slippery = grasp(object={"shape": "sphere", "size": [0.02], "mass": 0.3, "friction": 0.15})
    with pytest.raises(ConfigError, match=r"cannot be held at friction 0\.15"):
        check_torques(slippery, hand, build_grasp_episode(slippery, hand))


def test_a_bad_grasp_suite_exits_2_at_the_cli(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'kind = "grasp"\n[[scenario]]\nname = "x"\nfingers = ["thumb", "thumb"]\n'
        "[scenario.contacts.thumb]\ntarget = { angle = 0.0 }\n"
    )
    out = subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", "compare", "--suite", str(bad),
         "--out", str(tmp_path / "run")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    lines = [x for x in out.stderr.strip().splitlines() if x]
    assert len(lines) == 1 and "named twice" in lines[0]
