"""The QP force-direction controller and its building blocks.

Variables x = [qdd, lam, tau] (:mod:`~qpfinger.control.qp.layout`); one task or constraint
per module, each writing its block of cost or constraints for that layout; one function,
:func:`assemble`, turns them into a ``qpsolvers.Problem``; :func:`make_solver` picks the
persistent warm-started proxsuite path or any qpsolvers backend; :class:`QPController` runs
the whole tick from a formulation recipe (``formulations/qp_*.toml``).
"""

from qpfinger.control.qp.assembly import QPBuffers, assemble
from qpfinger.control.qp.base import Constraint, Task
from qpfinger.control.qp.daqp_workspace import DaqpWorkspace
from qpfinger.control.qp.dynamics import DynamicsConstraint
from qpfinger.control.qp.force_direction_task import ForceDirectionTask
from qpfinger.control.qp.friction_pyramid import FrictionPyramid
from qpfinger.control.qp.joint_limits import JointLimits
from qpfinger.control.qp.layout import FINGER_LAYOUT, VariableLayout
from qpfinger.control.qp.normal_force_task import NormalForceBounds, NormalForceTask
from qpfinger.control.qp.pivot_task import PivotTask
from qpfinger.control.qp.problem_data import QPData
from qpfinger.control.qp.qp_controller import QPController
from qpfinger.control.qp.recipe import CONSTRAINTS, TASKS, QPRecipe, load_recipe, validate_recipe
from qpfinger.control.qp.regularization import Regularization
from qpfinger.control.qp.rotation_task import RotationTask
from qpfinger.control.qp.solution import QPSolution
from qpfinger.control.qp.solvers import QPSolver, QpsolversSolver, make_solver, valid_backends
from qpfinger.control.qp.torque_bounds import TorqueBounds
from qpfinger.control.qp.workspace import ProxsuiteWorkspace

__all__ = [
    "CONSTRAINTS",
    "FINGER_LAYOUT",
    "TASKS",
    "Constraint",
    "DaqpWorkspace",
    "DynamicsConstraint",
    "ForceDirectionTask",
    "FrictionPyramid",
    "JointLimits",
    "NormalForceBounds",
    "NormalForceTask",
    "PivotTask",
    "ProxsuiteWorkspace",
    "QPBuffers",
    "QPController",
    "QPData",
    "QPRecipe",
    "QPSolution",
    "QPSolver",
    "QpsolversSolver",
    "Regularization",
    "RotationTask",
    "Task",
    "TorqueBounds",
    "VariableLayout",
    "assemble",
    "load_recipe",
    "make_solver",
    "valid_backends",
    "validate_recipe",
]
