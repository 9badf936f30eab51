"""TSID as a peer: the same finger problem in TSID's acceleration-force formulation.

TSID (stack-of-tasks, PyPI ``tsid``) is a bench-only dependency (the ``bench`` extra): it is
imported lazily, and a missing install raises :class:`MissingDependencyError`.

The peer is built on the SAME URDF and finger: the controller's pinocchio model
(:class:`~qpfinger.hand.HandModel`, armature included) reduced to the finger's 4 joints (the
fingers are independent chains on a fixed palm, so M, h and the Jacobians of the finger are
the same as in the 16-joint model), with one operational frame per contact point on the
fingertip pad, wrapped in ``tsid.RobotWrapper(model, FIXED_BASE_SYSTEM)``. The comparison is
of ONE finger with ONE contact on both sides (TSID's side is one ``ContactPoint`` on the
finger's reduced model): our formulation is built with the one chain and contact ``"finger"``
(:func:`our_formulation`), which the functions here name; several fingers are compared as
several such problems. The formulation is
``InverseDynamicsFormulationAccForce`` with a ``ContactPoint`` (world-aligned, friction
coefficient, min/max normal force, contact normal, a force reference),
``TaskActuationBounds``, a ``TaskJointPosture`` with zero gains as the acceleration
regularisation and, where ours has them, a ``TaskSE3Equality`` on the angular part of the tip
frame for the rotation task and the contact's own motion task for the pivot. It is solved
with ``SolverHQuadProgFast`` (eiquadprog; the PyPI build of TSID has no ProxQP binding).

Conventions mapped between the two (ours -> TSID): the force on the object ``lam`` -> the
force on the finger ``f = -lam``; the outward fingertip normal ``n`` -> TSID's contact normal
``-n`` (the normal along which the object pushes the finger), so that ``n^T lam = n_T^T f``;
dynamics ``M qdd + h = tau - J_c^T lam`` is TSID's ``M dv + h = tau + J_c^T f``. TSID
eliminates tau (fixed base): x_T = [dv, f] (7 variables) against our x = [qdd, lam, tau]
(11); the optimum is the same QP when the costs are.

Configurations (:data:`CONFIGURATIONS`):

* ``reduced``: dynamics + contact (friction pyramid, normal-force bounds) + torque bounds + a
  force reference along the normal + regularisation. Ours: NormalForceTask and
  ForceDirectionTask (s* = 0) with TSID's force-reference weight, which together are exactly
  ``w ||lam - f* n||^2``; TSID's contact motion task gets weight 0.
* ``reduced_motion``: ``reduced`` plus our pivot task as TSID's contact motion task (priority
  1, same weight and gains, reference = the anchor with the frame's current orientation)
  and our rotation task as an angular ``TaskSE3Equality`` on the tip frame (reference = the
  current orientation turned by theta about r, so that TSID's log3 error is exactly
  theta r); the force reference is TILTED along the desired direction (often outside the
  cone, so that the friction pyramid is active), on our side a 3-row task
  ``lam - lam_ref`` (:func:`force_reference_task`) written against our Task base.
* ``full``: our ``qp_direction`` recipe as it runs against the closest TSID formulation: TSID's
  own friction pyramid with the same mu, the force reference along the (clamped) target
  direction, the contact as TSID's default hard motion constraint (priority 0), the rotation
  task, the acceleration regularisation, torque bounds. Here the two differ (see
  :data:`DIFFERENCES`) and the torque difference is a measure of how much.

Where the reduced configurations coincide term by term: TSID's pyramid ``|t_i^T f| <= mu_T
n^T f`` (i = 1, 2, tangents from ``n x e_x``) is OUR inner pyramid when our tangent basis is
turned 45 deg to TSID's tangents and ``mu_T = mu cos(pi/4)``, with margin 0; TSID's cost is
``1/2 sum_k w_k ||A_k x - b_k||^2 + 1e-8/2 ||x||^2`` (eiquadprog-fast's Hessian
regularisation) against our ``sum_k w_k ||A_k x - b_k||^2``, so our regularisation gets
``+1e-8`` on qdd and lam; TSID's Python API cannot add a torque regularisation
(``addActuationTask`` takes only ``TaskActuationBounds``), so ours has none in these
configurations.
"""

from __future__ import annotations

import functools
import gc
import math
import time
import warnings
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from qpfinger.control.qp.rotation_task import orientation_error
from qpfinger.exceptions import NoSolutionFound, QPFingerError, SolverError

CONFIGURATIONS = ("reduced", "reduced_motion", "full")
"""Configurations of the comparison (see the module docstring)."""

TSID_HESSIAN_REGULARIZATION = 1e-8
"""eiquadprog-fast's diagonal Hessian regularisation (TSID's DEFAULT_HESSIAN_REGULARIZATION)."""

