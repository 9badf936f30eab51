"""A control run on the real hand: the shared control loop built for one fingertip, the
transports opened and checked in an order that sends no torque before everything answered.

Order (:meth:`HandSession.open`): the CAN bus (an interface or channel that does not exist
fails here), the Xela server (no answer, another version, a mapping whose taxel count differs
from the server's fail here), the hand's HAND_INFO / SERIAL / temperatures (no answer fails
here, motors still off), then SET_PERIOD {3, 0, 0} and SYSTEM_ON, and the first complete
joint state. Only then does :class:`~qpfinger.hardware.loop.HardwareLoop` send torques.

The control loop (:func:`hand_loop`) is the one the simulation drives
(:class:`~qpfinger.loop.ControlLoop`): the fingertip's perception chain (its contact estimator
raw or with a calibration file fitted by ``qpfinger calibrate`` on the hand's own data, the
stability classifier, the stream monitor of the Xela stream's :class:`~qpfinger.tactile.
SensorSpec`), the target rule and the recipe's controller; the other fingers are held where
they are at the start.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.calibration import TactileCalibration
from qpfinger.control.controller import Controller
from qpfinger.hand.hand_model import HandModel
from qpfinger.hardware.allegro_can import AllegroCAN, AllegroSettings, open_bus
from qpfinger.hardware.loop import HardwareLoop, HardwareRunReport
from qpfinger.hardware.safety import SafetySettings
from qpfinger.hardware.xela import XelaClient
from qpfinger.hardware.xela_mapping import XelaMapping
from qpfinger.loop import ControlLoop, FingerLoop, TargetSpec
from qpfinger.perception import PerceptionChain
from qpfinger.tactile import ContactEstimator, SensorSpec, TaxelLayout
from qpfinger.types import FloatArray, JointState

XELA_SPEC = SensorSpec(rate_hz=100.0, n_taxels=30, full_scale=5000.0, noise_std=2.0)
"""The Xela Allegro kit's fingertip stream as the controller expects it: about 100 Hz, 30
taxels, readings within +-5000 counts of the zero."""


def hand_loop(
    hand: HandModel, finger: str, controller: Controller, target: TargetSpec,
    q_hold: FloatArray, q_target: FloatArray | None = None, calibration: str | Path | None = None,
    spec: SensorSpec = XELA_SPEC, friction_estimate: float = 0.8, stability: Any = None,
) -> ControlLoop:  # fmt: skip
    """The shared control loop of one fingertip on the real hand.

    Args:
        hand: the controller's hand model.
        finger: the controlled finger.
        controller: its controller.
        target: what it is asked to do.
        q_hold: (16,) where the other fingers are held [rad] (the start configuration).
        q_target: (4,) the approach set point of the finger [rad] (default: its start).
        calibration: a calibration file of this fingertip (None: raw counts).
        spec: the tactile stream's spec (its monitor's rate, saturation, noise).
        friction_estimate: the friction coefficient the controller is told [-].
        stability: the stability classifier (default: the bundled one).
    """
    if stability is None:
        from qpfinger.stability import StabilityClassifier

        stability = StabilityClassifier.default()
    layout = TaxelLayout.load(finger, description=hand.description)
    if calibration is None:
        estimator = ContactEstimator(layout, full_scale=spec.full_scale)
    else:
        cal = TactileCalibration.load(calibration, finger=finger, n_taxels=layout.n_taxels)
        estimator = cal.estimator(layout, spec.full_scale)
    fs = hand.description.finger_slice(finger)
    perception = PerceptionChain.for_sensor(
        finger, hand, estimator, stability, spec, layout.pad_centre()[0]
    )
    qt = np.asarray(q_hold, dtype=float)[fs] if q_target is None else np.asarray(q_target)
    spec_f = FingerLoop(finger, controller, perception, target, qt, friction_estimate,
                        hand.limits(finger))  # fmt: skip
    return ControlLoop(hand, [spec_f], np.asarray(q_hold, dtype=float))


def warm_up(loop: ControlLoop) -> None:
    """One tick at the loop's hold configuration, then a reset (the hold configuration kept):
    the compiled kernels of the controller and the perception chain are ready before the
    first real tick (a first tick that compiles would miss its deadlines on the hand)."""
    q0 = loop.q_hold.copy()
    loop.tick(0.0, JointState(q0, np.zeros(16), 0.0), {})
    loop.reset(q0)


@dataclass
class HandSession:
    """The real hand's transports, opened in order (see the module docstring).

    Attributes:
        interface, channel: the python-can interface and channel.
        xela_url: the Xela server.
        mapping: the mapping file (default: the shipped one).
        settings: the Allegro driver's configuration.
    """

    interface: str
    channel: str
    xela_url: str
    mapping: XelaMapping = field(default_factory=XelaMapping.load)
    settings: AllegroSettings = field(default_factory=AllegroSettings)
    driver: AllegroCAN | None = None
    client: XelaClient | None = None
    first: JointState | None = None
    t0: float = 0.0

    def clock(self) -> float:
        """The controller's clock: seconds since the session opened."""
        return time.monotonic() - self.t0

    def open(self, start_motors: bool = True) -> None:
        """Open the bus and the server, probe the hand, then (``start_motors``) start its
        position broadcast and motors and wait for the first joint state."""
        self.t0 = time.monotonic()
        bus = open_bus(self.interface, self.channel)
        self.driver = AllegroCAN(bus, self.settings, clock=self.clock)
        try:
            self.client = XelaClient(self.xela_url, self.mapping, clock=self.clock)
            self.client.connect()
            if start_motors:
                self.driver.start()
                self.client.start()
                self.first = self.driver.first_state(1.0)
            else:
                self.driver.probe()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Torques off, SYSTEM_OFF, bus and server closed (safe to call twice)."""
        if self.driver is not None:
            self.driver.close()
        if self.client is not None:
            self.client.close()

    def run(
        self, loop: ControlLoop, duration: float | None, safety: SafetySettings | None = None,
        dry_run: bool = False,
    ) -> HardwareRunReport:  # fmt: skip
        """Drive ``loop`` until ``duration`` [s] (None: until Ctrl-C / SIGTERM / a stop)."""
        assert self.driver is not None and self.client is not None, "open() first"
        hand = loop.hand
        # a dry run sends no torque: its missed deadlines are counted, they stop nothing
        safety = safety or SafetySettings(
            tau_max=np.minimum(hand.tau_max, self.settings.tau_max), enforce_deadlines=not dry_run
        )
        hw = HardwareLoop(loop, self.driver, self.client, safety, clock=self.clock,
                          dry_run=dry_run)  # fmt: skip
        return hw.run(duration)
