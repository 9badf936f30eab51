"""The perception chain of one fingertip: what arrives from a hand turned into what its
controller observes.

Per control tick, given the latest tactile frame that has arrived and the hand model already
updated to the joint state of the tick (:meth:`~qpfinger.hand.HandModel.update`):

1. the :class:`~qpfinger.tactile.SensorMonitor` checks the stream (non-finite, saturated,
   stale, frozen frames block; late or noisy ones warn);
2. on a NEW usable frame, the :class:`~qpfinger.tactile.ContactEstimator` estimates the
   contact frame and the (pseudo-)force at the fingertip pose of the model, the
   :class:`~qpfinger.perception.ForceFilter` low-passes that force across frames, and the
   :class:`~qpfinger.stability.StabilityClassifier` updates the contact state y (on the
   frame itself);
3. a blocking fault drops the estimate and forces y = 0 (and restarts the classifier's
   window on a new faulty frame), so that the controllers fall back to their approach;
4. the finger's dynamics are taken at the estimated contact point (the pad centre without
   a valid contact);
5. the :class:`~qpfinger.perception.ModelResidualMonitor` judges the free-motion torque
   residual (a model mismatch);
6. the :class:`~qpfinger.perception.MomentumObserver` estimates the finger's external joint
   torque from the joints alone; in free motion the
   :class:`~qpfinger.perception.FrictionIdentifier` fits the joints' friction to it; in
   contact, with a calibrated estimate (newtons), the
   :class:`~qpfinger.perception.ForceFusion` fuses the joints' force with the taxels', each
   with its uncertainty (reported; with ``close_on_fused`` the percept's contact carries the
   fused force, in the taxels' own frame, normal and location).

Between new frames the contact estimate and the stability are held. The same chain serves
the simulated hand (:mod:`qpfinger.simulation.runner`) and a real one: it never looks at
where the frames come from. What happened is reported as ``events`` (the fault's name,
``contact_unstable`` when y falls from 1 to 0, ``model_mismatch`` when the monitor first
flags, ``observer_diverged`` when the observer restarts, ``force_sources_disagree`` when the
joints' and the taxels' forces differ beyond their uncertainties and the taxels' own is
used), for the loop to record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.hand import HandModel
from qpfinger.perception.force_filter import ForceFilter
from qpfinger.perception.force_fusion import ForceFusion, FusedForce
from qpfinger.perception.friction_identifier import (
    FrictionEstimate,
    FrictionIdentifier,
    joint_torque_uncertainty,
)
from qpfinger.perception.model_monitor import ModelResidualMonitor
from qpfinger.perception.momentum_observer import MomentumObserver
from qpfinger.stability import StabilityClassifier
from qpfinger.tactile import ContactEstimator
from qpfinger.tactile.sensor_monitor import SensorMonitor
from qpfinger.tactile.sensor_spec import SensorSpec
from qpfinger.types import ContactEstimate, FingerKinematics, FloatArray, Stability, TactileFrame

NO_FRAME = Stability(0.0, 0, "no frame yet")


@dataclass(frozen=True)
class Percept:
    """What the chain made of one tick.

    Attributes:
        frame: the latest frame the chain took (None before the first one).
        new_frame: a new usable frame went through the estimator and the classifier at
            this tick.
        contact: the contact estimate (None before the first usable frame and during a
            blocking sensor fault).
        stability: the classifier's output (y = 0 during a blocking fault, with the reason).
        fault: "" when the stream is healthy, else the fault the monitor found (blocking or
            a warning, see :mod:`qpfinger.tactile.sensor_monitor`).
        kinematics: the finger's dynamics at the estimated contact point (the pad centre
            without a valid estimate).
        events: what happened at this tick: the fault's name (on every tick it lasts),
            ``contact_unstable``, ``model_mismatch``.
        torque_bias: the joint torques the model misses, estimated in free motion [N m]
            (None before the model monitor has enough free motion, or without one).
        external_torque: the observer's external joint torque r [N m] (None without an
            observer or before its first interval).
        friction: the joints' identified friction (None without an identifier).
        fused: the fused force of this tick (None outside a calibrated contact, without a
            fusion, or before the observer is ready).
    """

    frame: TactileFrame | None
    new_frame: bool
    contact: ContactEstimate | None
    stability: Stability
    fault: str
    kinematics: FingerKinematics
    events: tuple[str, ...]
    torque_bias: FloatArray | None = None
    external_torque: FloatArray | None = None
    friction: FrictionEstimate | None = None
    fused: FusedForce | None = None


class PerceptionChain:
    """Monitor -> estimator -> classifier -> kinematics at the contact, for one fingertip.

    Args:
        finger: the fingertip's finger.
        hand: the controller's hand model (updated by the loop at every tick, before
            :meth:`update`).
        estimator: the fingertip's contact estimator.
        classifier: the contact-stability classifier.
        monitor: the tactile stream's health monitor.
        model_monitor: the free-motion model residual monitor (None: not judged).
        pad_point_E: the point of the fingertip in {E} where the dynamics are taken without
            a valid contact estimate [m] (default: the estimator's pad centre).
        force_filter: the low-pass of the estimated force (None: each frame's own).
        observer: the finger's momentum observer (None: no force from the joints).
        friction: the joints' friction identification (None: not identified; needs the
            observer).
        fusion: the fusion of the joints' and the taxels' force (None: the taxels' alone;
            needs the observer).
        joint_sigma: the model's own joint-torque uncertainty [N m] (with the friction's).
        friction_default: the friction uncertainty of a joint whose friction is not
            identified [N m] (0.01: the largest the scenarios inject).
        close_on_fused: the percept's contact carries the fused force (else the taxels'
            own, and the fused one is only reported in ``Percept.fused``).
    """

    def __init__(
        self,
        finger: str,
        hand: HandModel,
        estimator: ContactEstimator,
        classifier: StabilityClassifier,
        monitor: SensorMonitor,
        model_monitor: ModelResidualMonitor | None = None,
        pad_point_E: FloatArray | None = None,
        force_filter: ForceFilter | None = None,
        observer: MomentumObserver | None = None,
        friction: FrictionIdentifier | None = None,
        fusion: ForceFusion | None = None,
        joint_sigma: float = 0.002,
        friction_default: float = 0.01,
        close_on_fused: bool = False,
    ) -> None:
        self.finger = finger
        self.hand = hand
        self.estimator = estimator
        self.classifier = classifier
        self.monitor = monitor
        self.model_monitor = model_monitor
        self.force_filter = force_filter
        self.observer = observer
        self.friction = friction if observer is not None else None
        self.fusion = fusion if observer is not None else None
        if not (math.isfinite(joint_sigma) and joint_sigma > 0 and friction_default >= 0):
            raise InputError("joint_sigma must be > 0 and friction_default >= 0 [N m]")
        self.joint_sigma = float(joint_sigma)
        self.friction_default = float(friction_default)
        self.close_on_fused = bool(close_on_fused)
        self._sigma_of: FrictionEstimate | None = None
        self._sigma = np.zeros(0)
        self._offset = np.zeros(0)
        self.pad_point_E = estimator.layout.pad_centre()[0] if pad_point_E is None else pad_point_E
        self.reset()

    @classmethod
    def for_sensor(
        cls,
        finger: str,
        hand: HandModel,
        estimator: ContactEstimator,
        classifier: StabilityClassifier,
        sensor: SensorSpec,
        pad_point_E: FloatArray | None = None,
        force_filter: ForceFilter | None = None,
    ) -> PerceptionChain:
        """The chain of a fingertip whose stream is described by ``sensor`` (the monitor is
        :meth:`SensorSpec.monitor`), with the free-motion model monitor on the hand model's
        joint damping of the finger, the default force filter (``force_filter`` None), and the
        force from the joints: the momentum observer on the same damping, the friction
        identification and the fusion (reported; the taxels' force closes the loop)."""
        fs = hand.description.finger_slice(finger)
        damping = hand.model.damping[hand.idx_v[fs]]
        return cls(
            finger, hand, estimator, classifier, sensor.monitor(), ModelResidualMonitor(damping),
            pad_point_E, force_filter if force_filter is not None else ForceFilter(),
            MomentumObserver(damping), FrictionIdentifier(len(damping)), ForceFusion(),
        )  # fmt: skip

    def reset(self) -> None:
        """Forget the episode (stream, estimate, classifier window, model residuals)."""
        self.frame: TactileFrame | None = None
        self.contact: ContactEstimate | None = None
        self.stability = NO_FRAME
        self.monitor.reset()
        self.classifier.reset()
        if self.model_monitor is not None:
            self.model_monitor.reset()
        if self.force_filter is not None:
            self.force_filter.reset()
        if self.observer is not None:
            self.observer.reset()
        if self.friction is not None:
            self.friction.reset()

    def _estimate(self, frame: TactileFrame) -> ContactEstimate | None:
        """The frame's estimate at the model's fingertip pose; a frame the estimator rejects
        (NaN, wrong shape) gives no estimate instead of stopping the loop."""
        _, R_WE = self.hand.tip_pose(self.finger)
        try:
            return self.estimator.estimate(frame, R_WE)
        except InputError:
            return None

    def update(
        self, frame: TactileFrame | None, t: float, tau_applied: FloatArray | None
    ) -> Percept:
        """This tick's percept.

        Args:
            frame: the latest tactile frame that has arrived (None before the first).
            t: the tick's time [s].
            tau_applied: the finger's torques held over the interval that ends now [N m]
                (None at the first tick), for the model residual.
        """
        events: list[str] = []
        fresh = False
        health = self.monitor.check(frame, t)
        if not health.ok:
            self.contact = None
            if self.force_filter is not None:
                self.force_filter.reset()
            self.stability = Stability(0.0, 0, f"sensor fault: {health.fault}")
            if health.new_frame:
                self.frame = frame
                self.classifier.reset()
            events.append(health.fault)
        elif frame is not None and frame is not self.frame:
            if health.fault:  # a warning: the frame is still the best there is
                events.append(health.fault)
            self.frame = frame
            fresh = True
            self.contact = self._estimate(frame)
            if self.force_filter is not None:
                self.contact = self.force_filter.update(self.contact, float(frame.timestamp))
            y_before = self.stability.y
            self.stability = self.classifier.update(frame, t)
            if y_before == 1 and self.stability.y == 0:
                events.append("contact_unstable")
        contact = self.contact
        valid = contact is not None and contact.valid
        point_E = contact.position_E if valid else self.pad_point_E  # type: ignore[union-attr]
        kin = self.hand.finger_kinematics(self.finger, point_E)
        mm = self.model_monitor
        bias = None
        if mm is not None:
            was_flagged = mm.flagged
            if mm.update(t, kin, tau_applied, not valid and health.ok) and not was_flagged:
                events.append("model_mismatch")
            bias = mm.torque_bias
        r = fric = fused = None
        obs = self.observer
        if obs is not None:
            was_diverged = obs.diverged
            r = obs.update(t, kin, tau_applied)
            if obs.diverged and not was_diverged:
                events.append("observer_diverged")
            if self.friction is not None:
                self.friction.update(t, kin.v, obs.impulse_rate, not valid and health.ok)
                fric = self.friction.estimate()
            if self.fusion is not None and valid and contact.in_newtons and obs.ready:  # type: ignore[union-attr]
                fused, contact = self._fuse(kin, r, fric, contact)  # type: ignore[arg-type]
                if not fused.agree:
                    events.append("force_sources_disagree")
        return Percept(self.frame, fresh, contact, self.stability, health.fault, kin,
                       tuple(events), bias, r, fric, fused)  # fmt: skip

    def _joint_uncertainty(
        self, fric: FrictionEstimate | None, n: int
    ) -> tuple[FloatArray, FloatArray]:
        """:func:`~qpfinger.perception.friction_identifier.joint_torque_uncertainty`, computed
        again only when the estimate changes (the identifier keeps it between fits)."""
        if fric is None or fric is not self._sigma_of:
            self._sigma, self._offset = joint_torque_uncertainty(
                fric, n, self.joint_sigma, self.friction_default
            )
            self._sigma_of = fric
        return self._sigma, self._offset

    def _fuse(
        self, kin: FingerKinematics, r: FloatArray, fric: FrictionEstimate | None,
        contact: ContactEstimate,
    ) -> tuple[FusedForce, ContactEstimate]:  # fmt: skip
        """The fused force and the contact that carries it (the taxels' frame)."""
        assert self.fusion is not None
        sigma, offset = self._joint_uncertainty(fric, r.shape[0])
        fused = self.fusion.fuse(kin.J_v, r - offset, sigma, contact.force_W,
                                 contact.edge_share, contact.normal_W)  # fmt: skip
        if not (fused.agree and self.close_on_fused):
            return fused, contact
        R_WC = kin.R_WE @ contact.R_EC
        return fused, replace(contact, force_W=fused.force_W, force_C=R_WC.T @ fused.force_W)
