"""The hardware path proven against the simulator: scenarios run through the real drivers
(python-can, websockets) against the simulated devices, beside the direct simulation.

One episode (:func:`hardware_episode`): a :class:`~qpfinger.simulation.devices.
SimulatedAllegro` on a python-can ``virtual`` bus steps the scenario's MuJoCo world, a
:class:`~qpfinger.simulation.devices.FakeXelaServer` on 127.0.0.1 streams its uSkin; the
:class:`~qpfinger.hardware.AllegroCAN` driver and the :class:`~qpfinger.hardware.XelaClient`
bring joint states and frames to the :class:`~qpfinger.hardware.loop.HardwareLoop`, which
drives the scenario's shared control loop (:func:`~qpfinger.simulation.runner.scenario_loop`,
the loop the direct runner drives) and sends PWM counts back.

``mode = "lockstep"``: the simulated hand waits for each cycle's torques (and the loop for each
cycle's tactile message), so the episode is the direct simulation's up to the protocols'
quantisation: joint positions in counts of 8.9e-5 rad, velocities by filtered differences of
them instead of MuJoCo's, torques truncated to PWM counts (1/1200 N m). ``mode = "realtime"``:
the simulated hand runs on the wall clock at 333 Hz and the loop must keep up.

:func:`selftest` returns ``{"mode", "episodes": [{"scenario", "formulation",
"theta_meas_final_rad", "direct_theta_meas_final_rad", "max_torque_diff_pwm",
"missed_deadlines", "safe_exit"}, ...]}`` (plus per episode the run's ``details``).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from qpfinger.control.factory import build_controller
from qpfinger.control.recipe import load_recipe
from qpfinger.hand.hand_model import HandModel
from qpfinger.hardware.allegro_can import AllegroCAN, AllegroSettings, open_bus
from qpfinger.hardware.hand_session import warm_up
from qpfinger.hardware.loop import HardwareLoop, HardwareRunReport
from qpfinger.hardware.safety import SafetySettings
from qpfinger.hardware.xela import XelaClient
from qpfinger.hardware.xela_mapping import XelaMapping
from qpfinger.loop import ControllerLog, ControlLoop
from qpfinger.scenario.schema import Scenario
from qpfinger.simulation.devices import FakeXelaServer, SimulatedAllegro
from qpfinger.simulation.runner import run_episode, scenario_loop

Mode = Literal["lockstep", "realtime"]
SELFTEST_FORMULATIONS = ("paper_proportional", "qp_direction")
"""The paper's law and the QP."""
SELFTEST_SCENARIOS = ("index_flat_pad", "thumb_flat_pad")
_channels = itertools.count()


@dataclass
class HardwareEpisode:
    """One episode through the hardware path: the controller log, the run's report, what the
    simulated hand received (PWM counts per cycle), the devices' and drivers' counts."""

    log: ControllerLog
    report: HardwareRunReport
    pwm: np.ndarray  # (n, 16) PWM counts the simulated hand received, one row per cycle
    device: dict[str, Any]
    driver: dict[str, Any]
    client: dict[str, Any]


