"""Tests of the formulation recipes: the shipped ones build, bad ones raise clear errors."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from qpfinger.control.qp import (
    CONSTRAINTS,
    TASKS,
    Chain,
    FingertipContact,
    QPController,
    contact_types,
    load_recipe,
    register_contact_type,
    unregister_contact_type,
    valid_backends,
    validate_recipe,
)
from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError


@pytest.fixture()
def recipe() -> dict[str, Any]:
    return load_recipe("qp_direction.toml")


def test_shipped_recipes_build(recipe: dict[str, Any]) -> None:
    full = validate_recipe(recipe)
    assert full.name == "qp_direction" and full.backend == "daqp_warm"
    # every shipped block of one finger (the held object's belong to grasp recipes)
    assert list(full.tasks) == [n for n, c in TASKS.items() if c.scope != "object"]
    assert list(full.constraints) == [n for n, c in CONSTRAINTS.items() if c.scope != "object"]
    assert full.constraints["friction_pyramid"] == {"facets": 4, "margin": 0.1, "headroom": 0.3}
    ablation = validate_recipe(load_recipe("qp_no_pivot.toml"))
    assert "pivot" not in ablation.tasks
    # the ablation changes only the pivot task: same gains, weights and constraints
    assert {k: v for k, v in full.tasks.items() if k != "pivot"} == ablation.tasks
    assert full.constraints == ablation.constraints
    assert full.solver_options == ablation.solver_options
    assert full.approach == ablation.approach
    for r in (recipe, load_recipe("qp_no_pivot.toml")):
        c = QPController.from_recipe(r)
        assert c.describe()["controller"] == "qp"


def test_recipes_build_through_the_factory() -> None:
    from qpfinger.control.factory import build_controller

    controller = build_controller("qp_direction.toml")
    assert isinstance(controller, QPController) and controller.name == "qp_direction"


def test_defaults_are_filled_in() -> None:
    minimal = {
        "controller": "qp",
        "solver": {"backend": "qpsolvers:daqp"},
        "tasks": {"normal_force": {"weight": 1.0}},
        "constraints": {"dynamics": {}, "friction_pyramid": {}, "torque_bounds": {}},
    }
    r = validate_recipe(minimal)
    assert r.name == "qp" and r.approach == {
        "kp": 100.0, "kd": 20.0, "stiffness_floor": 0.0, "damping_floor": 0.0,
        "floor_error_limit": 0.1,
    }  # fmt: skip
    assert r.constraints["friction_pyramid"] == {"facets": 4, "margin": 0.1, "headroom": 0.0}
    QPController(r)  # and it builds, with the generic solver path


def _bad(recipe: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A copy of ``recipe`` with the dotted ``path`` set to ``value`` (or deleted for ...)."""
    out = copy.deepcopy(recipe)
    node = out
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    if value is ...:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return out


@pytest.mark.parametrize(
    ("path", "value", "error", "message"),
    [
        (
            "tasks.posture",
            {"weight": 1.0},
            UnknownNameError,
            "unknown task 'posture'; valid: pivot",
        ),
        ("constraints.contact", {}, UnknownNameError, "valid: dynamics, friction_pyramid"),
        ("solver.backend", "cplex", UnknownNameError, "valid: proxsuite_warm, proxsuite_cold"),
        ("solver.backend", "qpsolvers:nope", UnknownNameError, "qpsolvers:daqp"),
        ("solver.tolerance", 1e-6, ConfigError, "valid: backend, options"),
        ("solver.options", {"eps": 1.0}, ConfigError, r"solver 'daqp_warm' takes no options"),
        (
            "solver",
            {"backend": "proxsuite_warm", "options": {"eps": 1.0}},
            ConfigError,
            r"valid: \['check_duality_gap'",
        ),
        ("solver", ..., ConfigError, r"\[solver\] is required"),
        ("tasks.pivot.stiffness", 1.0, ConfigError, "valid: weight, kp, kd, anchor_reset"),
        ("tasks.pivot.weight", ..., ConfigError, r"\[tasks.pivot\] needs 'weight'"),
        ("tasks.pivot.weight", "high", ConfigError, "must be a number"),
        ("tasks.pivot.weight", True, ConfigError, "must be a number"),
        ("tasks.pivot.weight", float("nan"), ConfigError, "must be finite"),
        ("tasks.rotation.k_theta", -1.0, ConfigError, "must be >= 0"),
        ("tasks.pivot", 3.0, ConfigError, r"\[tasks.pivot\] must be a table"),
        ("constraints.friction_pyramid.facets", 2, ConfigError, "facets must be an integer >= 3"),
        ("constraints.friction_pyramid.facets", 4.5, ConfigError, "must be an integer"),
        ("constraints.friction_pyramid.edges", 4, ConfigError, "valid: facets, margin, headroom"),
        ("constraints.friction_pyramid.headroom", -0.1, ConfigError, "headroom must be >= 0"),
        ("constraints.dynamics", ..., ConfigError, "needs the constraints \\['dynamics'\\]"),
        ("constraints.torque_bounds.fraction", 1.5, ConfigError, r"in \(0, 1\]"),
        ("constraints.joint_limits.horizon", 0.0, ConfigError, "horizon must be > 0"),
        ("contact.lost_time", 0.0, ConfigError, "lost_time must be finite and > 0"),
        ("contact.lost_ticks", 5, ConfigError, "lost_ticks is now contact.lost_time"),
        ("approach.ki", 1.0, ConfigError, "valid: kp, kd"),
        ("controller", "paper_proportional", ConfigError, 'controller must be "qp"'),
        ("gains", {}, ConfigError, "unknown top-level key"),
        ("tasks", {}, ConfigError, "at least one task"),
        ("name", "", ConfigError, "name must be a non-empty string"),
    ],
)
def test_bad_recipes_raise_clear_errors(
    recipe: dict[str, Any], path: str, value: Any, error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message):
        validate_recipe(_bad(recipe, path, value))
    with pytest.raises(error, match=message):
        QPController.from_recipe(_bad(recipe, path, value))


