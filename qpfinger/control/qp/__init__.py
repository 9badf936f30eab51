"""The QP force-direction controller and its building blocks.

A :class:`Formulation` owns the decision vector x = [qdd | one force per contact | tau |
each held object's acceleration] (:class:`Variables`) over chains of joints (:class:`Chain`),
contacts (:class:`FingertipContact`) and, for a grasp, held objects (:class:`GraspObject`:
:class:`ObjectDynamics`, :class:`ContactHold`, :class:`ObjectPoseTask`); its blocks (one
task or constraint per module, each computing its rows over its own variables, its compiled
kernel beside it) are placed by the
formulation into one ``qpsolvers.Problem``; :func:`make_solver` picks the persistent
warm-started proxsuite path or any qpsolvers backend; :class:`QPController` runs the whole
tick of one finger from a formulation recipe (``formulations/qp_*.toml``).
"""

from qpfinger.control.qp.base import Block, Constraint, Kind, Refresh, Scope, Task
from qpfinger.control.qp.chain import Chain
from qpfinger.control.qp.contact import ContactStep, FingertipContact
from qpfinger.control.qp.contact_hold import ContactHold
from qpfinger.control.qp.daqp_workspace import DaqpWorkspace
from qpfinger.control.qp.dynamics import DynamicsConstraint
from qpfinger.control.qp.force_direction_task import ForceDirectionTask
from qpfinger.control.qp.formulation import Formulation
from qpfinger.control.qp.friction_pyramid import FrictionPyramid
from qpfinger.control.qp.grasp_object import GraspObject
from qpfinger.control.qp.hand_qp_controller import HandQPController
from qpfinger.control.qp.joint_limits import JointLimits
from qpfinger.control.qp.normal_force_task import NormalForceBounds, NormalForceTask
from qpfinger.control.qp.object_dynamics import ObjectDynamics
from qpfinger.control.qp.object_pose_task import ObjectPoseTask
from qpfinger.control.qp.pivot_task import PivotTask
from qpfinger.control.qp.qp_controller import QPController
from qpfinger.control.qp.recipe import (
    CONSTRAINTS,
    TASKS,
    QPRecipe,
    block_registry,
    contact_types,
    register_block,
    register_contact_type,
    unregister_block,
    unregister_contact_type,
    validate_recipe,
)
from qpfinger.control.qp.regularization import Regularization
from qpfinger.control.qp.rotation_task import RotationTask
from qpfinger.control.qp.solution import QPSolution
from qpfinger.control.qp.solvers import QPSolver, QpsolversSolver, make_solver, valid_backends
from qpfinger.control.qp.torque_bounds import TorqueBounds
from qpfinger.control.qp.variables import Variables
from qpfinger.control.qp.workspace import ProxsuiteWorkspace
from qpfinger.control.recipe import load_recipe

__all__ = [
    "CONSTRAINTS",
    "TASKS",
    "Block",
    "Chain",
    "Constraint",
    "ContactHold",
    "ContactStep",
    "DaqpWorkspace",
    "DynamicsConstraint",
    "FingertipContact",
    "ForceDirectionTask",
    "Formulation",
    "FrictionPyramid",
    "GraspObject",
    "HandQPController",
    "JointLimits",
    "Kind",
    "NormalForceBounds",
    "NormalForceTask",
    "ObjectDynamics",
    "ObjectPoseTask",
    "PivotTask",
    "ProxsuiteWorkspace",
    "QPController",
    "QPRecipe",
    "QPSolution",
    "QPSolver",
    "QpsolversSolver",
    "Refresh",
    "Regularization",
    "RotationTask",
    "Scope",
    "Task",
    "TorqueBounds",
    "Variables",
    "block_registry",
    "contact_types",
    "load_recipe",
    "make_solver",
    "register_block",
    "register_contact_type",
    "unregister_block",
    "unregister_contact_type",
    "valid_backends",
    "validate_recipe",
]
