"""The calibration rig in MuJoCo (qpfinger.simulation.calibration_rig), its reference sensor
(qpfinger.simulation.force_torque_sensor) and the held-out contacts."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from qpfinger.exceptions import ConfigError, InputError, UnknownNameError
from qpfinger.hand import HandModel
from qpfinger.simulation import ObjectSpec, World
from qpfinger.simulation.calibration_rig import (
    HeldoutSettings,
    RigRecording,
    RigSettings,
    record_heldout,
    record_presses,
    replay,
    replay_frames,
)
from qpfinger.simulation.force_torque_sensor import ForceTorqueSensor, ForceTorqueSettings
from qpfinger.tactile import TactileSensorSettings, TaxelLayout, TaxelRegion, XelaSensor

SMALL = RigSettings(grid_pitch=0.007)
"""9 spots: the rig's physics in about a second."""


@pytest.fixture(scope="module")
def recording(hand_model: HandModel) -> RigRecording:
    return record_presses("index", SMALL, hand=hand_model)


@pytest.fixture(scope="module")
def heldout(hand_model: HandModel) -> RigRecording:
    return record_heldout("thumb", HeldoutSettings(n_contacts=24), hand=hand_model)


def test_the_rig_presses_what_it_commands_quasi_statically(recording: RigRecording) -> None:
    assert recording.metadata["mujoco_warnings"] == {}
    assert recording.metadata["spots"] == 9
    assert recording.n_samples == 9 * 3 * 17  # 3 directions, 9 levels up and 8 down
    true, cmd = recording.true_force_W, recording.command_W
    rel = np.linalg.norm(true - cmd, axis=1) / np.linalg.norm(cmd, axis=1)
    assert np.median(rel) < 0.05
    m = np.linalg.norm(true, axis=1)
    assert m.min() < 0.07 and m.max() > 2.5  # 0.05-3 N
    assert recording.slip.max() < 0.5e-3  # sticks: below the sensor's slip onset
    assert not recording.other_contacts.any()
    assert set(np.unique(recording.branch)) == {-1, 0, 1}
    # directions inside the cone, with tangential parts: angle from the contact normal
    n = np.array([recording.contacts(i)[0].normal for i in recording.sample_state])
    tilt = np.degrees(np.arccos(np.einsum("ij,ij->i", true, n) / m))
    assert np.percentile(tilt, 90) > 20.0 and tilt.max() < 45.0  # friction 1: 45 deg


def test_the_reference_is_a_nano17_reading_of_the_true_force(recording: RigRecording) -> None:
    ft, true = recording.ft_force_W, recording.true_force_W
    res = 1.0 / 320.0
    np.testing.assert_allclose(ft / res, np.round(ft / res), atol=1e-9)  # its resolution
    err = np.abs(ft - true)
    assert err.max() < 4 * res and 0.2 * res < np.std(ft - true) < res


def test_force_torque_sensor() -> None:
    s = ForceTorqueSettings(seed=3)
    sensor = ForceTorqueSensor(s)
    f, t = np.array([0.1, -0.2, 1.0]), np.array([1e-3, 0.0, -2e-3])
    reads = np.array([np.concatenate(sensor.read(f, t)) for _ in range(2000)])
    assert np.std(reads[:, :3] - f) == pytest.approx(
        np.hypot(s.force_noise, s.force_resolution / np.sqrt(12)), rel=0.1
    )
    np.testing.assert_allclose(reads[:, :3].mean(0), f, atol=2e-4)
    exact = ForceTorqueSensor(ForceTorqueSettings(0.0, 0.0, 0.0, 0.0))
    np.testing.assert_array_equal(exact.read(f, t)[0], f)
    with pytest.raises(ConfigError, match="force_noise"):
        ForceTorqueSettings(force_noise=-1.0)
    with pytest.raises(InputError, match="force"):
        sensor.read(np.array([np.nan, 0, 0]), t)


def test_mount_wrench_is_minus_the_contact_force(hand_model: HandModel) -> None:
    q = hand_model.neutral()
    hand_model.update(q, np.zeros(16))
    kin = hand_model.finger_kinematics("index", np.array([0.012, 0.0, -0.0077]))
    centre = kin.p_point + kin.R_WE[:, 0] * (0.006 - 0.0003)
    obj = ObjectSpec(name="probe", shape="sphere", size=(0.006,), position=tuple(centre),
                     force_torque=True)  # fmt: skip
    world = World(hand_model.description, objects=[obj])
    world.reset(q)
    for _ in range(200):
        st = world.joint_state()
        hand_model.update(st.q, st.v)
        k = hand_model.finger_kinematics("index", np.array([0.012, 0.0, -0.0077]))
        tau = hand_model.gravity_torques() + 2.0 * (q - st.q) - 0.05 * st.v
        tau[:4] = k.g + k.J_v.T @ (0.8 * k.R_WE[:, 0]) - 0.02 * st.v[:4]
        world.step(tau)
    f, _ = world.mount_wrench("probe")
    contact = world.total_contact_force("index")
    assert np.linalg.norm(contact) > 0.5
    np.testing.assert_allclose(f, -contact, atol=1e-9)
    with pytest.raises(UnknownNameError):
        world.mount_wrench("table")
    with pytest.raises(ConfigError, match="fixed"):
        ObjectSpec(name="x", fixed=False, force_torque=True)


