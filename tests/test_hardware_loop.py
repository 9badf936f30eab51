"""The safety layer and the hardware loop against the simulated devices: every fault the
safety layer handles, injected at the devices' edge, ends with the hand's torques off and
SYSTEM_OFF received by the (simulated) hand."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from typing import Any

import numpy as np
import pytest

from qpfinger.control.controller import Controller
from qpfinger.control.factory import build_controller
from qpfinger.experiments.hardware_selftest import hardware_episode
from qpfinger.hand.hand_model import HandModel
from qpfinger.hardware import AllegroSettings
from qpfinger.hardware.safety import SafetyLayer, SafetySettings
from qpfinger.scenario.schema import default_suite_path, load_suite
from qpfinger.types import Command

PWM_CAP = np.asarray(AllegroSettings().pwm_max)


@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel()


@pytest.fixture(scope="module")
def scenario() -> Any:
    return load_suite(default_suite_path()).get("index_flat_pad")


def _short(scenario: Any, duration: float) -> Any:
    return scenario.model_copy(update={"duration": duration})


class Devices:
    """What an ``inject`` callback saw (the simulated hand, the server, the loop)."""

    device: Any = None
    server: Any = None
    hw: Any = None


def _at(t_fault: float, action: Any, seen: Devices) -> Any:
    """An inject callback that runs ``action(seen)`` once, at the first cycle at or after
    ``t_fault`` of the controller's clock."""

    def inject(device: Any, server: Any, hw: Any) -> None:
        seen.device, seen.server, seen.hw = device, server, hw
        inner = hw.before_tick
        done = [False]

        def before() -> None:
            if not done[0] and hw.clock() >= t_fault:
                done[0] = True
                action(seen)
            if inner is not None:
                inner()

        hw.before_tick = before

    return inject


def _assert_safe_end(seen: Devices, report: Any = None) -> None:
    dev = seen.device
    assert dev.counts["system_off"] >= 1, "the simulated hand never got SYSTEM_OFF"
    assert not dev.motors_on
    assert dev.pwm_log and not np.any(dev.pwm_log[-1][1]), "the last torques were not zero"
    pwm = np.array([p for _, p in dev.pwm_log])
    assert np.all(np.abs(pwm) <= PWM_CAP), "a torque frame above the PWM caps"
    if report is not None:
        assert report.safe_exit


# -- the safety layer alone ---------------------------------------------------------------
def test_safety_layer_rejects_nonfinite_clips_and_rate_limits():
    lim = np.full(16, 0.3)
    s = SafetyLayer(SafetySettings(tau_max=lim, max_rate=10.0))
    hold = np.full(16, 0.01)
    y = s.filter(np.full(16, np.nan), 0.0, lambda: hold)
    np.testing.assert_array_equal(y, hold)
    y = s.filter(np.full(16, 5.0), 0.003, lambda: hold)  # over the limit and too fast
    np.testing.assert_allclose(y, hold + 10.0 * 0.003, rtol=1e-12)
    for k in range(2, 40):
        y = s.filter(np.full(16, 5.0), 0.003 * k, lambda: hold)
    np.testing.assert_array_equal(y, lim)
    y = s.filter([1.0, 2.0], 0.2, lambda: np.full(16, np.inf))  # wrong shape, bad fallback
    assert np.all(np.isfinite(y)) and np.all(np.abs(y) <= lim)
    assert s.counts["nonfinite"] == 2 and s.counts["clipped"] >= 38
    assert s.counts["rate_limited"] >= 1


def test_safety_layer_watchdog_and_deadlines():
    s = SafetyLayer(SafetySettings(tau_max=np.ones(16)))
    assert s.watchdog(0.0, 0.0, 0.0) == "run"
    assert s.watchdog(0.1, 0.011, 0.0) == "hold"
    assert s.watchdog(0.2, 0.0, 0.0) == "run"  # the stream came back
    assert s.watchdog(0.3, 0.0, 0.051) == "hold"
    assert s.watchdog(0.79, 0.0, 0.5) == "hold"
    assert s.watchdog(0.8, 0.0, 0.5) == "off" and "watchdog" in s.reason
    d = SafetyLayer(SafetySettings(tau_max=np.ones(16)))
    for k, lat in enumerate([0.004, 0.001, 0.004, 0.004]):
        assert d.deadline(k * 0.003, lat) == "run"
    assert d.deadline(0.02, 0.005) == "off" and d.reason.startswith("deadline: 3 missed")
    assert d.counts["missed_deadlines"] == 4


# -- faults injected at the devices' edge --------------------------------------------------
def test_an_unknown_frame_is_counted_and_the_run_goes_on(scenario, hand):
    seen = Devices()
    ep = hardware_episode(
        _short(scenario, 0.3), "paper_proportional", hand,
        inject=_at(0.05, lambda s: s.device.inject_unknown(3), seen),
    )  # fmt: skip
    assert ep.driver["unknown_frames"] == 3
    assert ep.report.stop_reason == "duration" and ep.report.ticks == 100
    _assert_safe_end(seen, ep.report)


def test_can_silence_holds_then_turns_the_torques_off(scenario, hand):
    seen = Devices()
    ep = hardware_episode(
        _short(scenario, 3.0), "paper_proportional", hand, read_timeout=0.02,
        inject=_at(0.2, lambda s: s.device.silence(5.0), seen),
    )  # fmt: skip
    r = ep.report
    assert r.stop_reason.startswith("safety: watchdog: no joint state"), r.stop_reason
    holds = [e["t"] for e in r.events if str(e["what"]).startswith("hold: no joint state")]
    t_off = next(e["t"] for e in r.events if str(e["what"]).startswith("off"))
    # lockstep: the simulated hand's clock runs on the hold torques the loop keeps sending,
    # so the hold starts one period past joint_timeout and lasts hold_duration
    assert len(holds) == 1 and 0.21 < holds[0] < 0.22
    assert 0.5 <= t_off - holds[0] < 0.51
    _assert_safe_end(seen, r)