def hardware_episode(
    scenario: Scenario, recipe: dict[str, Any] | str | Path, hand: HandModel | None = None,
    mode: Mode = "lockstep", duration: float | None = None, xela_version: str = "1.7.6",
    safety: SafetySettings | None = None, inject: Callable[[SimulatedAllegro, FakeXelaServer,
                                                            HardwareLoop], None] | None = None,
    controller: Any = None, read_timeout: float | None = None,
    settings: AllegroSettings | None = None,
) -> HardwareEpisode:  # fmt: skip
    """Run ``scenario`` with the recipe's controller through the hardware path.

    Args:
        scenario: the scenario (its world and sensor are the simulated devices').
        recipe: the controller's recipe (a dict, or a path or name of a recipe file).
        hand: the controller's model (default: the bundled hand).
        mode: ``"lockstep"`` or ``"realtime"``.
        duration: seconds of the controller's clock (default: the scenario's).
        xela_version: the simulated server's version.
        safety: the safety layer's limits (default: the hand's limits, lockstep deadlines
            only counted).
        inject: called once the devices run (a test injects its faults there).
        controller: use this controller instead of the recipe's.
        read_timeout: the hardware loop's wall-clock wait for a joint state [s] (default: 2 s
            in lockstep, the watchdog's 10 ms in real time).
        settings: the Allegro driver's (and the simulated hand's) configuration.
    """
    hand = hand or HandModel()
    mapping = XelaMapping.load()
    server = FakeXelaServer(mapping, version=xela_version)
    url = server.start()
    channel = f"qpfinger-selftest-{next(_channels)}"
    settings = settings or AllegroSettings()
    device = SimulatedAllegro(
        scenario, hand, channel, xela=server, mode=mode, settings=settings,
    )  # fmt: skip
    ctrl = controller if controller is not None else build_controller(recipe)
    loop: ControlLoop = scenario_loop(scenario, ctrl, hand, device.setup, device.sensor)
    if mode == "lockstep":
        clock: Callable[[], float] = lambda: device.time  # noqa: E731
        server_to_clock: Callable[[float], float] | None = lambda s: s  # noqa: E731
    else:
        t0 = time.monotonic()
        clock = lambda: time.monotonic() - t0  # noqa: E731
        server_to_clock = None  # the server stamps Unix time: through the wall clock
        warm_up(loop)
    tau_max = np.minimum(hand.tau_max, settings.tau_max)
    safety = safety or SafetySettings(tau_max=tau_max, enforce_deadlines=mode == "realtime")
    driver = AllegroCAN(open_bus("virtual", channel), settings, clock=clock)
    client = XelaClient(url, mapping, clock=clock, server_to_clock=server_to_clock)
    device.start()
    try:
        client.connect()
        client.start()
        driver.start()
        driver.first_state(60.0)  # the simulated sensor's kernels compile on first use
        before = None
        if mode == "lockstep":

            def before() -> None:
                client.wait_for_message(server.last_sent, 5.0)

        if read_timeout is None and mode == "lockstep":
            read_timeout = 2.0
        hw = HardwareLoop(loop, driver, client, safety, clock=clock, before_tick=before,
                          read_timeout=read_timeout)  # fmt: skip
        if inject is not None:
            inject(device, server, hw)
        report = hw.run(scenario.duration if duration is None else duration)
    finally:
        driver.close()
        client.close()
        device.stop()
        server.stop()
    pwm = np.array([p for _, p in device.pwm_log]) if device.pwm_log else np.zeros((0, 16))
    return HardwareEpisode(loop.log(), report, pwm, dict(device.counts), dict(driver.counts),
                           {**client.counts, **client.parser.counts})  # fmt: skip


def _final(theta: np.ndarray) -> float | None:
    v = float(theta[-1]) if theta.size else math.nan
    return v if math.isfinite(v) else None


def compare_episode(
    scenario: Scenario, recipe_name: str, hand: HandModel, mode: Mode, duration: float | None
) -> dict[str, Any]:
    """One row of the selftest: the hardware episode beside the direct simulation."""
    recipe = load_recipe(recipe_name)
    sc = scenario if duration is None else scenario.model_copy(update={"duration": duration})
    hw = hardware_episode(sc, recipe, hand, mode)
    row: dict[str, Any] = {
        "scenario": scenario.name, "formulation": recipe_name,
        "theta_meas_final_rad": _final(hw.log["theta_meas"]),
        "direct_theta_meas_final_rad": None, "max_torque_diff_pwm": None,
        "missed_deadlines": hw.report.missed_deadlines, "safe_exit": hw.report.safe_exit,
    }  # fmt: skip
    fs = hand.description.finger_slice(sc.finger)
    if mode == "lockstep":
        direct = run_episode(sc, build_controller(recipe), hand)
        row["direct_theta_meas_final_rad"] = _final(direct["theta_meas"])
        tau_d = direct["tau"] * AllegroSettings().torque_to_pwm  # (n, 4) [counts]
        n = min(tau_d.shape[0], hw.pwm.shape[0])
        if n:
            row["max_torque_diff_pwm"] = float(np.max(np.abs(hw.pwm[:n, fs] - tau_d[:n])))
        row["details"] = {
            "ticks_direct": int(tau_d.shape[0]),
            "cycles_hardware": int(hw.pwm.shape[0]),
        }
    else:
        row["details"] = {}
    row["details"].update(
        ticks=hw.report.ticks, hold_ticks=hw.report.hold_ticks,
        stop_reason=hw.report.stop_reason, latency_ms=hw.report.latency_ms,
        safety=hw.report.safety, driver=hw.driver, client=hw.client, device=hw.device,
    )  # fmt: skip
    return row


def selftest(
    scenarios: Sequence[Scenario], formulations: Sequence[str] = SELFTEST_FORMULATIONS,
    mode: Mode = "lockstep", duration: float | None = None, hand: HandModel | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Every scenario with every formulation through the hardware path (see the module
    docstring for the JSON)."""
    hand = hand or HandModel()
    episodes = [
        compare_episode(sc, f, hand, mode, duration) for sc in scenarios for f in formulations
    ]
    return {"mode": mode, "episodes": episodes}