def test_replay_is_the_sensor_seeing_the_states(recording: RigRecording, tmp_path: Path) -> None:
    """Replay = a live sensor fed every state of the recording's grid, tared before each
    spot; per seed deterministic; the skin's hysteresis is in the data (at the same level
    the unloading branch reads more than the loading one)."""
    lay = TaxelLayout.load("index")
    s = TactileSensorSettings(seed=4)
    data = replay(recording, s, lay)
    live = XelaSensor(lay, s)
    tares = set(recording.tare_state.tolist())
    want = {}
    for i in range(len(recording.t)):
        fr = live.measure(recording.t[i], recording.contacts(i), recording.p_tip[i],
                          recording.R_WE[i])  # fmt: skip
        if i in tares:
            live.tare()
        want[i] = fr.counts
    np.testing.assert_array_equal(data.counts, np.array([want[i] for i in recording.sample_state]))
    again = replay(recording, s, lay)
    np.testing.assert_array_equal(again.counts, data.counts)
    other = replay(recording, replace(s, seed=5), lay)
    assert not np.array_equal(other.counts, data.counts)
    assert data.contact_valid.mean() > 0.9  # the 0.05 N levels are near the 50-count floor
    # hysteresis: pair the loading and unloading samples of one level (1 N) per staircase
    total = np.linalg.norm(data.counts, axis=2).sum(axis=1)
    up = np.flatnonzero(recording.branch == 1)[4::7]  # the 1 N level of each staircase
    down = np.flatnonzero(recording.branch == -1)[2::8]
    np.testing.assert_allclose(
        np.linalg.norm(recording.command_W[up], axis=1),
        np.linalg.norm(recording.command_W[down], axis=1),
        rtol=1e-9,
    )
    assert np.median(total[down] / total[up]) > 1.01
    # a recording's file round trip
    recording.save(tmp_path / "r.npz")
    back = RigRecording.load(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.contact_force, recording.contact_force)
    assert back.metadata == recording.metadata and back.finger == "index"


def test_heldout_contacts_are_not_calibration_contacts(heldout: RigRecording) -> None:
    cfg = RigSettings()
    m = np.linalg.norm(heldout.true_force_W, axis=1)
    assert heldout.n_samples == 24 and heldout.metadata["mujoco_warnings"] == {}
    levels = np.array(cfg.magnitudes)
    cmd = np.linalg.norm(heldout.command_W, axis=1)
    assert np.abs(cmd[:, None] / levels[None, :] - 1).min() > 1e-6  # never a rig level
    assert m.min() > 0.08 and m.max() < 3.2
    names = set(heldout.object_name.tolist())
    assert "indenter" not in names
    assert {n.split("_")[0] for n in names} == {"box", "cylinder", "sphere"}
    assert set(np.unique(heldout.branch)) == {-1, 1}
    lay = TaxelLayout.load("thumb")
    region = TaxelRegion(lay)
    for j, i in enumerate(heldout.sample_state):
        cs = heldout.contacts(i)
        fn = np.array([max(c.force @ c.normal, 0.0) for c in cs])
        cop = sum(w * c.position for w, c in zip(fn, cs, strict=True)) / fn.sum()
        p_E = heldout.R_WE[i].T @ (cop - heldout.p_tip[i])
        assert region.contains_point(p_E), j
    frames = replay_frames(heldout, TactileSensorSettings(seed=1), lay)
    assert frames.contact_valid.mean() > 0.9


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"grid_pitch": 0.0}, "grid_pitch"),
        ({"magnitudes": ()}, "magnitudes"),
        ({"tilts": (0.0, 1.2)}, "tilts"),
        ({"hold_s": 0.001}, "hold_s"),
        ({"noslip_iterations": -1}, "noslip"),
    ],
)
def test_bad_rig_settings(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        RigSettings(**kwargs)


def test_bad_heldout_settings() -> None:
    with pytest.raises(ConfigError, match="n_contacts"):
        HeldoutSettings(n_contacts=0)
    with pytest.raises(UnknownNameError):
        HeldoutSettings(shapes=("torus",))
    with pytest.raises(UnknownNameError):
        record_presses("pinky")
