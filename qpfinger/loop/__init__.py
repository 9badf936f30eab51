"""The control loop: the one tick every world drives, and the controller log.

A world (the MuJoCo runner, a real Allegro hand over CAN with Xela sensors) only moves data
in and out of a :class:`ControlLoop`::

    from qpfinger.loop import ControlLoop, FingerLoop, TargetSpec

    loop = ControlLoop(hand, [FingerLoop("index", controller, perception, TargetSpec(),
                                         q_target, friction_estimate=0.8)],
                       q_hold=q_hold16)
    loop.reset(q_hold16)                    # a new run
    while running:                          # at the control rate, on the controller's clock
        tau16 = loop.tick(t, joint_state, {"index": latest_frame_or_None})
        send(tau16)                         # 16 torques [N m], finite, within the limits
    hand.send(loop.safe_hold(joint_state))  # when the world must stop controlling
    loop.log().save("run.npz")              # the controller log (any world)

Per tick the loop runs, for each controlled finger, the perception chain
(:class:`~qpfinger.perception.PerceptionChain`), the target rule (:class:`TargetSpec`), the
controller and the safety guard; the other fingers are held by the :class:`HoldController`.
``loop.observation`` (:class:`HandObservation`: every controlled finger's
:class:`~qpfinger.types.Observation`, keyed by finger) and ``loop.command``
(:class:`HandCommand`) are the last tick's. The tactile stream's expectations are a
:class:`~qpfinger.tactile.SensorSpec` (rate, taxels, saturation, noise) that a simulated
sensor and a real Xela stream both provide; the perception chain's monitor is built from it.

The loop knows no world: it imports perception and control, never the simulation, the
scenarios or the experiments. ``t`` is the controller's clock [s]; every duration in the loop
and its controllers is in seconds of it.
"""

from qpfinger.loop.control_loop import ComputeHook, ControlLoop
from qpfinger.loop.controller_log import (
    CONTROLLER_SERIES,
    LOG_FORMAT_VERSION,
    PHASES,
    ControllerLog,
)
from qpfinger.loop.finger_loop import FingerLoop
from qpfinger.loop.hand_command import HandCommand
from qpfinger.loop.hand_observation import HandObservation
from qpfinger.loop.hold_controller import HoldController
from qpfinger.loop.series_builder import SeriesBuilder
from qpfinger.loop.target_spec import TargetSpec
from qpfinger.tactile.sensor_spec import SensorSpec

__all__ = [
    "CONTROLLER_SERIES",
    "LOG_FORMAT_VERSION",
    "PHASES",
    "ComputeHook",
    "ControlLoop",
    "ControllerLog",
    "FingerLoop",
    "HandCommand",
    "HandObservation",
    "HoldController",
    "SensorSpec",
    "SeriesBuilder",
    "TargetSpec",
]
