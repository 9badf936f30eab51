"""docs/extending.md, done in a test file alone: a new task defined here, named in a recipe
that extends a shipped one, run in a closed-loop episode; no library file is touched."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from qpfinger.control import build_controller
from qpfinger.control.qp import QPController, Scope, Task, register_block, unregister_block
from qpfinger.control.qp.chain import ContactLike
from qpfinger.experiments.metrics import episode_metrics
from qpfinger.scenario import load_suite
from qpfinger.simulation.runner import run_episode


class TangentialDamping(Task):
    """Damp the contact point's tangential velocity: residual (2 rows, [m/s^2]) over the
    chain's joint accelerations

        T^T (J_c qdd + dJ_c v) - ( -kd T^T J_c v ),

    T = [o, t] the contact's tangents: the tangential acceleration of the material point at
    the contact opposes its tangential velocity.
    """

    name: ClassVar[str] = "tangential_damping"
    scope: ClassVar[Scope] = "contact"

    def __init__(self, contact: ContactLike, weight: float, kd: float = 20.0) -> None:
        super().__init__(2, weight)
        self.contact = contact
        self.kd = float(kd)

    def variables(self) -> tuple[str, ...]:
        return (self.contact.chain.qdd,)

    def compute(self) -> None:
        c = self.contact
        k = c.kinematics
        J, r = self.out
        T = c.tangents
        J[:] = T.T @ k.J_v
        r[:] = -T.T @ (self.kd * (k.J_v @ k.v) + k.dJv_v)


RECIPE = """
controller = "qp"
extends = "qp_direction"
name = "qp_damped"
description = "qp_direction with a damping task on the contact's tangential velocity"

[tasks.tangential_damping]
weight = 1.0e3
kd = 20.0
"""


@pytest.fixture(scope="module")
def recipe_file(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    path = tmp_path_factory.mktemp("recipes") / "qp_damped.toml"
    path.write_text(RECIPE)
    register_block(TangentialDamping)  # what ``@register_block`` on the class would do
    yield path
    unregister_block(TangentialDamping.name)  # the other tests see the shipped blocks only


def test_a_new_task_in_a_recipe_runs_in_the_closed_loop(recipe_file: Path) -> None:
    controller = build_controller(recipe_file)
    assert isinstance(controller, QPController) and controller.name == "qp_damped"
    damping = controller.contact.block("tangential_damping")
    assert isinstance(damping, TangentialDamping) and damping.kd == 20.0
    # the extended recipe keeps every block of its parent, in its order, and adds the new one
    names = [t["name"] for t in controller.describe()["tasks"]]
    assert names == ["pivot", "rotation", "normal_force", "force_direction", "regularization",
                     "tangential_damping"]  # fmt: skip
    scenario = load_suite("default").get("index_flat_pad").model_copy(update={"duration": 2.5})
    log = run_episode(scenario, controller)
    m = episode_metrics(log)
    assert m.reached_direction_phase and m.nonfinite_commands == 0 and m.solver_failures == 0
    assert m.contact_losses == 0 and m.mujoco_warnings == 0
    assert m.theta_meas_final_rad <= 0.05  # the formulation still does its job
    # the new rows are in the QP the controller solved last: placed in the chain's qdd
    # columns, weighted in the cost like every other task
    f = controller.formulation
    V = f.variables
    J, r = damping.evaluate(V)
    rows = slice(sum(t.dim for t in f.tasks[:5]), sum(t.dim for t in f.tasks[:6]))
    np.testing.assert_array_equal(f.J_cost[rows], J)
    np.testing.assert_array_equal(f.r_cost[rows], r)
    assert np.abs(J[:, V.slice("qdd")]).max() > 0.0 and not J[:, V.slice("tau")].any()
    P = sum(t.cost(V)[0] for t in f.tasks)
    np.testing.assert_allclose(f.P, P, rtol=1e-12, atol=1e-9)
