"""The control tick every world drives: ``tick(t, joint_state, frames) -> torques (16,)``.

Per tick, given the joint state the world measured and the latest tactile frame that has
ARRIVED from each controlled fingertip (None before the first):

1. checks the input (16 finite joints, frames of known fingers in time order; see "Bad
   input" below) and updates the hand model once;
2. runs each controlled finger's :class:`~qpfinger.perception.PerceptionChain` (sensor
   health, contact estimate, stability, dynamics at the contact, model residual);
3. fixes each finger's desired direction the first time its contact is stable (the
   :class:`~qpfinger.loop.TargetSpec` rule) and builds its
   :class:`~qpfinger.types.Observation` (all of them: a
   :class:`~qpfinger.loop.HandObservation`);
4. calls each finger's controller and guards its command
   (:func:`~qpfinger.control.safety.guard_torques`: finite, within the limits, else replaced
   by gravity compensation and counted);
5. holds every other finger with the :class:`~qpfinger.loop.HoldController` (gravity plus a
   joint PD toward ``q_hold``) and clips all 16 torques to the hand's limits;
6. records a row of the :class:`~qpfinger.loop.ControllerLog` (and the events it saw).

Times are the controller's clock: ``t`` is whatever clock the world ticks with, in seconds,
and every duration of the loop and its controllers (lost contact, settle time, PI steps,
sample intervals) is measured on it, so a loop at another rate behaves the same.

Bad input: a frame for a finger the loop does not control, a frame whose ``finger`` is not its
key, or a joint state that is not 16 positions and velocities raise
:class:`~qpfinger.exceptions.InputError` at once. A non-finite joint state or a frame older than
the finger's previous one raise it at the first tick (before any torque); while running they
take the fault path instead: a non-finite state commands :meth:`ControlLoop.safe_hold` at the
last finite state (event ``nonfinite_state``), an out-of-order frame is dropped (event
``frame_out_of_order``). The torques returned are always finite and within the limits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from qpfinger.control.controller import Controller
from qpfinger.control.force_feasibility import ForceFeasibility
from qpfinger.control.safety import guard_torques
from qpfinger.exceptions import InputError
from qpfinger.geometry import angle_between
from qpfinger.hand.hand_model import HandModel
from qpfinger.loop.controller_log import (
    PHASES,
    ControllerLog,
    controller_shapes,
    finger_series_name,
)
from qpfinger.loop.finger_loop import FingerLoop
from qpfinger.loop.hand_command import HandCommand, Verdict
from qpfinger.loop.hand_observation import HandObservation
from qpfinger.loop.hold_controller import HoldController
from qpfinger.loop.series_builder import SeriesBuilder
from qpfinger.perception import Percept
from qpfinger.types import (
    FINGERS,
    Command,
    FingerLimits,
    FloatArray,
    JointState,
    Observation,
    TactileFrame,
)

_ZERO3 = np.zeros(3)


class ComputeHook(Protocol):
    """Called around each controller's compute (a simulated world's fault injector is one:
    it makes a controller's solver fail during a window)."""

    def before_compute(self, controller: Any, t: float) -> None: ...

    def after_compute(self, controller: Any, t: float) -> None: ...


@dataclass
class _FingerState:
    """What the loop keeps of one controlled finger between ticks."""

    spec: FingerLoop
    limits: FingerLimits
    slice: slice
    first: bool
    names: dict[str, str]
    f_d: FloatArray | None = None
    t_direction: float | None = None
    tau_held: FloatArray | None = None
    last_frame_t: float = -math.inf
    last_info: dict[str, Any] = field(default_factory=dict)
    percept: Percept | None = None
    f_meas: FloatArray = field(default_factory=lambda: _ZERO3)
    fn_target: float = math.nan
    force_feasible: bool | None = None
    fn_reachable: float = math.nan
    friction_at_contact: dict[str, Any] | None = None

    def normal_force_target(self) -> float:
        """The normal force the controller is given [N]: the target, clamped to what the
        finger can press once the first stable contact has fixed the direction target."""
        return self.spec.target.normal_force if math.isnan(self.fn_target) else self.fn_target

    def friction_report(self) -> dict[str, Any] | None:
        """The joints' identified friction at the first stable contact and now (None without
        an identification)."""
        p = self.percept
        if p is None or p.friction is None:
            return None
        return {"final": p.friction.as_dict(), "at_contact": self.friction_at_contact}


FORCE_FEASIBILITY = ForceFeasibility()
"""The normal-force bound of the pose at the first stable contact (0.9 of the torque caps)."""


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


