"""The QP force-direction controller: one QP per tick for the torques of the controlled finger.

Phases:

1. **approach** (until the contact is stable, ``stability.y == 1`` with a valid contact
   estimate, AND settled): the paper's PD with gravity compensation toward ``obs.q_target``,
   ``tau = M (Kp e - Kd v) + K0 clip(e, +-e0) - D0 v + g - b``, e = q_target - q, b the
   model residual's torque bias when there is one. K0 = ``approach.stiffness_floor`` and D0
   = ``approach.damping_floor`` give every joint a stiffness the inertia-scaled PD cannot:
   the Allegro's distal joint has M_33 ~ 6e-5 kg m^2, so M Kp is 0.025 N m/rad at Kp = 400,
   and a joint friction of 0.01 N m would leave it 0.4 rad short of its target (the contact
   then lands beside the taxel array); e0 = ``approach.floor_error_limit`` caps that extra
   torque at K0 e0. The floor acts in free motion only (no valid contact estimate): once the
   fingertip touches, the press is the PD's alone, as without friction. Settled: the
   material point at the estimated contact slides slower than ``contact.settle_speed`` (its
   velocity ``J_c v`` from the joint encoders, less the normal part), or the contact was
   first classified stable at least ``contact.settle_timeout`` ago. The classifier sees the
   taxels through a window and a latency and may call a contact stable while it still slides
   after the impact; starting the QP then counts that slide against the direction phase.
2. **direction**: each tick, the QP of the recipe (dynamics, pivot about the contact,
   rotation, normal force, force direction closed on the measured tactile direction,
   friction pyramid, torque and joint limits) gives tau. When the phase starts the controller
   records the pivot anchor p_c0 (the contact point; it then rolls with the contact, see
   :class:`~qpfinger.control.qp.pivot_task.PivotTask`), the fingertip orientation (the
   reference of the rotation task's orientation servo) and the first stable measured
   direction (the target when the scenario gives none). Once the contact estimate has been
   invalid for ``contact.lost_time`` seconds of the controller's clock it approaches again.

The QP is the recipe's :class:`~qpfinger.control.qp.Formulation` with one chain (the
finger's joints) and one :class:`~qpfinger.control.qp.FingertipContact`; each tick the
controller updates the chain (the finger's dynamics at the estimated contact) and the
contact (target, tangent basis, rotation error, direction PI: one compiled call), then
assembles and solves.

A desired direction outside the friction cone (the friction estimate minus the pyramid's
margin) is not an error: the controller steers to the closest direction on the cone's
boundary and says ``info["target_clamped"] = True``. When the solver finds no solution the
controller commands a safe fallback (gravity compensation plus a small push along the
contact normal through J_c^T), says ``info["fallback"] = reason``, counts it and solves again
at the next tick. Setting ``inject_solver_failure = True`` (the fault injector of the
closed loop does, during a ``solver_fail`` window) makes every solve of the direction phase
take exactly that path, as if the backend had raised
:class:`~qpfinger.exceptions.NoSolutionFound` (status ``"injected"``). Non-finite
observations never produce non-finite torques: the command always goes through
:func:`~qpfinger.control.controller.safe_torque`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any, cast

import numpy as np

from qpfinger.control.controller import Controller, safe_torque
from qpfinger.control.qp.contact import FingertipContact
from qpfinger.control.qp.formulation import Formulation
from qpfinger.control.qp.recipe import QPRecipe, validate_recipe
from qpfinger.control.qp.solution import QPSolution
from qpfinger.control.qp.solvers import QPSolver
from qpfinger.exceptions import InputError, NoSolutionFound, SolverError
from qpfinger.geometry import Vec3
from qpfinger.hand.hand_description import finger_joints
from qpfinger.types import Command, FingerKinematics, FingerLimits, FloatArray, Observation

_FLOAT64 = np.dtype(np.float64)
_MAX_SAMPLE_DT = 0.1
"""Longest tactile sample interval the direction integral accepts [s]."""
_MAX_KINEMATICS = 1.0e6
"""Largest magnitude of any kinematic entry that is not garbage (M, h, J, v, p, ...)."""
_MAX_FRICTION = 10.0
"""Largest friction estimate taken seriously [-]."""
_MAX_FORCE_TARGET = 1.0e3
"""Largest normal force target taken seriously [N]."""
_MAX_TORQUE_LIMIT = 1.0e3
"""Largest torque limit taken seriously [N m] (larger, non-finite or negative: 0)."""
_MAX_PROBLEM_ENTRY = 1.0e12
"""Largest magnitude of any entry of the assembled QP (P, q, A, b, G, h) that is not garbage.
Nominal ticks stay below about 1e7 (the pivot's weight 1e5 times accelerations)."""
_CLOCK_RESOLUTION = 1e-9
"""Durations on the controller's clock are compared to this [s] (a tick's time is a sum of
float steps: 5 periods of 3 ms may come out 1e-17 s short)."""
CHAIN = "finger"
"""Name of the controller's chain of joints and of its contact (the formulation's variables
are ``qdd:finger``, ``force:finger`` and ``tau:finger``)."""


def _all_sane(*arrays: FloatArray) -> bool:
    """True when every entry is finite and below ``_MAX_KINEMATICS`` in magnitude.

    One concatenation and one reduction; NaN fails the comparison. Absurd magnitudes
    (1e300) are rejected as well as NaN and Inf: they would not make the QP fail quickly, they
    would make it iterate for a long time.
    """
    c = np.concatenate(arrays, axis=None)
    # sum of squares: NaN and Inf propagate, and it bounds every |entry| by _MAX_KINEMATICS
    return bool(c.dot(c) <= _MAX_KINEMATICS * _MAX_KINEMATICS)


def _unit_of(v: object) -> Vec3 | None:
    """Unit vector of a finite non-zero 3-vector (array or sequence), else None."""
    if type(v) is np.ndarray and v.dtype == _FLOAT64 and v.shape == (3,):
        x, y, z = v.tolist()  # the usual case: floats already
    else:
        try:
            arr = v if isinstance(v, np.ndarray) else np.asarray(v, dtype=float)
            if arr.shape != (3,):
                return None
            x, y, z = (float(c) for c in arr.tolist())
        except (TypeError, ValueError):
            return None
    n = math.sqrt(x * x + y * y + z * z)
    if not (math.isfinite(n) and n > 1e-12):
        return None
    inv = 1.0 / n
    return (x * inv, y * inv, z * inv)


class QPController(Controller):
    """Torque controller of one finger that solves the recipe's QP at every tick.

    ``Command.info`` keys: ``phase`` ("approach", "direction" or "fallback" on a fallback
    tick), ``phase_change``, ``stable``, ``target_clamped``, ``theta`` (measured vs feasible
    target) [rad], ``theta_desired`` (measured vs desired) [rad], ``ratio_clamped``,
    ``anchor_reset``, ``target_invalid``, ``qp_time_us`` (assembly + solve) [us],
    ``solver_iterations``, ``normal_force_qp`` (n^T f of the solution) [N],
    ``normal_force_measured`` and ``normal_force_command`` (with an estimate in newtons: the
    measured normal force and what the normal-force task asks of the model) [N], ``fallback``
    (reason), ``fallback_torque``, ``solver_failure``, ``solver_status``, ``fallback_count``,
    ``solver_failures``, ``clipped``, ``error`` (an unexpected exception, also a fallback),
    ``settling`` (approach only: the contact is classified stable but still slides at this
    tangential speed [m/s]).

    Args:
        recipe: a validated recipe (see :func:`~qpfinger.control.qp.recipe.validate_recipe`;
            use :meth:`from_recipe` for a raw dict).
        nv: number of joints of the finger (default: the bundled hand's,
            :func:`~qpfinger.hand.finger_joints`; the control loop sets the model's with
            :meth:`configure`).

    Attributes:
        phase: "approach" or "direction".
        fallback_count: fallback commands since the last :meth:`reset`.
        solver_failures: ticks whose QP had no solution since the last :meth:`reset`.
        last_solution: the last QP solution (x = [qdd, f, tau]), None after a failure.
        inject_solver_failure: fault injection; while True, every direction-phase solve fails
            as if the backend had raised NoSolutionFound (counted, fallback command,
            ``info["solver_failure"]``). Default False.
        formulation: the recipe's QP for one finger; chain and contact: its chain of joints
            and its contact (``CHAIN``); pyramid, pivot, direction_task: the contact's blocks
            of those names (None when the recipe has none); solver: the backend.
    """

    def __init__(self, recipe: QPRecipe, nv: int | None = None) -> None:
        self.recipe = recipe
        self.name = recipe.name
        self.kp_approach = float(recipe.approach["kp"])
        self.kd_approach = float(recipe.approach["kd"])
        self.stiffness_floor = float(recipe.approach["stiffness_floor"])
        self.damping_floor = float(recipe.approach["damping_floor"])
        self.floor_error_limit = float(recipe.approach["floor_error_limit"])
        self.lost_time = float(recipe.contact["lost_time"])
        self.settle_speed = float(recipe.contact.get("settle_speed", 0.0))
        self.settle_timeout = float(recipe.contact.get("settle_timeout", 0.1))
        self.inject_solver_failure = False
        self.normal_push = float(recipe.fallback["normal_push"])
        self._build(finger_joints() if nv is None else int(nv))

    def _build(self, nv: int) -> None:
        """The recipe's formulation for one chain of ``nv`` joints, and its solver."""
        recipe = self.recipe
        self.formulation: Formulation = recipe.build(chains=[(CHAIN, nv)])
        self.chain = self.formulation.chain(CHAIN)
        self.contact = cast("FingertipContact", self.formulation.contact(CHAIN))
        self.pyramid = self.contact.pyramid
        self.pivot = self.contact.block("pivot")
        self.direction_task = self.contact.block("force_direction")
        self.solver: QPSolver = self.formulation.make_solver(recipe.backend, recipe.solver_options)
        variables = self.formulation.variables
        self._nv = int(nv)
        self._tau_slice = variables.slice(self.chain.tau)
        self._force_slice = variables.slice(self.contact.force)
        self.fallback_count = 0
        self.solver_failures = 0
        self.last_solution: QPSolution | None = None
        self.reset()

    def configure(self, finger: str, nv: int) -> None:
        """Fit the QP to the finger's joint count (the loop calls this with the model's);
        rebuilds the formulation and solver when it differs."""
        del finger
        if int(nv) != self._nv:
            self._build(int(nv))
            self.reset()

    @property
    def force_slice(self) -> slice:
        """Where the contact force lies in the QP's solution x [N]."""
        return self._force_slice

    # -- construction --------------------------------------------------------------------
    @classmethod
    def from_recipe(cls, recipe: Mapping[str, Any]) -> QPController:
        """Build from a recipe dict (e.g. ``tomllib`` output of ``formulations/*.toml``).

        Raises:
            ConfigError, UnknownNameError: invalid recipe (the message lists valid choices).
        """
        return cls(validate_recipe(recipe))

    def describe(self) -> dict[str, Any]:
        """Recipe name, solver and every block's parameters."""
        return {
            "name": self.name,
            "controller": "qp",
            "solver": self.recipe.backend,
            "tasks": [t.describe() for t in self.formulation.tasks],
            "constraints": [c.describe() for c in self.formulation.constraints],
            "approach": dict(self.recipe.approach),
            "contact": dict(self.recipe.contact),
            "friction_margin": self.pyramid.margin,
        }

    def reset(self) -> None:
        """Forget the episode: back to the approach phase, cold solver, zero integrals."""
        self.phase = "approach"
        self._normal: Vec3 | None = None
        self._first_direction: Vec3 | None = None
        self._last_sample_t: float | None = None
        self._stable_since: float | None = None
        self._starting = False
        self._invalid_since: float | None = None
        self._limits_seen: FingerLimits | None = None
        self._limits_safe: FingerLimits | None = None
        self.fallback_count = 0
        self.solver_failures = 0
        self.last_solution = None
        self.solver.reset()
        self.contact.reset()

    # -- helpers -------------------------------------------------------------------------
    def _safe_limits(self, limits: FingerLimits) -> FingerLimits:
        """Limits with non-finite, negative or absurd torque limits replaced by 0, as float64
        arrays of the finger's joints (a malformed torque limit allows no torque; malformed
        position or velocity limits bound nothing).

        Cached per limits object: pass the same :class:`FingerLimits` at every tick.
        """
        # identity of the object kept alive here (an id() alone can be reused by a new object)
        if self._limits_seen is limits and self._limits_safe is not None:
            return self._limits_safe
        nv = self._nv

        def joints(a: object, default: float) -> FloatArray:
            # float64 (nv,) arrays throughout: the compiled blocks read them
            try:
                arr = np.array(a, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                arr = np.zeros(0)
            return arr if arr.shape == (nv,) else np.full(nv, default)

        tau_max = joints(limits.tau_max, 0.0)  # a malformed torque limit allows no torque
        ok = np.isfinite(tau_max) & (tau_max >= 0.0) & (tau_max <= _MAX_TORQUE_LIMIT)
        safe = FingerLimits(
            np.where(ok, tau_max, 0.0), joints(limits.q_min, -math.inf),
            joints(limits.q_max, math.inf), joints(limits.v_max, math.inf),
        )  # fmt: skip
        self._limits_seen, self._limits_safe = limits, safe
        return safe

    def _kinematics_ok(self, kin: FingerKinematics, nv: int) -> bool:
        """Shapes, and the entries this tick reads before the QP is assembled.

        In the direction phase the chain checks the type, dtype and shape of every array the
        compiled blocks read (:meth:`~qpfinger.control.qp.Chain.update`) and the assembled QP
        is checked as a whole after :meth:`~qpfinger.control.qp.Formulation.assemble` (one
        reduction over every number the solver sees), so only what is read before it is
        checked here: q, v and p_c (the pivot anchor keeps p_c across ticks). The approach
        phase reads M, g, q, v and J_c.
        """
        try:
            if self.phase == "direction":
                q, v, p = kin.q, kin.v, kin.p_point
                # sums of squares: NaN and Inf propagate, and they bound every |entry|
                return bool(q.dot(q) + v.dot(v) + p.dot(p) <= _MAX_KINEMATICS * _MAX_KINEMATICS)
            if kin.M.shape != (nv, nv) or kin.J_v.shape != (3, nv) or kin.J_w.shape != (3, nv):
                return False
            return _all_sane(kin.M, kin.g, kin.q, kin.v, kin.J_v, kin.p_point)
        except (AttributeError, TypeError, ValueError):
            return False

    def _fallback(
        self, kin: FingerKinematics, limits: FingerLimits, reason: str, info: dict[str, Any]
    ) -> FloatArray:
        """Gravity compensation plus a push of ``normal_push`` [N] along the contact normal."""
        self.fallback_count += 1
        info["fallback"] = reason
        g = np.asarray(kin.g, dtype=float)
        tau = g.copy() if g.shape == (self._nv,) and np.isfinite(g).all() else None
        if tau is None:
            info["fallback_torque"] = "zero"
            return np.zeros(self._nv)
        n = self._normal
        try:
            if n is not None and self.normal_push > 0.0 and np.isfinite(kin.J_v).all():
                tau = tau + kin.J_v.T @ (self.normal_push * np.asarray(n))
                info["fallback_torque"] = "gravity+push"
            else:
                info["fallback_torque"] = "gravity"
        except (AttributeError, TypeError, ValueError):
            info["fallback_torque"] = "gravity"
        # keep the push inside the limits without scaling away gravity compensation
        return np.clip(tau, -limits.tau_max, limits.tau_max)

    # -- the tick ------------------------------------------------------------------------
    def compute(self, obs: Observation) -> Command:
        """Torques of ``obs.finger`` for this tick (always finite and within the limits)."""
        info: dict[str, Any] = {"controller": self.name}
        limits = self._safe_limits(obs.limits)
        kin = obs.kinematics
        try:
            if not self._kinematics_ok(kin, self._nv):
                tau = self._fallback(kin, limits, "non-finite kinematics", info)
            else:
                tau = self._tick(obs, kin, limits, info)
        except Exception as exc:  # a controller must always command something safe
            info["error"] = f"{type(exc).__name__}: {exc}"
            tau = self._fallback(kin, limits, "internal error", info)
        tau_safe, modified = safe_torque(tau, limits)
        info["phase"] = "fallback" if "fallback" in info else self.phase
        info["clipped"] = modified
        info["fallback_count"] = self.fallback_count
        info["solver_failures"] = self.solver_failures
        return Command(tau_safe, info)

    def _contact_state(self, obs: Observation) -> tuple[Vec3 | None, Vec3 | None]:
        """(unit normal, unit measured direction) of a valid finite contact, else (None, None)."""
        c = obs.contact
        if c is None or not c.valid:
            return None, None
        n = _unit_of(c.normal_W)
        if n is None:
            return None, None
        return n, _unit_of(c.force_W)

    def _measured_normal_force(self, obs: Observation, n: Vec3) -> tuple[float | None, float]:
        """(the measured normal force [N] of an estimate in newtons, else None; the edge
        share of the estimate [-], NaN when it is not a float). Whether the reading is
        trusted is the normal-force task's rule (its :meth:`advance`), not the controller's."""
        c = obs.contact
        if c is None or not c.valid or not c.in_newtons:
            return None, 0.0
        try:
            f0, f1, f2 = (float(x) for x in c.force_W)
        except (TypeError, ValueError):
            return None, 0.0
        value = f0 * n[0] + f1 * n[1] + f2 * n[2]
        if not (math.isfinite(value) and abs(value) <= _MAX_FORCE_TARGET):
            return None, 0.0
        share = getattr(c, "edge_share", 0.0)
        return value, share if isinstance(share, float) else math.nan

    def _tick(
        self, obs: Observation, kin: FingerKinematics, limits: FingerLimits, info: dict[str, Any]
    ) -> FloatArray:
        normal, measured = self._contact_state(obs)
        stable = obs.stability.y == 1
        if self.phase == "approach":
            if stable and normal is not None and self._settled(obs.t, kin, normal, info):
                self._enter_direction_phase(kin, limits, normal, measured)
                info["phase_change"] = "direction"
            else:
                return self._approach(obs, kin, limits, info)
        if normal is None:
            t = float(obs.t)
            if self._invalid_since is None or not math.isfinite(self._invalid_since):
                self._invalid_since = t
            # lost once invalid for lost_time on the controller's clock (to its nanosecond)
            if t - self._invalid_since > self.lost_time - _CLOCK_RESOLUTION:
                self.phase = "approach"
                self._stable_since = None
                info["phase_change"] = "approach"
                return self._approach(obs, kin, limits, info)
        else:
            self._invalid_since = None
            self._normal = normal
        info["stable"] = bool(stable)
        return self._direction(obs, kin, limits, measured, info)

    def _settled(self, t: float, kin: FingerKinematics, normal: Vec3, info: dict[str, Any]) -> bool:
        """True when the contact point has stopped sliding (joint encoders), or the contact
        was first classified stable at least ``settle_timeout`` ago.

        The classifier sees the taxels through a window and a latency: right after an impact
        it may call a contact stable while the fingertip still slides at a few mm/s. The
        tangential velocity of the material point at the estimated contact, ``J_c v`` less
        its normal part, tells it from the joint encoders at no cost.
        """
        if self.settle_speed <= 0.0:
            return True
        if self._stable_since is None or not math.isfinite(self._stable_since):
            self._stable_since = float(t)
        # plain floats (no compiled call from Python for three numbers): v_c - (v_c . n) n
        a0, a1, a2 = kin.J_v.dot(kin.v).tolist()
        n0, n1, n2 = normal
        d = a0 * n0 + a1 * n1 + a2 * n2
        t0, t1, t2 = -d * n0 + a0, -d * n1 + a1, -d * n2 + a2
        speed = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        if speed <= self.settle_speed or float(t) - self._stable_since >= self.settle_timeout:
            return True
        info["settling"] = speed
        return False

    def _approach(
        self, obs: Observation, kin: FingerKinematics, limits: FingerLimits, info: dict[str, Any]
    ) -> FloatArray:
        q_target = np.asarray(obs.q_target, dtype=float)
        if q_target.shape != kin.q.shape or not np.isfinite(q_target).all():
            return self._fallback(kin, limits, "non-finite approach target", info)
        error = q_target - kin.q
        acc = self.kp_approach * error - self.kd_approach * kin.v
        tau = kin.M @ acc + kin.g
        contact = obs.contact
        if contact is None or not contact.valid:  # free motion: the floor overcomes friction
            e0 = self.floor_error_limit
            tau = tau + self.stiffness_floor * np.clip(error, -e0, e0) - self.damping_floor * kin.v
        bias = obs.torque_bias
        if bias is not None:
            b = np.asarray(bias, dtype=float)
            if b.shape == tau.shape and b.dot(b) < 1.0:  # finite, and a bias, not garbage
                tau = tau - b
        return tau

    def _enter_direction_phase(
        self, kin: FingerKinematics, limits: FingerLimits, normal: Vec3, measured: Vec3 | None
    ) -> None:
        self.phase = "direction"
        self._normal = normal
        self._invalid_since = None
        if self._first_direction is None:
            self._first_direction = measured if measured is not None else normal
        self._starting = True  # the contact starts once the chain has this tick's kinematics
        self.solver.reset()

    def _desired(self, obs: Observation, info: dict[str, Any]) -> Vec3:
        d = obs.desired_direction_W
        u = _unit_of(d) if d is not None else None
        if u is None:
            if d is not None:
                info["target_invalid"] = True
            assert self._first_direction is not None
            return self._first_direction
        return u

    def _direction(
        self,
        obs: Observation,
        kin: FingerKinematics,
        limits: FingerLimits,
        measured: Vec3 | None,
        info: dict[str, Any],
    ) -> FloatArray:
        n = self._normal
        assert n is not None
        mu = float(obs.friction_estimate)
        f_n = float(obs.normal_force_target)
        if not (0.0 <= mu <= _MAX_FRICTION and 0.0 <= f_n <= _MAX_FORCE_TARGET):  # NaN fails
            return self._fallback(kin, limits, "invalid friction estimate or force target", info)
        try:
            self.chain.update(kin, limits, obs.torque_bias)
        except InputError:
            return self._fallback(kin, limits, "kinematics of the wrong shape or type", info)
        if self._starting:
            self.contact.start()
            self._starting = False
        desired = self._desired(obs, info)
        # the direction and normal-force integrals advance on new tactile samples only
        dt = 0.0
        tactile = obs.tactile
        if tactile is not None:
            stamp = float(tactile.timestamp)
            last = self._last_sample_t
            if math.isfinite(stamp) and (last is None or stamp > last):
                if last is not None:
                    dt = min(stamp - last, _MAX_SAMPLE_DT)
                self._last_sample_t = stamp
        # target, tangent basis, rotation error and the direction PI: one compiled call
        f_meas, share = self._measured_normal_force(obs, n) if measured is not None else (None, 0.0)
        step = self.contact.update(n, measured, desired, mu, f_n, dt, float(obs.t), f_meas, share)
        info["target_clamped"] = step.target_clamped
        if measured is not None:
            info["theta"] = step.theta
            info["theta_desired"] = step.theta_desired
        if step.report:  # what the stateful blocks report (ratio_clamped, anchor_reset, ...)
            info.update(step.report)

        t0 = time.perf_counter()
        problem = self.formulation.assemble()
        if not self.formulation.finite_and_bounded(_MAX_PROBLEM_ENTRY):
            # garbage kinematics (NaN, Inf, absurd magnitudes) reached the QP's arrays
            return self._fallback(kin, limits, "non-finite kinematics", info)
        try:
            if self.inject_solver_failure:
                # fault injection: the same path as a real failure (which also leaves the
                # backend to start cold at the next solve)
                self.solver.reset()
                raise NoSolutionFound(
                    self.solver.name, "injected", problem=self.formulation.snapshot()
                )
            solution = self.solver.solve(problem)
        except (NoSolutionFound, SolverError) as exc:
            self.last_solution = None
            self.solver_failures += 1
            status = exc.status if isinstance(exc, NoSolutionFound) else "error"
            info["solver_status"] = status
            info["solver_failure"] = True
            return self._fallback(kin, limits, f"{self.solver.name}: {status}", info)
        info["qp_time_us"] = (time.perf_counter() - t0) * 1e6
        info["solver_iterations"] = solution.iterations
        self.last_solution = solution
        x = solution.x
        l0, l1, l2 = x[self._force_slice].tolist()
        info["normal_force_qp"] = l0 * n[0] + l1 * n[1] + l2 * n[2]
        return x[self._tau_slice]
