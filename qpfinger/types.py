"""Small frozen dataclasses passed between the stages of one control tick.

Conventions (see the README, "Conventions"):
    * Frames: {W} world, {E} fingertip frame (the URDF tip link), {C} contact frame with axes
      (o, t, n) as columns, n the OUTWARD normal of the fingertip surface (it points into the
      object), {k} frame of taxel k with z the outward normal.
    * ``f`` is the force that the FINGERTIP applies to the object: pressing gives f . n > 0.
    * SI units everywhere (m, rad, N, N m, s); sensor counts only in :class:`TactileFrame`.

Arrays are numpy float64 arrays. The dataclasses are frozen, but numpy arrays inside them are
not copied: treat them as read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

FINGERS: tuple[str, ...] = ("index", "middle", "ring", "thumb")
"""The four fingers, in the project's joint order (ff, mf, rf, th)."""

FINGER_PREFIX: dict[str, str] = {"index": "ff", "middle": "mf", "ring": "rf", "thumb": "th"}


@dataclass(frozen=True)
class JointState:
    """Joint positions ``q`` [rad] and velocities ``v`` [rad/s] of the 16 joints at ``t`` [s]."""

    q: FloatArray
    v: FloatArray
    t: float


@dataclass(frozen=True)
class ContactPoint:
    """One ground-truth contact between a fingertip and the world, as MuJoCo knows it.

    Attributes:
        position: contact point in {W} [m].
        normal: unit normal in {W}, pointing from the fingertip INTO the object.
        force: force of the fingertip on the object in {W} [N] (pressing: force . normal > 0).
        slip_speed: tangential sliding speed of the fingertip surface relative to the object
            at the contact [m/s].
        other: name of the other geom (the object).
        body: the world's index of the body the other geom belongs to (-1: not given; unnamed
            geoms share the name "", their bodies do not).
    """

    position: FloatArray
    normal: FloatArray
    force: FloatArray
    slip_speed: float
    other: str = ""
    body: int = -1


@dataclass(frozen=True)
class TactileFrame:
    """One sample of one sensorised fingertip.

    Attributes:
        timestamp: time at which the sample was TAKEN, on the controller's clock [s] (the
            world stamps it: the simulation's time, or a real stream's stamp mapped onto the
            clock the world ticks the control loop with).
        finger: one of :data:`FINGERS`.
        counts: (n_taxels, 3) raw readings in each taxel's frame {k}: x, y shear and z normal,
            in sensor counts (uncalibrated "pseudo-force"), offset already removed by the
            sensor's tare unless the sensor model says otherwise.
        received: time at which the sample reaches the controller (timestamp + latency), on
            the same clock [s].
    """

    timestamp: float
    finger: str
    counts: FloatArray
    received: float = 0.0


@dataclass(frozen=True)
class ContactEstimate:
    """Contact frame and pseudo-force estimated from one tactile frame.

    Attributes:
        valid: True when there is enough signal on enough taxels to trust the rest.
        position_E: contact position c in {E} [m].
        R_EC: rotation of {C} in {E} (columns o, t, n).
        force_C: pseudo-force in {C} (sensor units after calibration gains; N when calibrated).
        force_W: pseudo-force in {W}, given the fingertip pose: R_WE R_EC force_C.
        normal_W: contact normal n in {W}.
        active_taxels: number of taxels above the activity threshold.
        total_signal: sum of the taxel magnitudes ||f_k||.
        in_newtons: the forces are in newtons (the estimator applied a calibration), not
            sensor counts: a controller may then close a force loop on them.
        edge_share: share of the signal read by the taxels on the boundary of the array
            (:meth:`~qpfinger.tactile.TaxelLayout.boundary`) [-]: near 0 for a contact inside
            the array, towards 1 for one at or beyond its edge, whose load is then partly
            beside the array (the magnitude reads low, the centroid is pulled inside).
    """

    valid: bool
    position_E: FloatArray
    R_EC: FloatArray
    force_C: FloatArray
    force_W: FloatArray
    normal_W: FloatArray
    active_taxels: int = 0
    total_signal: float = 0.0
    in_newtons: bool = False
    edge_share: float = 0.0


@dataclass(frozen=True)
class Stability:
    """Output of the contact-stability classifier: probability ``p`` of stable contact and ``y``.

    ``y = 1`` when ``p >= 0.5`` (paper, eq. 1). ``reason`` explains a forced ``y = 0``
    (e.g. ``"window too short"``, ``"non-finite frame"``), empty otherwise.
    """

    p: float
    y: int
    reason: str = ""