DIFFERENCES: dict[str, str] = {
    "friction_pyramid": (
        "TSID: 4 facets |t_i^T f| <= mu n^T f on tangents fixed by n x e_x, i.e. the OUTER "
        "pyramid of the mu cone (its corners reach mu*sqrt(2)); ours: the INNER pyramid of "
        "mu - margin (apothem (mu - margin) cos(pi/4)), turned so that a vertex points along "
        "the target's tangential direction."
    ),
    "force_task": (
        "TSID: a force reference w ||f - f_ref||^2 (magnitude and direction together); ours: "
        "normal force n^T lam -> f* plus a homogeneous direction task T^T lam = s* n^T lam, "
        "closed on the measured tactile direction, plus a small ||lam||^2."
    ),
    "contact_motion": (
        "TSID's rigid contact puts its motion task J a + dJ v = -Kp e - Kd de at priority 0 "
        "(a hard equality: the contact point cannot accelerate); ours is a weighted pivot "
        "task that the rotation task can trade against."
    ),
    "weighting": (
        "TSID: 1/2 sum w ||A x - b||^2 over [dv, f] plus 1e-8 on the Hessian diagonal, no "
        "torque regularisation reachable from Python; ours: sum w ||A x - b||^2 over "
        "[qdd, lam, tau] with w_tau ||tau||^2."
    ),
    "joint_limits": (
        "ours: position/velocity limits as acceleration bounds over a horizon; TSID's "
        "TaskJointPosVelAccBounds is a different (viability) formulation and is not used."
    ),
}


class MissingDependencyError(QPFingerError, ImportError):
    """An optional package that a bench or dev feature needs is not installed.

    Args:
        package: the PyPI name of the package.
        what: the feature that needs it.
        extra: the qpfinger extra that installs it (None: no extra does, see ``how``).
        how: how to install it when no extra does.
    """

    def __init__(self, package: str, what: str, extra: str | None, how: str = "") -> None:
        self.package = package
        install = f"pip install 'qpfinger[{extra}]' (or pip install {package})" if extra else how
        super().__init__(
            f"{what} needs the optional package {package!r}, which is not installed; "
            f"install it with: {install}"
        )


TSID_INSTALL = (
    "a build of tsid against the installed pinocchio, or the wheels of tsid 1.7.1 with "
    "pin 3.4.0: see 'TSID' in benchmarks/README.md (no qpfinger extra installs TSID: no "
    "set of its wheels installs beside pin 4)"
)


class IncompatibleDependencyError(QPFingerError, ImportError):
    """An optional package is installed but does not work with the installed pinocchio."""


_PROBE = """
import sys, warnings
warnings.simplefilter("ignore")
import numpy as np, pinocchio as pin, tsid
if not hasattr(tsid, "RobotWrapper"):  # the 1.7.1 wheel: see _tsid_module
    from tsid import tsid_pywrap as tsid
m = pin.buildModelFromUrdf(sys.argv[1])
r = tsid.RobotWrapper(m, tsid.FIXED_BASE_SYSTEM, False)
d = r.data()
r.computeAllTerms(d, pin.neutral(m), np.zeros(m.nv))
print(r.nv, float(r.mass(d)[0, 0]))
"""


@functools.lru_cache(maxsize=1)
def _probe_tsid() -> str:
    """ "" when TSID works with this pinocchio, else why not (run in a child process).

    TSID's Python module is compiled against one pinocchio release; with another one its
    objects do not have the same layout and the first ``RobotWrapper`` corrupts the heap and
    aborts the interpreter (seen with the PyPI tsid 1.10.0 wheel and pin 4.1.0). The probe
    builds one in a child process so that this never takes the caller down.
    """
    import subprocess
    import sys

    from qpfinger.hand import HandDescription

    urdf = str(HandDescription.load().urdf_path)
    try:
        run = subprocess.run([sys.executable, "-c", _PROBE, urdf], capture_output=True,
                             text=True, timeout=120, check=False)  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"the probe could not run: {exc}"
    if run.returncode == 0:
        return ""
    tail = (run.stderr.strip().splitlines() or [f"exit code {run.returncode}"])[-1]
    return f"exit code {run.returncode}: {tail}"


def _tsid_module() -> ModuleType:
    """``import tsid``, and for the PyPI tsid 1.7.1 wheel (the one whose wheels install with a
    pinocchio they were built against, see benchmarks/README.md) its compiled module: that
    wheel ships its ``__init__.py`` one folder too deep (``tsid/tsid/__init__.py``), so
    ``tsid`` is an empty namespace package beside ``tsid/tsid_pywrap``, which holds the API.

    Raises:
        ImportError: TSID is not installed.
    """
    import tsid

    if hasattr(tsid, "RobotWrapper"):
        return tsid
    from tsid import tsid_pywrap

    return tsid_pywrap


