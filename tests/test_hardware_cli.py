"""``qpfinger hardware probe / run / selftest`` against the simulated devices (a simulated
Allegro on a python-can virtual bus, a Xela server on 127.0.0.1), and their bad input: one
line, exit 2, and never a torque frame sent."""

from __future__ import annotations

import itertools
import json
from typing import Any

import numpy as np
import pytest

from qpfinger.cli import main
from qpfinger.hand.hand_model import HandModel
from qpfinger.hardware import XelaMapping
from qpfinger.scenario.schema import default_suite_path, load_suite
from qpfinger.simulation.devices import FakeXelaServer, SimulatedAllegro

_ch = itertools.count()


@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel()


@pytest.fixture
def devices(hand: HandModel) -> Any:
    """A simulated hand (wall clock) on a fresh virtual channel and a Xela server."""
    sc = load_suite(default_suite_path()).get("index_flat_pad")
    server = FakeXelaServer(XelaMapping.load())
    url = server.start()
    channel = f"cli-test-{next(_ch)}"
    dev = SimulatedAllegro(sc, hand, channel, xela=server, mode="realtime")
    dev.start()
    yield dev, server, channel, url
    dev.stop()
    server.stop()


def _args(channel: str, url: str) -> list[str]:
    return ["--can-interface", "virtual", "--can-channel", channel, "--xela-url", url]


def test_probe_prints_the_hand_and_a_frame(devices, capsys):
    dev, _, channel, url = devices
    assert main(["hardware", "probe", *_args(channel, url), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["hand"]["serial"] == "SIM00001" and out["hand"]["hardware_version"] == "0x0402"
    assert out["hand"]["joint_temperatures_c"] == [35] * 16
    assert out["xela"]["version"] == "1.7.6" and out["xela"]["model"] == "XR23AHRCPP"
    assert set(out["xela"]["fingertips"]) == {"index", "middle", "ring", "thumb"}
    assert dev.counts["torque_sets"] == 0 and not dev.motors_on


def test_a_dry_run_reads_and_estimates_and_sends_zero_torques(devices, capsys, tmp_path):
    dev, _, channel, url = devices
    log = tmp_path / "run.npz"
    code = main(["hardware", "run", "--formulation", "qp_direction", "--finger", "index",
                 "--target", "frame=normal,angle=0.3,axis=tip_y", "--duration", "0.3",
                 "--dry-run", "--log", str(log), "--json", *_args(channel, url)])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out
    assert out["stop_reason"] == "duration" and out["safe_exit"] and out["ticks"] > 10
    pwm = np.array([p for _, p in dev.pwm_log])
    assert pwm.shape[0] > 10 and not np.any(pwm)
    assert dev.counts["system_off"] >= 2  # at the start and at the end
    assert log.exists()


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--can-interface", "nosuchbus"], "unknown CAN interface 'nosuchbus'; valid: "),
        (["--can-interface", "socketcan", "--can-channel", "nosuchcan7"],
         "CAN interface 'socketcan' channel 'nosuchcan7' cannot be opened"),
        (["--can-interface", "virtual", "--can-channel", "nobody-here"],
         "no Allegro hand answered HAND_INFO"),
    ],
)  # fmt: skip
def test_a_can_interface_or_channel_that_does_not_exist(argv, match, capsys):
    server = FakeXelaServer(XelaMapping.load())
    try:
        assert main(["hardware", "probe", *argv, "--xela-url", server.start()]) == 2
    finally:
        server.stop()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err


def _run(channel: str, url: str) -> int:
    return main(["hardware", "run", "--formulation", "paper_proportional", "--finger", "index",
                 "--duration", "1", *_args(channel, url)])  # fmt: skip


def test_bad_xela_servers_stop_the_run_before_any_torque(devices, hand, capsys):
    dev, _, channel, _ = devices
    assert _run(channel, "ws://127.0.0.1:9") == 2
    assert "Xela server ws://127.0.0.1:9 does not answer" in capsys.readouterr().err
    other = FakeXelaServer(XelaMapping.load(), version="2.1.0")
    small = FakeXelaServer(XelaMapping.load(), taxels=120)
    try:
        assert _run(channel, other.start()) == 2
        assert "speaks version '2.1.0'" in capsys.readouterr().err
        assert _run(channel, small.start()) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is for 368 taxels, the server's sensor 1 reports 120" in err[0]
    finally:
        other.stop()
        small.stop()
    assert dev.counts["torque_sets"] == 0 and dev.counts["system_on"] == 0


def test_bad_arguments(devices, capsys):
    _, _, channel, url = devices
    base = ["hardware", "run", "--formulation", "qp_direction", *_args(channel, url)]
    assert main([*base, "--finger", "pinky"]) == 2
    assert "unknown finger 'pinky'; valid: index" in capsys.readouterr().err
    assert main([*base, "--finger", "index", "--target", "colour=red"]) == 2
    assert "valid keys: frame, angle, axis, normal_force" in capsys.readouterr().err
    assert main([*base, "--finger", "index", "--q-target", "1,2"]) == 2
    assert "--q-target must be 4 finite numbers" in capsys.readouterr().err


def test_lockstep_selftest_json(capsys):
    """The CI's short lockstep selftest: the paper's law and the QP through the protocols
    beside the direct simulation (1.5 s: the approach, the contact and the first of the
    direction phase)."""
    code = main(["hardware", "selftest", "--json", "--scenarios", "index_flat_pad",
                 "--duration", "1.5"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["mode"] == "lockstep"
    keys = {"scenario", "formulation", "theta_meas_final_rad", "direct_theta_meas_final_rad",
            "max_torque_diff_pwm", "missed_deadlines", "safe_exit"}  # fmt: skip
    assert [set(e) for e in out["episodes"]] == [keys, keys]
    assert [e["formulation"] for e in out["episodes"]] == ["paper_proportional", "qp_direction"]
    for e in out["episodes"]:
        assert e["safe_exit"] is True
        assert (
            e["theta_meas_final_rad"] is not None and e["direct_theta_meas_final_rad"] is not None
        )
    qp = out["episodes"][1]
    # the QP reaches the direct simulation's direction within the 0.01 rad
    assert abs(qp["theta_meas_final_rad"] - qp["direct_theta_meas_final_rad"]) < 0.01
