"""The control loop below the worlds: a scripted world (a test double of the WORLD only)
drives the real loop, perception and controllers; every finger in one observation; bad input;
the controller log alone through the metrics and out to MCAP."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from qpfinger.control import build_controller
from qpfinger.exceptions import InputError
from qpfinger.experiments.metrics import GROUND_TRUTH_METRICS, NEEDS_GROUND_TRUTH, episode_metrics
from qpfinger.hand import HandModel
from qpfinger.loop import ControllerLog, ControlLoop, FingerLoop, HoldController, TargetSpec
from qpfinger.loop.mcap_export import export_mcap
from qpfinger.perception import ForceFilter, ModelResidualMonitor, PerceptionChain
from qpfinger.scenario import parse_suite
from qpfinger.simulation.episode_log import EpisodeLog
from qpfinger.simulation.runner import run_episode
from qpfinger.stability import StabilityClassifier
from qpfinger.tactile import ContactEstimator, SensorSpec, TaxelLayout
from qpfinger.types import JointState, TactileFrame

SCENARIO = {
    "name": "replay",
    "finger": "index",
    "duration": 1.2,
    "seed": 5,
    "object": {"shape": "box", "size": [0.02, 0.02, 0.01], "friction": 0.8},
    "approach": {"q_contact": [0.0, 0.6, 0.6, 0.5]},
    "target": {"frame": "normal", "angle": 0.2},
}


class ScriptedWorld:
    """A world that plays back what a recorded run measured (joint states, tactile frames),
    tick by tick: no physics, no MuJoCo. It stands in for the WORLD only: the loop, its
    perception and its controllers are the real ones."""

    def __init__(self, ticks: list[tuple[float, JointState, dict[str, TactileFrame | None]]]):
        self.ticks = ticks

    def run(self, loop: ControlLoop) -> list[np.ndarray]:
        return [loop.tick(t, state, frames).copy() for t, state, frames in self.ticks]


def _fresh_loop(recorded: ControlLoop, recipe: str) -> ControlLoop:
    """A new loop with new perception and a new controller, configured as ``recorded``."""
    spec = recorded.finger("index")
    p = spec.perception
    hand = HandModel()
    mm = p.model_monitor
    assert mm is not None
    perception = PerceptionChain(
        "index", hand, p.estimator, StabilityClassifier.default(),
        SensorSpec(p.monitor.rate_hz, 30, p.monitor.full_scale, p.monitor.noise_std).monitor(),
        ModelResidualMonitor(mm.damping), p.pad_point_E, ForceFilter(),
    )  # fmt: skip
    finger = FingerLoop("index", build_controller(recipe), perception, spec.target,
                        spec.q_target, spec.friction_estimate, spec.limits)  # fmt: skip
    return ControlLoop(hand, [finger], recorded.q_hold)


@pytest.mark.parametrize("recipe", ["qp_direction.toml"])
def test_a_scripted_world_gets_the_torques_of_the_mujoco_runner(recipe: str) -> None:
    scenario = parse_suite({"scenario": [SCENARIO]}).scenarios[0]
    ticks: list[tuple[float, JointState, dict[str, TactileFrame | None]]] = []
    sent: list[np.ndarray] = []
    loops: list[ControlLoop] = []

    def tap(loop, t, state, frames, tau) -> None:  # type: ignore[no-untyped-def]
        if not loops:
            loops.append(loop)
        ticks.append((t, JointState(state.q.copy(), state.v.copy(), state.t), dict(frames)))
        sent.append(tau.copy())

    log = run_episode(scenario, build_controller(recipe), tap=tap)
    assert log.n == len(sent) and 1 in log["phase"]  # the run reached the direction phase
    replayed = ScriptedWorld(ticks).run(_fresh_loop(loops[0], recipe))
    # the same computation on the same inputs: the same torques, all 16 of them
    np.testing.assert_allclose(np.array(replayed), np.array(sent), rtol=0.0, atol=1e-12)
    held = np.ones(16, dtype=bool)
    held[0:4] = False
    assert np.any(np.array(sent)[:, held] != 0.0)  # the other fingers were held


def _two_finger_loop(hand: HandModel) -> ControlLoop:
    fingers = []
    for name, recipe in (("index", "qp_direction.toml"), ("thumb", "paper_proportional.toml")):
        layout = TaxelLayout.load(name, description=hand.description)
        perception = PerceptionChain(
            name, hand, ContactEstimator(layout), StabilityClassifier.default(),
            SensorSpec(150.0, layout.n_taxels).monitor(),
            ModelResidualMonitor(hand.model.damping[hand.idx_v[hand.description.finger_slice(name)]]),
        )  # fmt: skip
        s = hand.description.finger_slice(name)
        q_target = hand.neutral()[s] + 0.1
        fingers.append(FingerLoop(name, build_controller(recipe), perception, TargetSpec(),
                                  q_target, 0.7))  # fmt: skip
    return ControlLoop(hand, fingers, hand.neutral(), HoldController(2.0, 0.05))


def _state(hand: HandModel, t: float, dq: float = 0.0) -> JointState:
    return JointState(hand.neutral() + dq, np.full(16, 0.01), t)


def test_two_controlled_fingers_in_one_hand_observation(hand_model: HandModel) -> None:
    loop = _two_finger_loop(hand_model)
    for k in range(4):
        t = 0.003 * k
        tau = loop.tick(t, _state(hand_model, t, 0.02 * k), {"index": None, "thumb": None})
        obs = loop.observation
        assert obs is not None and obs.controlled == ("index", "thumb") and obs.held == (
            "middle", "ring")  # fmt: skip
        for name in ("index", "thumb"):
            o = obs[name]
            s = hand_model.description.finger_slice(name)
            assert o.finger == name and o.kinematics.finger == name
            np.testing.assert_array_equal(o.kinematics.q, obs.joint_state.q[s])
            np.testing.assert_array_equal(tau[s], loop.command.applied[name])  # type: ignore[union-attr]
        # the held fingers: the hold controller's formula, clipped to the limits
        g = hand_model.gravity_torques()
        st = obs.joint_state
        want = np.clip(g + 2.0 * (hand_model.neutral() - st.q) - 0.05 * st.v,
                       -hand_model.tau_max, hand_model.tau_max)  # fmt: skip
        np.testing.assert_allclose(tau[4:12], want[4:12], rtol=0.0, atol=1e-12)
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= hand_model.tau_max)
    log = loop.log()
    assert log["q"].shape == (4, 4) and log["thumb.q"].shape == (4, 4)
    np.testing.assert_array_equal(log["thumb.tau"][-1], tau[12:16])
    assert log.meta["fingers"] == ["index", "thumb"] and log.meta["held"] == ["middle", "ring"]


def test_safe_hold_is_gravity_and_damping_at_the_current_position(hand_model: HandModel) -> None:
    loop = _two_finger_loop(hand_model)
    st = _state(hand_model, 0.0, 0.05)
    tau = loop.safe_hold(st)
    hand_model.update(st.q, st.v)
    want = np.clip(hand_model.gravity_torques() - 0.05 * st.v, -hand_model.tau_max,
                   hand_model.tau_max)  # fmt: skip
    np.testing.assert_allclose(tau, want, rtol=0.0, atol=1e-12)


def test_bad_input_is_one_clear_error_or_the_fault_path(hand_model: HandModel) -> None:
    loop = _two_finger_loop(hand_model)
    st = _state(hand_model, 0.0)
    frame = TactileFrame(0.0, "middle", np.zeros((30, 3)))
    with pytest.raises(InputError, match="finger 'middle', which this loop does not control"):
        loop.tick(0.0, st, {"middle": frame})
    with pytest.raises(InputError, match="16 positions and velocities"):
        loop.tick(0.0, JointState(np.zeros(4), np.zeros(4), 0.0), {})
    bad = JointState(np.full(16, np.nan), np.zeros(16), 0.0)
    with pytest.raises(InputError, match="not finite"):
        loop.tick(0.0, bad, {})
    index = TactileFrame(0.010, "index", np.zeros((30, 3)))
    old = TactileFrame(0.005, "index", np.zeros((30, 3)))
    with pytest.raises(InputError, match="is a frame of 'index'"):
        loop.tick(0.0, st, {"thumb": index})
    loop.tick(0.0, st, {"index": index})
    # while running: the fault path, never a NaN torque
    tau = loop.tick(0.003, bad, {"index": index})
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= hand_model.tau_max)
    assert loop.counts["nonfinite_states"] == 1 and loop.events[-1]["what"] == "nonfinite_state"
    tau = loop.tick(0.006, st, {"index": old})
    assert np.all(np.isfinite(tau)) and loop.events[-1]["what"] == "frame_out_of_order"
    assert loop.observation is not None and loop.observation["index"].tactile is index
    loop.reset()
    loop.tick(0.0, st, {"index": old})  # a new run forgets the last frame's time


def test_a_log_without_ground_truth_goes_through_every_metric(
    hand_model: HandModel, tmp_path: Path
) -> None:
    loop = _two_finger_loop(hand_model)
    for k in range(50):
        t = 0.003 * k
        loop.tick(t, _state(hand_model, t, 0.001 * k), {"index": None, "thumb": None})
    path = loop.log().save(tmp_path / "hand.npz")
    back = ControllerLog.load(path)
    assert back.n == 50 and back.fingers == ("index", "thumb")
    episode = EpisodeLog.load(path)
    assert not episode.has_ground_truth
    m = episode_metrics(episode).to_json()
    assert m["ground_truth"] == NEEDS_GROUND_TRUTH and NEEDS_GROUND_TRUTH in m["failure_reason"]
    assert all(m[k] is None for k in GROUND_TRUTH_METRICS)
    assert m["finger"] == "index" and m["reached_direction_phase"] is False
    assert 0.0 < m["max_torque_ratio"] <= 1.0 and m["tick_us_median"] > 0.0
    assert m["success"] is False and m["solver_failures"] == 0


def test_logs_export_to_mcap_and_read_back(hand_model: HandModel, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    loop = _two_finger_loop(hand_model)
    for k in range(5):
        loop.tick(0.003 * k, _state(hand_model, 0.003 * k), {})
    log = loop.log()
    out = export_mcap(log.series, log.meta, tmp_path / "run.mcap")
    with open(out, "rb") as f:
        reader = make_reader(f)
        msgs: dict[str, list[dict]] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            msgs.setdefault(channel.topic, []).append(json.loads(message.data))
            assert message.log_time == round(msgs[channel.topic][-1]["t"] * 1e9)
        attachments = {a.name: json.loads(a.data) for a in reader.iter_attachments()}
    assert set(msgs) == {"/qpfinger/" + k.replace(".", "/") for k in log.series if k != "t"}
    np.testing.assert_array_equal(
        [m["value"] for m in msgs["/qpfinger/thumb/tau"]], log["thumb.tau"]
    )
    # theta_meas is NaN before a target: null in JSON
    assert all(m["value"] is None for m in msgs["/qpfinger/theta_meas"])
    assert attachments["meta.json"]["fingers"] == ["index", "thumb"]


def test_target_and_sensor_specs_reject_bad_values() -> None:
    with pytest.raises(InputError, match="valid: relative, normal, world"):
        TargetSpec(frame="tip")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="needs a finite non-zero direction"):
        TargetSpec(frame="world")
    with pytest.raises(InputError, match="normal_force must be finite and > 0"):
        TargetSpec(normal_force=math.nan)
    with pytest.raises(InputError, match="rate_hz > 0"):
        SensorSpec(rate_hz=0.0)
    spec = TargetSpec(frame="world", direction=(0.0, 0.0, 2.0))
    np.testing.assert_array_equal(spec.desired_direction(None, np.eye(3)), [0.0, 0.0, 1.0])  # type: ignore[arg-type]
    assert replace(spec, normal_force=1.0).normal_force == 1.0


def test_log_export_at_the_command_line(
    hand_model: HandModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mcap.reader import make_reader

    from qpfinger.cli import main

    loop = _two_finger_loop(hand_model)
    loop.tick(0.0, _state(hand_model, 0.0), {})
    log = loop.log().save(tmp_path / "run.npz")
    assert main(["log", "export", str(log), "--mcap", str(tmp_path / "run.mcap")]) == 0
    with open(tmp_path / "run.mcap", "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == len(loop.log().series) - 1
    capsys.readouterr()
    for argv, needle in (
        (["log", "export", str(tmp_path / "none.npz"), "--mcap", str(tmp_path / "x.mcap")],
         "does not exist"),
        (["log", "export", str(log), "--mcap", str(tmp_path)], "is a folder"),
    ):  # fmt: skip
        assert main(argv) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], lines
