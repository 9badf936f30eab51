"""Tests of the solver paths: persistent warm proxsuite vs qpsolvers, constraints, failures."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import qpsolvers
from qpsolvers import Problem

from qpfinger.control.controller import safe_torque
from qpfinger.control.qp import (
    Formulation,
    ProxsuiteWorkspace,
    QPRecipe,
    load_recipe,
    make_solver,
    valid_backends,
    validate_recipe,
)
from qpfinger.control.qp.synthetic import SyntheticFinger, SyntheticTick, apply_tick, tilted
from qpfinger.exceptions import NoSolutionFound, UnknownNameError

TOL = 1e-6  # agreement between solvers and constraint satisfaction (eps_abs is 1e-9)


@pytest.fixture(scope="module")
def recipe() -> QPRecipe:
    return validate_recipe(load_recipe("qp_direction.toml"))


@pytest.fixture()
def formulation(recipe: QPRecipe) -> Formulation:
    return recipe.build()


def _problems(
    formulation: Formulation, ticks: list[SyntheticTick], random_anchor: bool = False
) -> list[Problem]:
    """The QPs of ``ticks``; the pivot anchor offset is fixed (as in a controller) unless
    ``random_anchor`` (independent random ticks)."""
    rng = np.random.default_rng(0)
    out = []
    for tick in ticks:
        apply_tick(formulation, tick, rng=rng if random_anchor else np.random.default_rng(0))
        formulation.assemble()
        out.append(formulation.snapshot())
    return out


def _random_ticks(n: int) -> list[SyntheticTick]:
    """Independent random ticks of all four fingers, with feasible and infeasible targets."""
    ticks = []
    for i, name in enumerate(("index", "middle", "ring", "thumb")):
        f = SyntheticFinger(name, seed=100 + i)
        ticks += [f.tick(normal_force=float(f.rng.uniform(0.2, 1.5))) for _ in range(n // 4)]
    return ticks


RECIPE_OPTIONS = validate_recipe(load_recipe("qp_direction.toml")).solver_options


def _solver(formulation: Formulation, backend: str):
    opts = RECIPE_OPTIONS if backend.startswith("proxsuite") else {}
    return formulation.make_solver(backend, opts)


def _check_feasible(p: Problem, x: np.ndarray, tol: float) -> None:
    assert p.A is not None and p.G is not None and p.lb is not None and p.ub is not None
    assert np.abs(p.A @ x - p.b).max() <= tol
    assert (p.G @ x - p.h).max() <= tol
    assert np.all(x >= p.lb - tol) and np.all(x <= p.ub + tol)


def test_fast_path_and_qpsolvers_agree_on_random_ticks(formulation) -> None:
    problems = _problems(formulation, _random_ticks(120), random_anchor=True)
    warm = _solver(formulation, "proxsuite_warm")
    daqp = _solver(formulation, "qpsolvers:daqp")
    direct = _solver(formulation, "daqp")
    proxqp = make_solver(
        "qpsolvers:proxqp", n=11, n_eq=4, n_in=6, box=True,
        options={"eps_abs": 1e-9, "eps_rel": 0.0, "check_duality_gap": True},
    )  # fmt: skip
    worst = 0.0
    for p in problems:
        x_fast = warm.solve(p).x
        x_daqp = daqp.solve(p).x
        x_prox = proxqp.solve(p).x
        x_direct = direct.solve(p).x
        worst = max(
            worst,
            np.abs(x_fast - x_daqp).max(),
            np.abs(x_prox - x_daqp).max(),
            np.abs(x_direct - x_daqp).max(),
        )
        _check_feasible(p, x_fast, TOL)
    assert len(problems) >= 100
    assert worst <= TOL


def _active_limits_trajectory(n: int) -> list[SyntheticTick]:
    """A smooth trajectory whose joint-limit bounds are active (limits 1-2 mrad away)."""
    traj = SyntheticFinger("index", seed=5).trajectory(n)
    return [
        dataclasses.replace(
            t,
            limits=dataclasses.replace(
                t.limits, q_max=t.kinematics.q + 0.001, q_min=t.kinematics.q - 0.002
            ),
        )
        for t in traj
    ]


@pytest.mark.parametrize("scenario", ["free", "active_limits", "clamped_target"])
def test_warm_start_changes_time_not_the_answer(formulation, scenario: str) -> None:
    if scenario == "active_limits":
        ticks = _active_limits_trajectory(200)
    else:
        ticks = SyntheticFinger("index", seed=6).trajectory(200)
        if scenario == "clamped_target":
            ticks = [dataclasses.replace(t, desired=tilted(t.normal, 1.2, 0.3)) for t in ticks]
    problems = _problems(formulation, ticks)
    warm = _solver(formulation, "proxsuite_warm")
    cold = _solver(formulation, "proxsuite_cold")
    ref = _solver(formulation, "qpsolvers:daqp")
    it_warm = it_cold = 0
    for p in problems:
        a, b = warm.solve(p), cold.solve(p)
        x_ref = ref.solve(p).x
        assert np.abs(a.x - b.x).max() <= TOL
        assert np.abs(a.x - x_ref).max() <= TOL
        it_warm += a.iterations
        it_cold += b.iterations
    if scenario == "active_limits":
        # with active bounds the previous tick's active set is a much better start
        assert it_warm < 0.6 * it_cold
    else:
        # nothing (or only a vertex the tasks already reach) is active: proxsuite's
        # equality-constrained guess is (almost) optimal at once; warm starting costs at most
        # one more iteration per tick on average
        assert it_warm <= it_cold + len(problems)


@pytest.mark.parametrize("backend", ["proxsuite_warm", "proxsuite_cold", "daqp", "daqp_warm"])
def test_solutions_respect_friction_cone_and_torque_limits(formulation, backend: str) -> None:
    pyramid = formulation.contacts[0].pyramid
    V = formulation.variables
    solver = _solver(formulation, backend)
    # every NoSolutionFound is checked against a solver of another kind: an exact active-set
    # solver for the proxsuite paths, proxsuite cold (one fresh object each) for DAQP
    other = "proxsuite_cold" if backend.startswith("daqp") else "daqp"
    failures, false_infeasible = 0, []
    rng = np.random.default_rng(7)
    fingers = [SyntheticFinger(n, seed=200 + i) for i, n in enumerate(("index", "thumb"))]
    for k in range(200):
        f = fingers[k % 2]
        # large force targets and infeasible directions stress the constraints
        tick = f.tick(
            normal_force=float(rng.uniform(0.1, 4.0)), desired_tilt=float(rng.uniform(0, 3))
        )
        data = apply_tick(formulation, tick, rng=rng)
        try:
            x = solver.solve(formulation.assemble()).x
        except NoSolutionFound as exc:
            failures += 1
            try:
                x_other = _solver(formulation, other).solve(exc.problem).x
            except NoSolutionFound:
                continue  # too much force for the torque limits: the controller falls back
            _check_feasible(exc.problem, x_other, TOL)  # a real solution of the same problem
            false_infeasible.append((k, exc.status))
            continue
        lam, tau = x[V.slice(data.force)], x[V.slice("tau")]
        assert pyramid.margin_to_boundary(lam, data.normal, data.tangents, data.friction) >= -TOL
        # ... hence inside the true cone of the friction estimate minus margin
        tangential = lam - (lam @ data.normal) * data.normal
        assert np.linalg.norm(tangential) <= (data.friction - 0.1) * (lam @ data.normal) + TOL
        assert np.all(np.abs(tau) <= tick.limits.tau_max + TOL)
        tau_safe, _ = safe_torque(tau, tick.limits)
        assert np.all(np.abs(tau_safe) <= tick.limits.tau_max)
        f_min, f_max = 0.5 * data.normal_force, 2.0 * data.normal_force
        assert max(f_min, 0.05) - TOL <= lam @ data.normal <= f_max + TOL
        # the dynamics hold: M qdd + h = tau - J^T lam
        kin = tick.kinematics
        np.testing.assert_allclose(kin.M @ x[V.slice("qdd")] + kin.h, tau - kin.J_v.T @ lam,
                                   atol=TOL)  # fmt: skip
    assert not false_infeasible, (
        f"{backend}: {len(false_infeasible)} of {failures} failures "
        f"are feasible problems: {false_infeasible}"
    )


@pytest.mark.parametrize(
    "backend",
    ["proxsuite_warm", "proxsuite_cold", "daqp", "daqp_warm", "qpsolvers:daqp", "qpsolvers:proxqp"],
)
def test_infeasible_problem_raises_no_solution_found_with_the_problem(formulation, backend) -> None:
    solver = _solver(formulation, backend)
    f = SyntheticFinger("index", seed=9)
    feasible = f.tick()
    apply_tick(formulation, feasible)
    solver.solve(formulation.assemble())
    # 100 N of normal force (f_min = 50 N) is far beyond the fingertip's torque limits
    apply_tick(formulation, f.tick(normal_force=100.0))
    problem = formulation.assemble()
    with pytest.raises(NoSolutionFound) as err:
        solver.solve(problem)
    exc = err.value
    assert exc.solver == backend and exc.status
    assert isinstance(exc.problem, Problem)
    np.testing.assert_array_equal(exc.problem.P, problem.P)
    np.testing.assert_array_equal(exc.problem.h, problem.h)
    assert exc.problem.P is not formulation.P  # a copy: the arrays are reused next tick
    # and the next (feasible) tick is solved again
    apply_tick(formulation, feasible)
    x = solver.solve(formulation.assemble()).x
    assert np.isfinite(x).all()


@pytest.mark.parametrize("scenario", ["free", "active_limits"])
def test_daqp_warm_start_changes_time_not_the_answer(formulation, scenario: str) -> None:
    if scenario == "active_limits":
        ticks = _active_limits_trajectory(200)
    else:
        ticks = SyntheticFinger("index", seed=6).trajectory(200)
    problems = _problems(formulation, ticks)
    warm, cold = _solver(formulation, "daqp_warm"), _solver(formulation, "daqp")
    it_warm = it_cold = 0
    for p in problems:
        a, b = warm.solve(p), cold.solve(p)
        # both exact: the same active set gives the same solution to round-off
        assert np.abs(a.x - b.x).max() <= 1e-9 * max(1.0, np.abs(b.x).max())
        it_warm += a.iterations
        it_cold += b.iterations
    assert warm.cold_retries == 0
    if scenario == "active_limits":
        # the previous tick's working set holds the active joint-limit rows
        assert it_warm < 0.6 * it_cold
    else:
        assert it_warm <= it_cold


def test_unknown_backend_lists_the_valid_ones() -> None:
    with pytest.raises(UnknownNameError) as err:
        make_solver("gurobi", n=11, n_eq=4, n_in=6, box=True)
    for name in valid_backends():
        assert name in str(err.value)
    assert "qpsolvers:daqp" in valid_backends()
    with pytest.raises(UnknownNameError, match="qpsolvers:daqp"):
        make_solver("qpsolvers:not_a_solver", n=11, n_eq=4, n_in=6, box=True)


def test_workspace_is_persistent(formulation) -> None:
    solver = _solver(formulation, "proxsuite_warm")
    assert isinstance(solver, ProxsuiteWorkspace)
    problems = _problems(formulation, SyntheticFinger("index", seed=3).trajectory(5))
    solver.solve(problems[0])
    qp = solver._qp
    for p in problems[1:]:
        solver.solve(p)
    assert solver._qp is qp  # one proxsuite object, updated in place
    solver.reset()
    solver.solve(problems[0])
    assert solver._qp is not qp  # ... until a reset (or a failure): then a fresh, cold one
    assert qpsolvers.available_solvers  # the generic path has backends
