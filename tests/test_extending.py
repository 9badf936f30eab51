"""docs/extending.md, done in a test file alone: a new task defined here, named in a recipe
that extends a shipped one, run in a closed-loop episode; no library file is touched."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from qpfinger.control import build_controller
from qpfinger.control.qp import QPController, Scope, Task, register_block, unregister_block
from qpfinger.control.qp.chain import ContactLike
from qpfinger.control.qp.contact_tick import ContactTick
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


class NormalForceRamp(Task):
    """A STATEFUL task: ramp the normal force in from the start of the direction phase,

        n^T f - a(t) f_n*,    a(t) = min(1, (t - t_start) / ramp_time),

    (1 row, [N]) on the contact's force. Its state (the time since the phase started) is its
    own: :meth:`start` zeroes it, :meth:`advance` adds each tick's interval; the contact calls
    both through the blocks' protocol, without knowing the task.
    """

    name: ClassVar[str] = "normal_force_ramp"
    scope: ClassVar[Scope] = "contact"

    def __init__(self, contact: ContactLike, weight: float, ramp_time: float = 0.2) -> None:
        super().__init__(1, weight)
        self.contact = contact
        self.ramp_time = float(ramp_time)
        self.elapsed = 0.0
        self.ticks = 0

    def variables(self) -> tuple[str, ...]:
        return (self.contact.force,)

    def reset(self) -> None:
        self.elapsed = 0.0
        self.ticks = 0

    def advance(self, tick: ContactTick) -> dict[str, Any] | None:
        self.elapsed += tick.tick_dt
        self.ticks += 1
        return {"ramp": self.share} if self.share < 1.0 else None

    @property
    def share(self) -> float:
        return min(1.0, self.elapsed / self.ramp_time)

    def compute(self) -> None:
        c = self.contact
        J, r = self.out
        J[0, :] = c.normal
        r[0] = self.share * c.normal_force_target


RECIPE = """
controller = "qp"
extends = "qp_direction"
name = "qp_damped"
description = "qp_direction with a damping task on the contact's tangential velocity"

[tasks.tangential_damping]
weight = 1.0e3
kd = 20.0
"""


STATEFUL_RECIPE = """
controller = "qp"
extends = "qp_direction"
name = "qp_ramped"

[tasks.normal_force_ramp]
weight = 10.0
ramp_time = 0.2
"""


@pytest.fixture(scope="module")
def recipe_file(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    path = tmp_path_factory.mktemp("recipes") / "qp_damped.toml"
    path.write_text(RECIPE)
    path.with_name("qp_ramped.toml").write_text(STATEFUL_RECIPE)
    register_block(TangentialDamping)  # what ``@register_block`` on the class would do
    register_block(NormalForceRamp)
    yield path
    unregister_block(TangentialDamping.name)  # the other tests see the shipped blocks only
    unregister_block(NormalForceRamp.name)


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


def test_a_new_stateful_task_is_one_module(recipe_file: Path) -> None:
    """The contact advances a task it does not know: its state is its own, started when the
    direction phase starts, advanced every tick on the controller's clock."""
    controller = build_controller(recipe_file.with_name("qp_ramped.toml"))
    assert isinstance(controller, QPController)
    ramp = controller.contact.block("normal_force_ramp")
    assert isinstance(ramp, NormalForceRamp) and ramp.is_stateful()
    scenario = load_suite("default").get("index_flat_pad").model_copy(update={"duration": 1.5})
    log = run_episode(scenario, controller)
    direction = np.flatnonzero(log["phase"] == 1)
    assert direction.size > 100
    # one advance per direction-phase tick since the phase started (the state restarted then)
    assert ramp.ticks == direction.size
    assert ramp.elapsed == pytest.approx(log["t"][-1] - log["t"][direction[0]], abs=1e-9)
    assert ramp.share == 1.0
    m = episode_metrics(log)
    assert m.nonfinite_commands == 0 and m.solver_failures == 0 and m.contact_losses == 0
    # the rows it wrote last are in the QP the controller solved
    f = controller.formulation
    J, r = ramp.evaluate(f.variables)
    i = [t.name for t in f.tasks].index("normal_force_ramp")
    row = sum(t.dim for t in f.tasks[:i])
    np.testing.assert_array_equal(f.J_cost[row], J[0])
    assert r[0] == pytest.approx(controller.contact.normal_force_target)
