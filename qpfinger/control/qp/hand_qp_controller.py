"""The whole-hand grasp controller: ONE QP per tick over every controlled finger.

The QP is a grasp recipe's (``formulations/qp_grasp.toml``)
:class:`~qpfinger.control.qp.Formulation` with one chain and one
:class:`~qpfinger.control.qp.FingertipContact` per finger and the held
:class:`~qpfinger.control.qp.GraspObject`: x = [qdd (4 per finger) | f_k (3 per contact) |
tau (4 per finger) | a_o (6)]. Each tick (:meth:`HandQPController.compute`):

1. every finger's chain gets its dynamics at its estimated contact (the perception chain's
   :class:`~qpfinger.types.FingerKinematics`), the object its pose and twist
   (:class:`~qpfinger.types.ObjectState`) and its estimated mass and inertia
   (:meth:`HandQPController.set_object`);
2. every contact's data (one compiled call each,
   :meth:`~qpfinger.control.qp.FingertipContact.update`): the contact normal estimated from
   its fingertip's tactile frame (the last valid one while a frame is missing; the pre-grasp's
   at the start), its desired direction clamped into its friction cone (reported as
   ``target_clamped``), the direction PI closed on its MEASURED direction, its normal-force
   target (the grasp's internal-force magnitude);
3. the QP is assembled, checked finite and solved (warm-started); on failure every finger
   gets gravity compensation plus a push of ``fallback.normal_push`` along its contact normal
   (``info["fallback"]``), and the torques always pass through
   :func:`~qpfinger.control.controller.safe_torque`.

A target the object's weight does not let every contact keep is not an error either: the
QP's tasks are soft, the object's equation and the pyramids hard, so the forces it returns are
the closest feasible ones in the tasks' weighted sense (``info["force_qp:<finger>"]``): the
grasp's runner reports such a target as not balanceable and measures the contact against
the QP's force direction instead (:mod:`qpfinger.experiments.grasp_metrics`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np

from qpfinger.control.controller import safe_torque
from qpfinger.control.qp.contact import FingertipContact
from qpfinger.control.qp.formulation import Formulation
from qpfinger.control.qp.grasp_object import GraspObject
from qpfinger.control.qp.qp_controller import _unit_of
from qpfinger.control.qp.recipe import QPRecipe, validate_recipe
from qpfinger.control.qp.solvers import QPSolver
from qpfinger.exceptions import ConfigError, InputError, NoSolutionFound, SolverError
from qpfinger.geometry import Vec3
from qpfinger.types import FloatArray, ObjectState, Observation

OBJECT = "object"
"""Name of the held object in the formulation (its variable is ``accel:object``)."""
_MAX_SAMPLE_DT = 0.1
_MAX_PROBLEM_ENTRY = 1.0e12


class HandQPController:
    """One grasp QP per tick for the torques of several fingers (see the module docstring).

    Args:
        recipe: a validated grasp recipe (``controller = "qp_grasp"``; see
            :meth:`from_recipe` for a raw dict).
        fingers: the controlled fingers, one contact each (1 to 4, each once).

    Attributes:
        formulation, solver: the QP and its backend; object: the held object's block owner.
        fallback_count, solver_failures: since the last :meth:`reset`.
    """

    def __init__(self, recipe: QPRecipe, fingers: Sequence[str]) -> None:
        names = list(fingers)
        if not names or len(set(names)) != len(names):
            raise ConfigError(f"a grasp needs distinct fingers, got {names}")
        self.recipe = recipe
        self.name = recipe.name
        self.fingers = tuple(names)
        self.formulation: Formulation = recipe.build(
            chains=[(f, 4) for f in names], objects=[(OBJECT, names)]
        )
        self.object: GraspObject = self.formulation.object(OBJECT)
        self.contacts = {f: cast("FingertipContact", self.formulation.contact(f)) for f in names}
        self.solver: QPSolver = self.formulation.make_solver(recipe.backend, recipe.solver_options)
        V = self.formulation.variables
        self._tau = {f: V.slice(f"tau:{f}") for f in names}
        self._force = {f: V.slice(f"force:{f}") for f in names}
        self.normal_push = float(recipe.fallback["normal_push"])
        self.fallback_count = 0
        self.solver_failures = 0
        self.reset()

    @classmethod
    def from_recipe(cls, recipe: Mapping[str, Any], fingers: Sequence[str]) -> HandQPController:
        """Build from a grasp recipe dict (``tomllib`` output of ``formulations/qp_grasp.toml``)."""
        return cls(validate_recipe(recipe, family="qp_grasp"), fingers)

    def describe(self) -> dict[str, Any]:
        """Recipe name, solver, fingers and every block's parameters."""
        return {
            "name": self.name,
            "controller": "qp_grasp",
            "solver": self.recipe.backend,
            "fingers": list(self.fingers),
            "friction_margin": self.contacts[self.fingers[0]].pyramid.margin,
            **self.formulation.describe(),
        }

    def set_object(self, mass: float, inertia: FloatArray | None = None) -> None:
        """The object's ESTIMATED mass [kg] and inertia about its centre in its frame
        [kg m^2] (a scenario field, like the friction estimate)."""
        self.object.set_inertia(mass, inertia)

    def reset(self, normals: Mapping[str, FloatArray] | None = None) -> None:
        """Forget the episode; ``normals``: each contact's inward normal (into the object) at
        the pre-grasp, used until its fingertip's first valid estimate."""
        self._started = False
        self._normals: dict[str, Vec3 | None] = dict.fromkeys(self.fingers)
        if normals is not None:
            for f, n in normals.items():
                if f in self._normals:
                    self._normals[f] = _unit_of(n)
        self._last_sample: dict[str, float | None] = dict.fromkeys(self.fingers)
        self.fallback_count = 0
        self.solver_failures = 0
        self.solver.reset()
        for c in self.contacts.values():
            c.reset()

    def _fallback(
        self, obs: Mapping[str, Observation], reason: str, info: dict[str, Any]
    ) -> dict[str, FloatArray]:
        self.fallback_count += 1
        info["fallback"] = reason
        out = {}
        for f in self.fingers:
            if f not in obs:
                out[f] = np.zeros(4)
                continue
            kin = obs[f].kinematics
            tau = np.asarray(kin.g, dtype=float).copy()
            n = self._normals[f]
            if n is not None and np.isfinite(kin.J_v).all():
                tau = tau + kin.J_v.T @ (self.normal_push * np.asarray(n))
            out[f] = tau
        return out

    def compute(
        self, observations: Mapping[str, Observation], obj: ObjectState
    ) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        """Torques of every controlled finger for this tick (finite and within each finger's
        limits; zero for a finger without an observation), and the tick's info
        (``fallback``, ``qp_time_us``, per contact ``theta:<finger>``,
        ``target_clamped:<finger>``, ``normal_force_qp:<finger>`` and ``force_qp:<finger>``:
        the force the QP plans, the closest to the contact's targets that the object's balance
        allows)."""
        info: dict[str, Any] = {"controller": self.name, "phase": "grasp"}
        try:
            taus = self._tick(observations, obj, info)
        except Exception as exc:  # a controller must always command something safe
            info["error"] = f"{type(exc).__name__}: {exc}"
            try:
                taus = self._fallback(observations, "internal error", info)
            except Exception:
                taus = {f: np.zeros(4) for f in self.fingers}
        out = {}
        clipped = False
        for f in self.fingers:
            o = observations.get(f)
            if o is None:  # no observation, no limits known: no torque
                out[f] = np.zeros(4)
                clipped = True
                continue
            tau, modified = safe_torque(taus.get(f, np.zeros(4)), o.limits)
            out[f] = tau
            clipped = clipped or modified
        if "fallback" in info:
            info["phase"] = "fallback"
        info["clipped"] = clipped
        info["fallback_count"] = self.fallback_count
        info["solver_failures"] = self.solver_failures
        return out, info

    def _tick(
        self, observations: Mapping[str, Observation], obj: ObjectState, info: dict[str, Any]
    ) -> dict[str, FloatArray]:
        missing = [f for f in self.fingers if f not in observations]
        if missing:
            raise InputError(f"no observation of finger(s) {missing}")
        try:
            for f in self.fingers:
                o = observations[f]
                self.formulation.chain(f).update(o.kinematics, o.limits, o.torque_bias)
            self.object.update(obj.position, obj.rotation, obj.velocity, obj.angular_velocity)
        except InputError as exc:
            return self._fallback(observations, f"bad input: {exc}", info)
        if not self._started:
            self.object.start()
            for c in self.contacts.values():
                c.start()
            self._started = True
        for f in self.fingers:
            self._update_contact(f, observations[f], info)
        t0 = time.perf_counter()
        problem = self.formulation.assemble()
        if not self.formulation.finite_and_bounded(_MAX_PROBLEM_ENTRY):
            return self._fallback(observations, "non-finite kinematics", info)
        try:
            solution = self.solver.solve(problem)
        except (NoSolutionFound, SolverError) as exc:
            self.solver_failures += 1
            info["solver_failure"] = True
            status = exc.status if isinstance(exc, NoSolutionFound) else "error"
            return self._fallback(observations, f"{self.solver.name}: {status}", info)
        info["qp_time_us"] = (time.perf_counter() - t0) * 1e6
        x = solution.x
        out = {}
        for f in self.fingers:
            c = self.contacts[f]
            f_k = x[self._force[f]]
            info[f"normal_force_qp:{f}"] = float(c.normal @ f_k)
            info[f"force_qp:{f}"] = f_k.copy()
            out[f] = x[self._tau[f]]
        return out

    def _update_contact(self, finger: str, obs: Observation, info: dict[str, Any]) -> None:
        c = self.contacts[finger]
        est = obs.contact
        measured: Vec3 | None = None
        if est is not None and est.valid:
            n = _unit_of(est.normal_W)
            if n is not None:
                self._normals[finger] = n
                measured = _unit_of(est.force_W)
        normal = self._normals[finger]
        if normal is None:
            raise InputError(f"finger {finger}: no contact normal yet (reset with the pre-grasp's)")
        desired = _unit_of(obs.desired_direction_W) if obs.desired_direction_W is not None else None
        if desired is None:
            desired = normal
        mu = float(obs.friction_estimate)
        f_n = float(obs.normal_force_target)
        if not (0.0 <= mu <= 10.0 and 0.0 <= f_n <= 1e3):
            raise InputError(f"finger {finger}: invalid friction estimate or force target")
        dt = 0.0
        frame = obs.tactile
        if frame is not None:
            stamp = float(frame.timestamp)
            last = self._last_sample[finger]
            if math.isfinite(stamp) and (last is None or stamp > last):
                if last is not None:
                    dt = min(stamp - last, _MAX_SAMPLE_DT)
                self._last_sample[finger] = stamp
        f_meas = None
        if measured is not None and est is not None and est.in_newtons:
            value = float(np.asarray(est.force_W, dtype=float) @ np.asarray(normal))
            f_meas = value if math.isfinite(value) and abs(value) <= 1e3 else None
        step = c.update(normal, measured, desired, mu, f_n, dt, float(obs.t), f_meas)
        info[f"target_clamped:{finger}"] = step.target_clamped
        if measured is not None:
            info[f"theta:{finger}"] = step.theta