def import_tsid(check: bool = True) -> ModuleType:
    """The ``tsid`` module.

    Args:
        check: also make sure (once per process, in a child process) that TSID's compiled
            module works with the installed pinocchio.

    Raises:
        MissingDependencyError: TSID is not installed (it is in the ``bench`` extra).
        IncompatibleDependencyError: TSID is installed but built against another pinocchio.
    """
    try:
        with warnings.catch_warnings():
            # tsid and pinocchio both register converters for a few shared types
            warnings.simplefilter("ignore", RuntimeWarning)
            tsid = _tsid_module()
    except ImportError as exc:
        raise MissingDependencyError("tsid", "the TSID comparison", None, TSID_INSTALL) from exc
    if check:
        why = _probe_tsid()
        if why:
            import pinocchio as pin

            raise IncompatibleDependencyError(
                f"the installed tsid does not work with pinocchio {pin.__version__} ({why}); "
                "TSID's compiled module must be built against the installed pinocchio "
                "(see benchmarks/README.md)"
            )
    return tsid


def tsid_available() -> bool:
    """True when ``tsid`` is installed and works with the installed pinocchio."""
    try:
        import_tsid()
    except (MissingDependencyError, IncompatibleDependencyError):
        return False
    return True


# -- the shared parameters -------------------------------------------------------------------------
@dataclass(frozen=True)
class PeerParameters:
    """Weights and gains shared by both formulations (:meth:`from_recipe`: a recipe's).

    Attributes:
        pivot_weight: [cost]/[m/s^2]^2; pivot_kp [1/s^2]; pivot_kd [1/s].
        rotation_weight: [cost]/[rad/s^2]^2; k_theta [1/s^2]; k_omega [1/s].
        force_weight: weight of the force reference (normal and tangential) [cost]/[N]^2.
        qdd_weight: acceleration regularisation [cost]/[rad/s^2]^2.
        min_fraction, max_fraction, min_force: normal-force bounds (our NormalForceBounds).
    """

    pivot_weight: float = 1.0e5
    pivot_kp: float = 400.0
    pivot_kd: float = 40.0
    rotation_weight: float = 1.0
    k_theta: float = 20.0
    k_omega: float = 9.0
    k_orientation: float = 0.0
    force_weight: float = 1.0e3
    qdd_weight: float = 1.0e-3
    min_fraction: float = 0.5
    max_fraction: float = 2.0
    min_force: float = 0.05

    @classmethod
    def from_recipe(cls, name: str = "qp_direction.toml") -> PeerParameters:
        """The weights and gains of a recipe (missing blocks keep the defaults)."""
        from qpfinger.control.qp import load_recipe, validate_recipe

        r = validate_recipe(load_recipe(name))
        kw: dict[str, float] = {}
        if "pivot" in r.tasks:
            t = r.tasks["pivot"]
            kw.update(pivot_weight=t["weight"], pivot_kp=t["kp"], pivot_kd=t["kd"])
        if "rotation" in r.tasks:
            t = r.tasks["rotation"]
            kw.update(rotation_weight=t["weight"], k_theta=t["k_theta"], k_omega=t["k_omega"],
                      k_orientation=t.get("k_orientation", 0.0))  # fmt: skip
        if "normal_force" in r.tasks:
            kw["force_weight"] = r.tasks["normal_force"]["weight"]
        if "regularization" in r.tasks:
            kw["qdd_weight"] = r.tasks["regularization"]["qdd"]
        if "normal_force_bounds" in r.constraints:
            c = r.constraints["normal_force_bounds"]
            kw.update(min_fraction=c["min_fraction"], max_fraction=c["max_fraction"],
                      min_force=c["min_force"])  # fmt: skip
        return cls(**kw)

    def normal_bounds(self, f_n: float) -> tuple[float, float]:
        """(f_min, f_max) [N] for the target f_n [N] (our NormalForceBounds' formula)."""
        from qpfinger.control.qp.normal_force_task import force_bounds

        f = float(f_n)
        return force_bounds(f, f, self.min_fraction, self.max_fraction, self.min_force)