class ControlLoop:
    """The control tick of a hand (see the module docstring).

    Args:
        hand: the controller's hand model.
        fingers: the controlled fingers (at least one; each at most once).
        q_hold: (16,) the configuration the other fingers are held at [rad] (default: the
            model's neutral configuration; :meth:`reset` may change it).
        hold: the controller of the other fingers (default: :class:`HoldController`).
        compute_hook: called around each controller's compute (fault injection).
        record_frames: keep every new tactile frame (``meta["frames"]``: (t, counts) of the
            first finger).
        capacity: ticks the log allocates at first (it grows when needed).
    """

    def __init__(
        self,
        hand: HandModel,
        fingers: Sequence[FingerLoop],
        q_hold: FloatArray | None = None,
        hold: HoldController | None = None,
        compute_hook: ComputeHook | None = None,
        record_frames: bool = False,
        capacity: int = 1024,
    ) -> None:
        if not fingers:
            raise InputError("a control loop needs at least one controlled finger")
        names = [f.finger for f in fingers]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"fingers {dup} are given twice; each finger has one FingerLoop")
        self.hand = hand
        self.hold = hold or HoldController()
        self.compute_hook = compute_hook
        self.record_frames = record_frames
        desc = hand.description
        self._states: dict[str, _FingerState] = {}
        for i, f in enumerate(fingers):
            fs = desc.finger_slice(f.finger)
            nv = fs.stop - fs.start
            if f.q_target.shape != (nv,):
                raise InputError(
                    f"q_target of {f.finger} has shape {f.q_target.shape}; the finger has "
                    f"{nv} joints"
                )
            f.controller.configure(f.finger, nv)
            self._states[f.finger] = _FingerState(
                f, f.limits if f.limits is not None else hand.limits(f.finger), fs, i == 0,
                {k: finger_series_name(f.finger, k, i == 0) for k in
                 ("q", "v", "tau", "f_meas_W", "theta_meas", "p", "y", "contact_valid", "phase",
                  "nonfinite", "solver_failure")},
            )  # fmt: skip
        controlled = np.zeros(16, dtype=bool)
        for s in self._states.values():
            controlled[s.slice] = True
        self._held_mask = ~controlled
        self.held = tuple(f for f in FINGERS if not controlled[desc.finger_slice(f)].any())
        self._shapes = controller_shapes(
            {f: s.slice.stop - s.slice.start for f, s in self._states.items()}
        )
        self._capacity = capacity
        self.reset(q_hold)

    # -- state -----------------------------------------------------------------------------
    @property
    def fingers(self) -> tuple[str, ...]:
        """The controlled fingers, in order (the first is the log's ``finger``)."""
        return tuple(self._states)

    def finger(self, name: str) -> FingerLoop:
        """The controlled finger ``name``."""
        s = self._states.get(name)
        if s is None:
            raise InputError(
                f"finger {name!r} is not controlled by this loop; controlled: "
                f"{', '.join(self._states)}"
            )
        return s.spec

    def reset(self, q_hold: FloatArray | None = None) -> None:
        """Start a run: controllers and perception forgotten, targets unset, log emptied.

        Args:
            q_hold: (16,) the hold configuration of the other fingers [rad] (default: the
                last one, or the model's neutral configuration).
        """
        if q_hold is not None:
            q = np.asarray(q_hold, dtype=float)
            if q.shape != (16,) or not np.all(np.isfinite(q)):
                raise InputError(f"q_hold must be 16 finite joint positions [rad], got {q!r}")
            self.q_hold = q.copy()
        elif not hasattr(self, "q_hold"):
            self.q_hold = self.hand.neutral()
        for s in self._states.values():
            s.spec.controller.reset()
            s.spec.perception.reset()
            s.f_d = None
            s.t_direction = None
            s.tau_held = None
            s.last_frame_t = -math.inf
            s.last_info = {}
            s.percept = None
            s.f_meas = _ZERO3
            s.fn_target = math.nan
            s.force_feasible = None
            s.fn_reachable = math.nan
            s.friction_at_contact = None
        self.counts: dict[str, int] = {
            "nonfinite_commands": 0, "solver_failures": 0, "clipped_commands": 0,
            "nonfinite_states": 0,
        }  # fmt: skip
        self.events: list[dict[str, Any]] = []
        self.frames: list[tuple[float, list[list[float]]]] = []
        self._log = SeriesBuilder(self._shapes, self._capacity)
        self._ticks = 0
        self._last_tau = np.zeros(16)
        self.observation: HandObservation | None = None
        self.command: HandCommand | None = None

    def event(self, t: float, what: str, repeat: bool = False) -> None:
        """Record an event (a repeat of the last one only with ``repeat``)."""
        if repeat or not self.events or self.events[-1]["what"] != what:
            self.events.append({"t": t, "what": what})

    def target(self, finger: str) -> FloatArray | None:
        """The finger's desired direction f_d in {W} (None until it is fixed)."""
        self.finger(finger)
        return self._states[finger].f_d

    def target_time(self, finger: str) -> float | None:
        """When the finger's desired direction was fixed [s] (None until then)."""
        self.finger(finger)
        return self._states[finger].t_direction

    def measured_force(self, finger: str) -> FloatArray:
        """The finger's measured force of the last tick in {W} (zeros without a valid
        estimate)."""
        self.finger(finger)
        return self._states[finger].f_meas

    def last_info(self, finger: str) -> dict[str, Any]:
        """The finger's last controller ``Command.info``."""
        self.finger(finger)
        return self._states[finger].last_info

    # -- input checks -------------------------------------------------------------------
    def _check_frames(self, frames: Mapping[str, TactileFrame | None], running: bool,
                      t: float) -> dict[str, TactileFrame | None]:  # fmt: skip
        """The frames to use, one per controlled finger (see "Bad input")."""
        out: dict[str, TactileFrame | None] = {}
        for key, frame in frames.items():
            s = self._states.get(key)
            if s is None:
                raise InputError(
                    f"a tactile frame for finger {key!r}, which this loop does not control; "
                    f"controlled: {', '.join(self._states)}"
                )
            if frame is not None and frame.finger != key:
                raise InputError(f"the frame given for {key!r} is a frame of {frame.finger!r}")
            if frame is not None and frame.timestamp < s.last_frame_t:
                if not running:
                    raise InputError(
                        f"tactile frame of {key} out of time order: taken at {frame.timestamp} s, "
                        f"after one taken at {s.last_frame_t} s"
                    )
                self.event(t, "frame_out_of_order", repeat=True)
                frame = s.percept.frame if s.percept is not None else None
            out[key] = frame
        return out

    def _check_state(self, joint_state: JointState) -> bool:
        """True when the joint state is finite; raises on a wrong size (and, at the first
        tick, on a non-finite state)."""
        try:
            q = np.asarray(joint_state.q, dtype=float)
            v = np.asarray(joint_state.v, dtype=float)
        except (AttributeError, TypeError, ValueError) as exc:
            raise InputError(f"joint_state must be a JointState of 16 joints: {exc}") from None
        if q.shape != (16,) or v.shape != (16,):
            raise InputError(
                "joint_state must have 16 positions and velocities, got q "
                f"{q.shape} and v {v.shape}"
            )
        finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(v)))
        if not finite and self._ticks == 0:
            raise InputError("joint_state is not finite (NaN or Inf in q or v) at the first tick")
        return finite

    # -- the tick ------------------------------------------------------------------------
    def safe_hold(self, joint_state: JointState | None = None) -> FloatArray:
        """What a world commands when it must stop controlling: gravity compensation plus the
        hold PD toward the CURRENT position (so only its damping acts: g - K_d v), for all 16
        joints, clipped to the limits [N m]. Without ``joint_state`` (or with a non-finite
        one): gravity at the model's last finite state."""
        hand = self.hand
        if joint_state is not None:
            q = np.asarray(joint_state.q, dtype=float)
            v = np.asarray(joint_state.v, dtype=float)
            if (
                q.shape == (16,)
                and v.shape == (16,)
                and np.all(np.isfinite(q))
                and np.all(np.isfinite(v))
            ):
                hand.update(q, v)
                tau = self.hold.torques(hand.gravity_torques(), q, v, q)
                return np.clip(tau, -hand.tau_max, hand.tau_max)
        return np.clip(hand.gravity_torques(), -hand.tau_max, hand.tau_max)

    def tick(
        self, t: float, joint_state: JointState, frames: Mapping[str, TactileFrame | None]
    ) -> FloatArray:
        """One control tick (see the module docstring): the 16 torques to send [N m]."""
        running = self._ticks > 0
        use = self._check_frames(frames, running, t)
        t0 = time.perf_counter()
        hand = self.hand
        try:
            q, v = joint_state.q, joint_state.v
            hand.update(q, v)  # checks 16 finite positions and velocities (once a tick)
        except (AttributeError, InputError):
            # a wrong size raises; a non-finite state raises at the first tick, later it
            # takes the fault path
            if self._check_state(joint_state):
                raise
            self.counts["nonfinite_states"] += 1
            self.event(t, "nonfinite_state")
            tau = self.safe_hold()
            self._last_tau = tau
            return tau
        observations: dict[str, Observation] = {}
        commands: dict[str, Command] = {}
        verdicts: dict[str, Verdict] = {}
        applied: dict[str, FloatArray] = {}
        for name, s in self._states.items():
            frame = use.get(name)
            if frame is not None:
                s.last_frame_t = float(frame.timestamp)
            obs = self._observe(s, t, frame)
            observations[name] = obs
            tau_f, cmd, verdict = self._command(s, obs, t)
            commands[name], verdicts[name], applied[name] = cmd, verdict, tau_f
        g = hand.gravity_torques()
        tau16 = self.hold.torques(g, q, v, self.q_hold)
        for name, s in self._states.items():
            tau16[s.slice] = applied[name]
        tau16 = np.clip(tau16, -hand.tau_max, hand.tau_max)
        for name, s in self._states.items():
            s.tau_held = applied[name]
        tick_us = (time.perf_counter() - t0) * 1e6
        self._log_tick(t, q, v, commands, verdicts, applied, tick_us)
        for name, s in self._states.items():
            cmd = commands[name]
            s.last_info = cmd.info
            bad = verdicts[name] == "nonfinite"
            what = "nonfinite_command" if bad else (
                "solver_failure" if cmd.info.get("solver_failure") else "")  # fmt: skip
            if what:
                self.event(t, what)
        self.observation = HandObservation(t, joint_state, observations, self.held, g, self.q_hold)
        self.command = HandCommand(tau16, commands, verdicts, applied)
        self._ticks += 1
        self._last_tau = tau16
        return tau16

    def _observe(self, s: _FingerState, t: float, frame: TactileFrame | None) -> Observation:
        """Perception, events, target: the finger's observation of this tick."""
        spec = s.spec
        p = spec.perception.update(frame, t, s.tau_held)
        s.percept = p
        for what in p.events:
            if what == "contact_unstable":
                if s.f_d is not None:
                    self.event(t, what, repeat=True)
            else:
                self.event(t, what, repeat=what == "model_mismatch")
        if p.new_frame and self.record_frames and s.first and p.frame is not None:
            self.frames.append((p.frame.timestamp, p.frame.counts.tolist()))
        self._resolve_target(s, t, p)
        return Observation(
            t=t, finger=spec.finger, kinematics=p.kinematics, limits=s.limits, tactile=p.frame,
            contact=p.contact, stability=p.stability, q_target=spec.q_target,
            desired_direction_W=s.f_d, normal_force_target=s.normal_force_target(),
            friction_estimate=spec.friction_estimate, sensor_fault=p.fault,
            torque_bias=p.torque_bias,
        )  # fmt: skip

    def _resolve_target(self, s: _FingerState, t: float, p: Percept) -> None:
        """Fix f_d at the first stable contact (with a measured force when the rule reads it)."""
        c = p.contact
        if s.f_d is not None or c is None or not c.valid or p.stability.y != 1:
            return
        target = s.spec.target
        if target.needs_measured_force and not np.linalg.norm(c.force_W) > 0:
            return
        s.f_d = target.desired_direction(c, p.kinematics.R_WE)
        s.t_direction = t
        self._clamp_normal_force(s, t, p)

    def _clamp_normal_force(self, s: _FingerState, t: float, p: Percept) -> None:
        """Bound the normal-force target by what the finger can press in this pose along the
        direction target (:class:`~qpfinger.control.force_feasibility.ForceFeasibility`: the
        estimated normal and the controller's cone, the model's gravity and torque bias, the
        identified Coulomb friction kept in reserve); a target above it is clamped and
        reported (``force_infeasible``)."""
        c, kin = p.contact, p.kinematics
        assert c is not None and s.f_d is not None
        fric = None
        if p.friction is not None:
            fric = np.where(p.friction.converged, np.nan_to_num(p.friction.coulomb), 0.0)
            s.friction_at_contact = p.friction.as_dict()
            if not np.all(p.friction.converged):  # too little motion, or one way only
                self.event(t, "friction_not_identified")
        try:
            bound = FORCE_FEASIBILITY.bound(
                kin.J_v, kin.g, s.limits.tau_max, c.normal_W, s.f_d,
                s.spec.reference_friction, p.torque_bias, fric,
            )  # fmt: skip
        except InputError:  # a degenerate normal: the target stays, nothing was bounded
            return
        target = s.spec.target.normal_force
        s.fn_reachable = bound.max_normal_force
        s.force_feasible = bool(target <= bound.max_normal_force)
        s.fn_target = min(target, bound.max_normal_force)
        if not s.force_feasible:
            self.event(t, "force_infeasible")

    def _command(self, s: _FingerState, obs: Observation, t: float
                 ) -> tuple[FloatArray, Command, Verdict]:  # fmt: skip
        """The finger's controller command, guarded: (torques, command, verdict)."""
        controller: Controller = s.spec.controller
        hook = self.compute_hook
        if hook is not None:
            hook.before_compute(controller, t)
        try:
            cmd = controller.compute(obs)
        except Exception as exc:  # a controller bug must not reach the hand
            cmd = Command(
                np.full(s.slice.stop - s.slice.start, np.nan),
                {"phase": "fallback", "fallback": f"controller raised {exc!r}"},
            )
        if hook is not None:
            hook.after_compute(controller, t)
        tau, verdict = guard_torques(cmd.tau, obs.limits, obs.kinematics.g)
        if verdict == "nonfinite":
            self.counts["nonfinite_commands"] += 1
        elif verdict == "clipped":
            self.counts["clipped_commands"] += 1
        if cmd.info.get("solver_failure"):
            self.counts["solver_failures"] += 1
        return tau, cmd, verdict

    def _log_tick(
        self, t: float, q: FloatArray, v: FloatArray, commands: Mapping[str, Command],
        verdicts: Mapping[str, Verdict], applied: Mapping[str, FloatArray], tick_us: float,
    ) -> None:  # fmt: skip
        """One row of the controller log (written in place)."""
        i, cols = self._log.next_row()
        cols["t"][i] = t
        cols["tick_us"][i] = tick_us
        nan = math.nan
        for name, s in self._states.items():
            p = s.percept
            assert p is not None
            c = p.contact
            valid = c is not None and c.valid
            f_meas = c.force_W if valid else _ZERO3  # type: ignore[union-attr]
            s.f_meas = f_meas
            info = commands[name].info
            k = s.names
            cols[k["q"]][i] = q[s.slice]
            cols[k["v"]][i] = v[s.slice]
            cols[k["tau"]][i] = applied[name]
            cols[k["f_meas_W"]][i] = f_meas
            cols[k["theta_meas"]][i] = angle_between(f_meas, s.f_d) if s.f_d is not None else nan
            cols[k["p"]][i] = p.stability.p
            cols[k["y"]][i] = p.stability.y
            cols[k["contact_valid"]][i] = float(valid)
            cols[k["phase"]][i] = PHASES.get(str(info.get("phase", "approach")), 0)
            cols[k["nonfinite"]][i] = float(verdicts[name] == "nonfinite")
            cols[k["solver_failure"]][i] = float(bool(info.get("solver_failure")))

    # -- the record ----------------------------------------------------------------------
    def meta(self) -> dict[str, Any]:
        """The controller log's metadata (see :mod:`~qpfinger.loop.controller_log`)."""
        first = next(iter(self._states.values()))
        spec = first.spec
        meta: dict[str, Any] = {
            "controller": spec.controller.describe(),
            "finger": spec.finger,
            "fingers": list(self._states),
            "held": list(self.held),
            "hold": self.hold.describe(),
            "desired_direction_W": None if first.f_d is None else first.f_d.tolist(),
            "t_direction": first.t_direction,
            "friction_estimate": spec.friction_estimate,
            "reference_friction": spec.reference_friction,
            "normal_force_target": spec.target.normal_force,
            "force_feasible": first.force_feasible,
            "normal_force_reachable": _finite_or_none(first.fn_reachable),
            "normal_force_clamped": first.normal_force_target(),
            "joint_friction": first.friction_report(),
            "limits_tau_max": first.limits.tau_max.tolist(),
            "counts": dict(self.counts),
            "fault_events": list(self.events),
            "last_info": {
                k: v for k, v in first.last_info.items() if isinstance(v, (int, float, str, bool))
            },
        }
        if len(self._states) > 1:
            meta["per_finger"] = {
                name: {
                    "controller": s.spec.controller.describe(),
                    "desired_direction_W": None if s.f_d is None else s.f_d.tolist(),
                    "t_direction": s.t_direction,
                    "normal_force_target": s.spec.target.normal_force,
                    "force_feasible": s.force_feasible,
                    "normal_force_reachable": _finite_or_none(s.fn_reachable),
                    "normal_force_clamped": s.normal_force_target(),
                    "joint_friction": s.friction_report(),
                    "limits_tau_max": s.limits.tau_max.tolist(),
                }
                for name, s in self._states.items()
            }
        if self.record_frames:
            meta["frames"] = self.frames
        return meta

    def log(self) -> ControllerLog:
        """The controller log of the run so far (copies)."""
        return ControllerLog(self._log.arrays(), self.meta())