@dataclass(frozen=True)
class FingerKinematics:
    """What a controller needs of one finger's dynamics at the current (q, v).

    All Jacobians are expressed in {W} (pinocchio's LOCAL_WORLD_ALIGNED) and restricted to the
    finger's 4 joints.

    Attributes:
        finger: finger name.
        q, v: the finger's joint positions [rad] and velocities [rad/s], shape (4,).
        M: (4, 4) joint-space inertia [kg m^2] (armature included).
        h: (4,) Coriolis, centrifugal and gravity torques [N m]; M qdd + h = tau + J^T f_ext.
        g: (4,) gravity torques [N m].
        p_tip: tip frame origin in {W} [m].
        R_WE: rotation of {E} in {W}.
        point_E: the point (in {E}) at which ``J_v`` and ``dJv_v`` are taken [m].
        p_point: that point in {W} [m].
        J_v: (3, 4) linear Jacobian of that point.
        J_w: (3, 4) angular Jacobian of {E}.
        dJv_v: (3,) dJ_v/dt v, the velocity-product acceleration of the point [m/s^2].
        dJw_v: (3,) dJ_w/dt v [rad/s^2].
    """

    finger: str
    q: FloatArray
    v: FloatArray
    M: FloatArray
    h: FloatArray
    g: FloatArray
    p_tip: FloatArray
    R_WE: FloatArray
    point_E: FloatArray
    p_point: FloatArray
    J_v: FloatArray
    J_w: FloatArray
    dJv_v: FloatArray
    dJw_v: FloatArray


@dataclass(frozen=True)
class FingerLimits:
    """Limits of one finger's 4 joints: torque [N m], position [rad], velocity [rad/s]."""

    tau_max: FloatArray
    q_min: FloatArray
    q_max: FloatArray
    v_max: FloatArray


@dataclass(frozen=True)
class ObjectState:
    """Pose and twist of a held object, in {W} (a simulator's ground truth, or an estimate).

    Attributes:
        position: (3,) its centre of mass [m].
        rotation: (3, 3) R_WO, its axes in {W}.
        velocity: (3,) velocity of its centre of mass [m/s].
        angular_velocity: (3,) [rad/s].
    """

    position: FloatArray
    rotation: FloatArray
    velocity: FloatArray
    angular_velocity: FloatArray


@dataclass(frozen=True)
class Observation:
    """Everything a controller is given at one tick (identical for simulation and hardware).

    Attributes:
        t: controller time [s].
        finger: the controlled finger.
        kinematics: the finger's dynamics at the current state, with ``point_E`` at the
            estimated contact (or the pad centre when there is no valid contact).
        limits: the finger's limits.
        tactile: the latest tactile frame that has arrived (None before the first one).
        contact: contact estimate from that frame (None before the first frame).
        stability: classifier output for the current window.
        q_target: approach target of the finger's joints [rad] (the PD set point).
        desired_direction_W: unit desired force direction f_d in {W}, or None when the scenario
            defines it relative to the first stable measured direction and that is not known yet.
        normal_force_target: desired normal force [N] (controllers that track it).
        friction_estimate: friction coefficient the controller is told (an estimate) [-].
        sensor_fault: "" when the tactile stream is healthy, else the fault the loop detected
            (``non_finite``, ``saturated``, ``stale``, ``frozen``, ``late``, ``noisy``); the
            contact estimate is then None and the stability y = 0.
        torque_bias: (4,) the joint torques the controller's model misses [N m], estimated in
            free motion (:class:`~qpfinger.perception.ModelResidualMonitor`): the hand needs
            tau = M qdd + h - torque_bias + J^T f. None when not (yet) estimated.
    """

    t: float
    finger: str
    kinematics: FingerKinematics
    limits: FingerLimits
    tactile: TactileFrame | None
    contact: ContactEstimate | None
    stability: Stability
    q_target: FloatArray
    desired_direction_W: FloatArray | None
    normal_force_target: float = 0.5
    friction_estimate: float = 0.8
    sensor_fault: str = ""
    torque_bias: FloatArray | None = None


@dataclass(frozen=True)
class Command:
    """A controller's output: joint torques of the controlled finger and what happened.

    Attributes:
        tau: (4,) joint torques [N m], finite and within the limits.
        info: free-form diagnostics (phase, theta, solver status, fallback, target_clamped,
            ...). Values are plain Python scalars, strings or short lists.
    """

    tau: FloatArray
    info: dict[str, Any] = field(default_factory=dict)