def tsid_tangents(n_tsid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TSID's ContactPoint tangents t1 = n x e_x (or n x e_y), t2 = n x t1, normalised."""
    t1 = np.cross(n_tsid, [1.0, 0.0, 0.0])
    if np.linalg.norm(t1) < 1e-5:
        t1 = np.cross(n_tsid, [0.0, 1.0, 0.0])
    t2 = np.cross(n_tsid, t1)
    return t1 / np.linalg.norm(t1), t2 / np.linalg.norm(t2)


# -- our side --------------------------------------------------------------------------------------


def force_reference_task(contact: Any, weight: float) -> Any:
    """A :class:`~qpfinger.control.qp.Task` on a contact's force: residual ``f - reference``
    (3 rows)."""
    from qpfinger.control.qp import Task

    class _ForceReference(Task):
        name = "force_reference"
        scope = "contact"

        def __init__(self) -> None:
            super().__init__(3, weight)
            self.contact = contact
            self.reference = np.zeros(3)

        def variables(self) -> tuple[str, ...]:
            return (contact.force,)

        def initialize(self) -> None:
            self.out[0][:] = np.eye(3)

        def compute(self) -> None:
            self.out[1][:] = self.reference

    return _ForceReference()


def our_formulation(config: str, params: PeerParameters) -> Any:
    """Our :class:`~qpfinger.control.qp.Formulation` of one finger for a configuration
    (``full``: the qp_direction recipe)."""
    from qpfinger.control.qp import (
        Chain,
        DynamicsConstraint,
        FingertipContact,
        ForceDirectionTask,
        Formulation,
        FrictionPyramid,
        NormalForceBounds,
        NormalForceTask,
        PivotTask,
        Regularization,
        RotationTask,
        TorqueBounds,
        load_recipe,
        validate_recipe,
    )

    if config == "full":
        return validate_recipe(load_recipe("qp_direction.toml")).build()
    if config not in CONFIGURATIONS:
        from qpfinger.exceptions import UnknownNameError

        raise UnknownNameError("TSID comparison configuration", config, CONFIGURATIONS)
    chain = Chain("finger", 4)
    contact = FingertipContact("finger", chain)
    variables = Formulation.variables_of([chain], [contact])
    eps = TSID_HESSIAN_REGULARIZATION
    tasks: list[Any] = []
    if config == "reduced_motion":
        tasks += [
            PivotTask(
                contact,
                params.pivot_weight,
                params.pivot_kp,
                params.pivot_kd,
                anchor_reset=math.inf,
            ),
            RotationTask(contact, params.rotation_weight, params.k_theta, params.k_omega),
        ]
    if config == "reduced_motion":  # TSID's force reference, tilted
        tasks.append(force_reference_task(contact, params.force_weight))
    else:  # our own blocks: together exactly w ||f - f* n||^2
        tasks += [
            NormalForceTask(contact, params.force_weight),
            ForceDirectionTask(contact, params.force_weight),
        ]
    tasks.append(Regularization(variables, qdd=params.qdd_weight + eps, lam=eps, tau=0.0))
    constraints = [
        DynamicsConstraint(chain),
        FrictionPyramid(contact, facets=4, margin=0.0),
        NormalForceBounds(contact, params.min_fraction, params.max_fraction, params.min_force),
        TorqueBounds(chain, 1.0),
    ]
    return Formulation([chain], [contact], [*tasks, *constraints])


@dataclass
class PeerState:
    """One finger state and everything both formulations are given (all in {W}).

    Attributes:
        tick: the :class:`~qpfinger.control.qp.synthetic.SyntheticTick` (kinematics at the
            contact point, limits, normal, measured and desired directions, mu, f*).
        data: our contact's data for the configuration
            (:class:`~qpfinger.control.qp.synthetic.ContactData`).
        force_ref: force reference on the OBJECT (ours' convention) [N].
        mu_tsid: friction coefficient given to TSID [-].
    """

    tick: Any
    data: Any
    force_ref: np.ndarray
    mu_tsid: float


def make_state(tick: Any, config: str, formulation: Any, rng: np.random.Generator) -> PeerState:
    """Our contact's data and TSID's inputs from a synthetic tick for ``config`` (the
    formulation's contact and chain are left loaded with this tick)."""
    from qpfinger.control.qp.synthetic import ContactData, apply_tick

    c = apply_tick(formulation, tick, "finger", anchor_offset=0.001, rng=rng)
    n = np.asarray(tick.normal, dtype=float)
    if config == "full":
        target = n + c.tangents @ c.ratio  # f parallel to n + T s*
        force_ref = tick.normal_force * target
        return PeerState(tick, ContactData.capture(c), force_ref, float(tick.friction))
    t1, t2 = tsid_tangents(-n)
    # our facets (o +- t)/sqrt(2) become TSID's +-t1, +-t2
    c.tangents[:, 0] = (t1 - t2) / math.sqrt(2.0)
    c.tangents[:, 1] = (t1 + t2) / math.sqrt(2.0)
    c.ratio[:] = 0.0
    mu_tsid = float(tick.friction) * math.cos(math.pi / 4.0)
    data = ContactData.capture(c)
    if config == "reduced_motion":  # the desired direction, unclamped: often outside the cone
        d = np.asarray(tick.desired, dtype=float)
        return PeerState(tick, data, tick.normal_force * d / float(d @ n), mu_tsid)
    return PeerState(tick, data, tick.normal_force * n, mu_tsid)


# -- TSID's side -----------------------------------------------------------------------------------
class FingerPeerModel:
    """The finger's reduced pinocchio model with contact frames, wrapped for TSID.

    Args:
        hand: the controller's hand model (its pinocchio model, armature included).
        finger: the finger.
        points_E: contact points in {E} [m]; frame ``contact_<i>`` is put at point i.
    """

    def __init__(self, hand: Any, finger: str, points_E: list[np.ndarray]) -> None:
        import pinocchio as pin

        tsid = import_tsid(check=False)
        full = hand.model
        names = hand.description.joint_names
        keep = set(np.asarray(names)[hand.description.finger_slice(finger)].tolist())
        lock = [full.getJointId(nm) for nm in names if nm not in keep]
        model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.tip_frame = hand.description.fingers[finger].tip_frame
        tip_id = model.getFrameId(self.tip_frame)
        tip = model.frames[tip_id]
        self.frame_names = []
        for i, p in enumerate(points_E):
            name = f"contact_{i}"
            placement = tip.placement * pin.SE3(np.eye(3), np.asarray(p, dtype=float))
            model.addFrame(pin.Frame(name, tip.parentJoint, tip_id, placement,
                                     pin.FrameType.OP_FRAME))  # fmt: skip
            self.frame_names.append(name)
        self.model = model
        finger_names = [nm for nm in names if nm in keep]
        self.idx_q = np.array([model.joints[model.getJointId(nm)].idx_q for nm in finger_names])
        self.robot = tsid.RobotWrapper(model, tsid.FIXED_BASE_SYSTEM, False)

    def state(self, q4: np.ndarray, v4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The finger's (q, v) in the reduced model's order."""
        q = np.zeros(self.model.nq)
        v = np.zeros(self.model.nv)
        q[self.idx_q] = q4
        v[self.idx_q] = v4
        return q, v


class TSIDFinger:
    """TSID's formulation of one configuration, on one contact frame.

    Args:
        peer: the wrapped finger model.
        frame: the contact frame's name.
        config: one of :data:`CONFIGURATIONS`.
        params: weights and gains.
        tau_max: (4,) torque limits [N m].
    """

    def __init__(
        self, peer: FingerPeerModel, frame: str, config: str, params: PeerParameters,
        tau_max: np.ndarray,
    ) -> None:  # fmt: skip
        tsid = import_tsid(check=False)
        self._tsid = tsid
        robot = peer.robot
        self.peer = peer
        self.config = config
        self.params = params
        self.formulation = tsid.InverseDynamicsFormulationAccForce("qpfinger_peer", robot, False)
        self.contact = tsid.ContactPoint("contact", robot, frame, np.array([0.0, 0.0, 1.0]),
                                         0.5, 0.1, 1.0)  # fmt: skip
        c = self.contact
        c.useLocalFrame(False)
        c.setKp(params.pivot_kp * np.ones(3))
        c.setKd(params.pivot_kd * np.ones(3))
        c.setRegularizationTaskWeightVector(np.ones(3))
        if config == "reduced":
            self.formulation.addRigidContact(c, params.force_weight, 0.0, True)
        elif config == "reduced_motion":
            self.formulation.addRigidContact(c, params.force_weight, params.pivot_weight, True)
        else:  # TSID's default: the contact's motion task is a hard constraint
            self.formulation.addRigidContact(c, params.force_weight, 1.0, False)
        self.rotation = None
        if config in ("reduced_motion", "full"):
            rot = tsid.TaskSE3Equality("rotation", robot, peer.tip_frame)
            rot.setMask(np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0]))
            rot.setKp(params.k_theta * np.ones(6))
            rot.setKd(params.k_omega * np.ones(6))
            rot.useLocalFrame(False)
            self.formulation.addMotionTask(rot, params.rotation_weight, 1, 0.0)
            self.rotation = rot
        post = tsid.TaskJointPosture("qdd_regularization", robot)
        post.setKp(np.zeros(robot.na))
        post.setKd(np.zeros(robot.na))
        self._posture_ref = tsid.TrajectorySample(robot.nq, robot.na)
        post.setReference(self._posture_ref)
        self.formulation.addMotionTask(post, params.qdd_weight, 1, 0.0)
        self.posture = post
        bounds = tsid.TaskActuationBounds("torque_bounds", robot)
        bounds.setBounds(-np.asarray(tau_max, dtype=float), np.asarray(tau_max, dtype=float))
        self.formulation.addActuationTask(bounds, 1.0, 0, 0.0)
        self.bounds = bounds
        self.solver = tsid.SolverHQuadProgFast("qpfinger_peer")
        self.solver.resize(self.formulation.nVar, self.formulation.nEq, self.formulation.nIn)

    def set_references(self, state: PeerState) -> None:
        """Give TSID this tick's normal, friction, force bounds, force and motion references."""
        import pinocchio as pin

        tick, data, p = state.tick, state.data, self.params
        kin = tick.kinematics
        c = self.contact
        c.setContactNormal(-np.asarray(tick.normal, dtype=float))
        c.setFrictionCoefficient(state.mu_tsid)
        f_min, f_max = p.normal_bounds(tick.normal_force)
        c.setMaxNormalForce(1e9)  # TSID checks f_min <= f_max at each call
        c.setMinNormalForce(f_min)
        c.setMaxNormalForce(f_max)
        c.setForceReference(-np.asarray(state.force_ref, dtype=float))
        c.setReference(pin.SE3(kin.R_WE, np.asarray(data.anchor, dtype=float)))
        if self.rotation is not None:
            # TSID asks Kp log3(R_ref R^T) - Kd w with Kp = k_theta; ours k_theta theta r +
            # k_R e_R - k_w w: the reference turned by theta r + (k_R / k_theta) e_R gives the
            # same demand (log3(exp3(u)) = u below pi)
            u = float(data.theta) * np.asarray(data.axis, dtype=float)
            if self.config == "full" and p.k_orientation != 0.0:
                e_R = np.asarray(orientation_error(data.orientation, kin.R_WE))
                u = u + (p.k_orientation / p.k_theta) * e_R
            R_ref = pin.exp3(u) @ kin.R_WE
            self.rotation.setReference(self._se3_sample(pin.SE3(R_ref, kin.p_tip)))

    def _se3_sample(self, M: Any) -> Any:
        s = self._tsid.TrajectorySample(12, 6)
        s.value(np.concatenate([M.translation, M.rotation.flatten(order="F")]))
        return s

    def solve(
        self, t: float, q: np.ndarray, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau [N m], dv [rad/s^2], f on the OBJECT [N]) at (q, v) in the reduced order.

        Raises:
            SolverError: eiquadprog did not find the optimum.
        """
        hqp = self.formulation.computeProblemData(t, q, v)
        sol = self.solver.solve(hqp)
        if sol.status != 0:
            raise SolverError(f"TSID's eiquadprog-fast failed (status {sol.status})")
        tau = self.formulation.getActuatorForces(sol)
        dv = self.formulation.getAccelerations(sol)
        f = self.formulation.getContactForce("contact", sol)
        return np.array(tau), np.array(dv), -np.array(f)


# -- the comparison --------------------------------------------------------------------------------
def _set_force_reference(formulation: Any, force_ref: np.ndarray) -> None:
    for t in formulation.blocks("force_reference"):
        t.reference[:] = force_ref


def _pad_contact(rng: np.random.Generator) -> tuple[float, float]:
    """(polar, azimuth) [rad] of a contact on the palmar pad of the tip dome ({E} +x side)."""
    return float(rng.uniform(0.35, 1.25)), float(rng.uniform(-0.9, 0.9))


def compare_agreement(
    n_states: int = 200, seed: int = 0, finger: str = "index",
    params: PeerParameters | None = None,
) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Torques of both formulations on ``n_states`` random finger states, per configuration.

    Ours is solved by DAQP (exact active set) and by the warm proxsuite path; TSID by
    eiquadprog-fast (exact active set).

    Returns:
        configuration -> {"states", "tau_max_abs", "tau_median_abs", "tau_max_rel_limit",
        "force_max_abs", "qdd_max_abs", "tau_max_abs_proxsuite", "proxsuite_failures",
        "active_pyramid", "active_torque_bounds"} (differences against DAQP unless named).
    """
    from qpfinger.control.qp.synthetic import SyntheticFinger

    params = params or PeerParameters.from_recipe()
    rng = np.random.default_rng(seed)
    synth = SyntheticFinger(finger, seed=seed)
    ticks = []
    for _ in range(n_states):
        ticks.append(synth.tick(contact=_pad_contact(rng), friction=float(rng.uniform(0.5, 1.0)),
                                normal_force=float(rng.uniform(0.3, 1.5))))  # fmt: skip
    peer = FingerPeerModel(synth.model, finger, [t.kinematics.point_E for t in ticks])
    out: dict[str, dict[str, Any]] = {}
    for config in CONFIGURATIONS:
        formulation = our_formulation(config, params)
        pyramid = formulation.contact("finger").pyramid
        V = formulation.variables
        qdd_s, f_s, tau_s = V.slice("qdd"), V.slice("force:finger"), V.slice("tau")
        daqp = formulation.make_solver("daqp")
        prox = formulation.make_solver("proxsuite_warm")
        d_tau, d_tau_prox, d_f, d_qdd, rel = [], [], [], [], []
        act_pyr = act_tau = prox_failures = 0
        for i, tick in enumerate(ticks):
            state = make_state(tick, config, formulation, np.random.default_rng(seed + i))
            _set_force_reference(formulation, state.force_ref)
            problem = formulation.assemble()
            x = daqp.solve(problem).x
            try:
                x_prox: np.ndarray | None = prox.solve(problem).x
            except NoSolutionFound:
                x_prox = None
                prox_failures += 1
            tf = TSIDFinger(peer, peer.frame_names[i], config, params, tick.limits.tau_max)
            tf.set_references(state)
            q, v = peer.state(tick.kinematics.q, tick.kinematics.v)
            tau_t, dv_t, f_t = tf.solve(0.0, q, v)
            tau_o = x[tau_s]
            d_tau.append(float(np.abs(tau_o - tau_t).max()))
            if x_prox is not None:
                d_tau_prox.append(float(np.abs(x_prox[tau_s] - tau_t).max()))
            rel.append(float((np.abs(tau_o - tau_t) / tick.limits.tau_max).max()))
            d_f.append(float(np.abs(x[f_s] - f_t).max()))
            d_qdd.append(float(np.abs(x[qdd_s] - dv_t).max()))
            G, h = problem.G, problem.h
            slack = h - G @ x
            act_pyr += bool(slack[: pyramid.dim].min() < 1e-7)
            act_tau += bool((np.abs(np.abs(tau_o) - tick.limits.tau_max) < 1e-7).any())
        out[config] = {
            "states": n_states,
            "tau_max_abs": float(np.max(d_tau)),
            "tau_median_abs": float(np.median(d_tau)),
            "tau_max_rel_limit": float(np.max(rel)),
            "tau_max_abs_proxsuite": float(np.max(d_tau_prox)) if d_tau_prox else math.nan,
            "proxsuite_failures": prox_failures,
            "force_max_abs": float(np.max(d_f)),
            "qdd_max_abs": float(np.max(d_qdd)),
            "active_pyramid": int(act_pyr),
            "active_torque_bounds": int(act_tau),
        }
    return out


def compare_timing(
    ticks: int = 300, seed: int = 0, finger: str = "index", config: str = "reduced_motion",
    params: PeerParameters | None = None, rounds: int = 3,
) -> dict[str, Any]:  # fmt: skip
    """Per-tick time from Python on a smooth trajectory with a fixed contact point.

    * ``tsid_tick``: TSID's references for the tick + ``computeProblemData`` (its
      ``computeAllTerms`` on the 4-joint model) + ``solve`` + ``getActuatorForces``;
    * ``tsid_solve``: ``solve`` alone;
    * ``ours_tick``: ``HandModel.update`` (16 joints) + ``finger_kinematics`` + the chain's
      update and the contact's data + assembly + the solve of the shipped recipe's backend
      (``qp_direction``'s: ``daqp_warm``) (``ours_tick_daqp``: cold DAQP);
    * ``ours_qp``: assembly + that solve alone.

    Returns:
        {name: {"median_us", "p99_us", "n"}, "ours_vs_tsid": ours_tick / tsid_tick medians,
        "config", "tau_max_abs" (on this trajectory)}.
    """
    import pinocchio as pin

    from qpfinger.control.qp import load_recipe, validate_recipe
    from qpfinger.control.qp.synthetic import SyntheticFinger
    from qpfinger.experiments.timing import summary
    from qpfinger.hand import HandModel

    params = params or PeerParameters.from_recipe()
    rng = np.random.default_rng(seed)
    synth = SyntheticFinger(finger, seed=seed + 1)
    sl = synth.slice
    lo, hi = synth.q_min[sl], synth.q_max[sl]
    base = lo + (hi - lo) * rng.uniform(0.3, 0.7, 4)
    amp, w = rng.uniform(0.02, 0.08, 4), rng.uniform(2.0, 6.0, 4)
    contact = _pad_contact(rng)
    q16s, v16s, tick_list = [], [], []
    for k in range(ticks):
        t = 0.003 * k
        q = synth.model.neutral()
        v = np.zeros(16)
        q[sl] = base + amp * np.sin(w * t)
        v[sl] = amp * w * np.cos(w * t)
        tick_list.append(synth.tick(q, v, contact, 0.3 * math.exp(-t), 0.4, (0.4, 2.0)))
        q16s.append(q)
        v16s.append(v)
    point_E = tick_list[0].kinematics.point_E
    peer = FingerPeerModel(synth.model, finger, [point_E])
    formulation = our_formulation(config, params)
    states = [make_state(t, config, formulation, np.random.default_rng(seed)) for t in tick_list]
    contact, chain = formulation.contact("finger"), formulation.chain("finger")
    tau_s = formulation.variables.slice("tau")
    tf = TSIDFinger(peer, peer.frame_names[0], config, params, tick_list[0].limits.tau_max)
    qv = [peer.state(t.kinematics.q, t.kinematics.v) for t in tick_list]
    # TSID's per-tick inputs, prepared outside the timed calls (as ours are)
    refs = []
    for s in states:
        kin, d = s.tick.kinematics, s.data
        R_ref = pin.exp3(float(d.theta) * np.asarray(d.axis)) @ kin.R_WE
        refs.append((-np.asarray(s.tick.normal), -s.force_ref,
                     pin.SE3(kin.R_WE, np.asarray(d.anchor)),
                     tf._se3_sample(pin.SE3(R_ref, kin.p_tip)),
                     s.tick.normal_force))  # fmt: skip
    hand = HandModel()
    shipped = validate_recipe(load_recipe("qp_direction.toml"))
    prox = formulation.make_solver(shipped.backend, shipped.solver_options)
    daqp = formulation.make_solver("daqp")
    c = tf.contact
    times: dict[str, list[float]] = {k: [] for k in
                                     ("tsid_tick", "tsid_solve", "ours_tick", "ours_tick_daqp",
                                      "ours_qp")}  # fmt: skip
    perf = time.perf_counter_ns
    max_d = max_dd = 0.0

    # our contact's data set as the controller does: copy the per-tick numbers in
    def fill_ours(k: int, kin: Any) -> None:
        states[k].data.restore(contact)
        chain.update(kin, states[k].tick.limits)
        _set_force_reference(formulation, states[k].force_ref)

    for rnd in range(rounds + 1):
        gc.disable()
        try:
            for k in range(ticks):
                n_t, f_ref, M_c, rot_ref, f_n = refs[k]
                f_min, f_max = params.normal_bounds(f_n)
                t0 = perf()
                c.setContactNormal(n_t)
                c.setFrictionCoefficient(states[k].mu_tsid)
                c.setMaxNormalForce(1e9)  # TSID checks f_min <= f_max at each call
                c.setMinNormalForce(f_min)
                c.setMaxNormalForce(f_max)
                c.setForceReference(f_ref)
                c.setReference(M_c)
                if tf.rotation is not None:
                    tf.rotation.setReference(rot_ref)
                hqp = tf.formulation.computeProblemData(0.003 * k, qv[k][0], qv[k][1])
                t1 = perf()
                sol = tf.solver.solve(hqp)
                t2 = perf()
                tau_t = tf.formulation.getActuatorForces(sol)
                t3 = perf()
                hand.update(q16s[k], v16s[k])
                kin = hand.finger_kinematics(finger, point_E)
                fill_ours(k, kin)
                t4 = perf()
                x = prox.solve(formulation.assemble()).x
                tau_o = x[tau_s]
                t5 = perf()
                hand.update(q16s[k], v16s[k])
                kin = hand.finger_kinematics(finger, point_E)
                fill_ours(k, kin)
                tau_d = daqp.solve(formulation.assemble()).x[tau_s]
                t6 = perf()
                if rnd:
                    times["tsid_tick"].append((t3 - t0) * 1e-3)
                    times["tsid_solve"].append((t2 - t1) * 1e-3)
                    times["ours_tick"].append((t5 - t3) * 1e-3)
                    times["ours_qp"].append((t5 - t4) * 1e-3)
                    times["ours_tick_daqp"].append((t6 - t5) * 1e-3)
                    max_d = max(max_d, float(np.abs(np.asarray(tau_t) - tau_o).max()))
                    max_dd = max(max_dd, float(np.abs(np.asarray(tau_t) - tau_d).max()))
        finally:
            gc.enable()
    out: dict[str, Any] = {k: summary(v) for k, v in times.items()}
    out["ours_vs_tsid"] = round(out["ours_tick"]["median_us"] / out["tsid_tick"]["median_us"], 3)
    out["config"] = config
    out["tau_max_abs"] = max_d
    out["tau_max_abs_daqp"] = max_dd
    return out


def compare_with_tsid(
    n_states: int = 200, seed: int = 0, timing_ticks: int = 300, finger: str = "index"
) -> dict[str, Any]:
    """The whole comparison: agreement per configuration, timing, and the differences.

    Raises:
        MissingDependencyError: TSID is not installed.
    """
    tsid = import_tsid()
    timing = compare_timing(ticks=timing_ticks, seed=seed, finger=finger, config="reduced_motion")
    timing_full = compare_timing(ticks=timing_ticks, seed=seed, finger=finger, config="full")
    version = getattr(tsid, "__version__", None)
    if version is None:
        from importlib.metadata import PackageNotFoundError
        from importlib.metadata import version as pkg_version

        try:
            version = pkg_version("tsid")
        except PackageNotFoundError:  # pragma: no cover
            version = "?"
    return {
        "tsid_version": version,
        "tsid_solver": "SolverHQuadProgFast (eiquadprog)",
        "finger": finger,
        "agreement": compare_agreement(n_states=n_states, seed=seed, finger=finger),
        "timing": timing,
        "timing_full": timing_full,
        "differences": DIFFERENCES,
    }