def test_unknown_names_list_every_valid_choice(recipe: dict[str, Any]) -> None:
    with pytest.raises(UnknownNameError) as err:
        validate_recipe(_bad(recipe, "tasks.posture", {"weight": 1.0}))
    assert err.value.valid == tuple(TASKS)
    with pytest.raises(UnknownNameError) as err:
        validate_recipe(_bad(recipe, "solver.backend", "cplex"))
    assert err.value.valid == valid_backends()


def test_recipe_files(tmp_path: Path) -> None:
    with pytest.raises(DataFileError):
        load_recipe(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("controller = 'qp'\n[tasks\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_recipe(broken)
    mine = tmp_path / "mine.toml"
    mine.write_text(
        'controller = "qp"\n[solver]\nbackend = "qpsolvers:daqp"\n'
        "[tasks.normal_force]\nweight = 1.0\n"
        "[constraints.dynamics]\n[constraints.friction_pyramid]\n[constraints.torque_bounds]\n"
    )
    r = load_recipe(mine)
    assert r["name"] == "mine"  # the file name when the recipe has none
    assert validate_recipe(r).name == "mine"


class _CountingContact(FingertipContact):
    """A contact type of the user's: the fingertip's maths, counting its updates."""

    def __init__(self, name: str, chain: Chain) -> None:
        super().__init__(name, chain)
        self.updates = 0

    def update(self, *args: Any, **kwargs: Any) -> Any:
        self.updates += 1
        return super().update(*args, **kwargs)


def test_a_contact_type_of_the_users_plugs_in() -> None:
    """A recipe builds the contact type it is given (by name once registered, or as a factory):
    every contact is of that type, carries the recipe's blocks, and a tick through it solves as
    the shipped fingertip contact does; an unknown type lists the valid ones."""
    import numpy as np

    from qpfinger.control.qp.synthetic import SyntheticFinger, apply_tick

    qp = validate_recipe(load_recipe("qp_direction.toml"))
    shipped = qp.build(chains=[("index", 4), ("thumb", 4)])
    assert all(type(c) is FingertipContact for c in shipped.contacts)
    register_contact_type("counting", _CountingContact)
    try:
        assert list(contact_types()) == ["fingertip", "counting"]
        by_name = qp.build(chains=[("index", 4), ("thumb", 4)], contact_type="counting")
        with pytest.raises(ConfigError, match="shipped"):
            register_contact_type("fingertip", _CountingContact)
    finally:
        unregister_contact_type("counting")
    by_factory = qp.build(chains=[("index", 4)], contact_type=_CountingContact)
    for f in (by_name, by_factory):
        assert all(type(c) is _CountingContact for c in f.contacts)
        assert all(set(c.blocks) >= {"pivot", "friction_pyramid"} for c in f.contacts)  # type: ignore[attr-defined]
    tick = SyntheticFinger("index", seed=3).tick()
    one = qp.build(chains=[("index", 4)])
    x = []
    for f in (one, by_factory):
        apply_tick(f, tick, rng=np.random.default_rng(0))
        x.append(f.make_solver("daqp").solve(f.assemble()).x)
    assert by_factory.contacts[0].updates == 1  # type: ignore[attr-defined]
    np.testing.assert_allclose(x[1], x[0], rtol=0, atol=1e-12)
    with pytest.raises(UnknownNameError, match="fingertip"):
        qp.build(contact_type="glove")