def test_xela_disconnect_holds_and_resumes_after_the_reconnect(scenario, hand):
    seen = Devices()

    def drop(s: Devices) -> None:
        s.device.pause_xela(0.15)  # the server is down for 0.15 s: no sample meanwhile
        s.server.drop_clients()

    ep = hardware_episode(_short(scenario, 1.0), "paper_proportional", hand,
                          inject=_at(0.2, drop, seen))  # fmt: skip
    r = ep.report
    whats = [str(e["what"]) for e in r.events]
    assert any(w.startswith("hold: no tactile frame") for w in whats), whats
    assert "resume: streams back" in whats
    t_hold = next(e["t"] for e in r.events if str(e["what"]).startswith("hold"))
    t_resume = next(e["t"] for e in r.events if str(e["what"]).startswith("resume"))
    assert 0.24 < t_hold < 0.26 and 0.34 < t_resume < 0.37
    assert ep.client["reconnects"] == 1 and ep.client["disconnects"] == 1
    assert r.stop_reason == "duration" and r.hold_ticks > 20
    _assert_safe_end(seen, r)


class _Faulty(Controller):
    """A controller that misbehaves from ``t_bad`` on: returns ``value`` or raises."""

    def __init__(self, inner: Any, t_bad: float, value: float | None) -> None:
        self.inner, self.t_bad, self.value = inner, t_bad, value

    def configure(self, finger: str, nv: int) -> None:
        self.inner.configure(finger, nv)

    def reset(self) -> None:
        self.inner.reset()

    def describe(self) -> dict[str, Any]:
        return self.inner.describe()

    def compute(self, obs: Any) -> Command:
        cmd = self.inner.compute(obs)
        if obs.t < self.t_bad:
            return cmd
        if self.value is None:
            raise RuntimeError("controller bug")
        return Command(np.full(4, self.value), cmd.info)


@pytest.mark.parametrize("value", [np.nan, 10.0, None])
def test_a_bad_controller_never_reaches_the_motors(scenario, hand, value):
    seen = Devices()
    ctrl = _Faulty(build_controller("paper_proportional"), 0.1, value)
    ep = hardware_episode(_short(scenario, 0.3), "paper_proportional", hand, controller=ctrl,
                          inject=_at(0.0, lambda s: None, seen))  # fmt: skip
    key = "clipped_commands" if value == 10.0 else "nonfinite_commands"
    assert ep.log.meta["counts"][key] > 0
    fs = hand.description.finger_slice("index")
    pwm = ep.pwm[:, fs]
    if value == 10.0:  # at the caps of the hand, never above
        assert np.max(np.abs(pwm)) <= np.max(np.rint(hand.tau_max[fs] * 1200))
    _assert_safe_end(seen, ep.report)


def test_over_temperature_stops_the_hand(scenario, hand):
    seen = Devices()

    def heat(s: Devices) -> None:
        s.device.joint_temperature_c[5] = 85

    ep = hardware_episode(
        _short(scenario, 1.0), "paper_proportional", hand,
        settings=AllegroSettings(temperature_every=10), inject=_at(0.1, heat, seen),
    )  # fmt: skip
    r = ep.report
    assert r.stop_reason.startswith("safety: over_temperature: finger 1"), r.stop_reason
    assert r.ticks < 60
    _assert_safe_end(seen, r)


def test_an_exception_in_the_loop_stops_the_hand_and_is_raised(scenario, hand):
    seen = Devices()

    def break_tick(s: Devices) -> None:
        def tick(*a: Any, **k: Any) -> Any:
            raise RuntimeError("bug in the tick")

        s.hw.loop.tick = tick

    with pytest.raises(RuntimeError, match="bug in the tick"):
        hardware_episode(_short(scenario, 0.5), "paper_proportional", hand,
                         inject=_at(0.05, break_tick, seen))  # fmt: skip
    _assert_safe_end(seen)
    assert seen.hw.report.stop_reason == "exception: RuntimeError: bug in the tick"


def test_sigterm_stops_the_hand(tmp_path):
    script = textwrap.dedent(
        """
        import json, sys
        from qpfinger.experiments.hardware_selftest import hardware_episode
        from qpfinger.scenario.schema import default_suite_path, load_suite
        sc = load_suite(default_suite_path()).get("index_flat_pad")
        seen = {}
        def inject(device, server, hw):
            seen["device"] = device
            print("ready", flush=True)
        ep = hardware_episode(sc.model_copy(update={"duration": 60.0}), "paper_proportional",
                              inject=inject)
        d = seen["device"]
        print(json.dumps({"stop": ep.report.stop_reason, "safe": ep.report.safe_exit,
                          "system_off": d.counts["system_off"], "ticks": ep.report.ticks,
                          "last_pwm": [int(x) for x in d.pwm_log[-1][1]]}), flush=True)
        """
    )
    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.strip() == "ready", proc.stderr.read() if proc.stderr else line
        time.sleep(0.5)  # a few cycles
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    result = json.loads(out.strip().splitlines()[-1])
    assert result["stop"] == "SIGTERM", err
    assert result["safe"] and result["system_off"] >= 1 and result["ticks"] > 0
    assert result["last_pwm"] == [0] * 16
