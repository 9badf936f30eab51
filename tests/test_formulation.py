"""Tests of the formulation: variables of several chains and contacts, blocks placed into
their columns, two fingers in one QP equal to two single-finger QPs."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.control.qp import (
    Chain,
    FingertipContact,
    Formulation,
    NormalForceTask,
    QPRecipe,
    TorqueBounds,
    Variables,
    load_recipe,
    register_block,
    validate_recipe,
)
from qpfinger.control.qp.synthetic import SyntheticFinger, apply_tick, apply_ticks
from qpfinger.exceptions import ConfigError, InputError, UnknownNameError


@pytest.fixture(scope="module")
def recipe() -> QPRecipe:
    return validate_recipe(load_recipe("qp_direction.toml"))


def test_variables_of_several_chains_and_contacts() -> None:
    v = Variables([("index", 4), ("thumb", 4)], ["index", "thumb"])
    assert v.size == 8 + 6 + 8
    assert v.slice("qdd") == slice(0, 8) and v.slice("tau") == slice(14, 22)
    assert v.slice("qdd:thumb") == slice(4, 8) and v.slice("tau:thumb") == slice(18, 22)
    assert v.slice("force:index") == slice(8, 11) and v.slice("force:thumb") == slice(11, 14)
    assert len(set(v.names())) == v.size
    with pytest.raises(UnknownNameError, match="force:index"):
        v.slice("force:ring")
    with pytest.raises(ConfigError, match="unique"):
        Variables([("index", 4), ("index", 4)])


def test_blocks_are_placed_in_their_own_columns(recipe: QPRecipe) -> None:
    """Each finger's blocks write only its own qdd, force and tau columns and its own rows:
    the two-finger QP is block diagonal (P, A, G), its bounds the two fingers' bounds."""
    f = recipe.build(chains=[("index", 4), ("thumb", 4)])
    ticks = {
        "index": SyntheticFinger("index", 1).tick(),
        "thumb": SyntheticFinger("thumb", 2).tick(),
    }
    for name, tick in ticks.items():
        apply_tick(f, tick, contact=name)
    p = f.assemble()
    V = f.variables
    cols = {
        n: np.r_[V.slice(f"qdd:{n}"), V.slice(f"force:{n}"), V.slice(f"tau:{n}")] for n in ticks
    }
    mask = np.zeros((V.size, V.size), dtype=bool)
    for c in cols.values():
        mask[np.ix_(c, c)] = True
    assert np.abs(p.P).max() > 0.0 and not p.P[~mask].any()
    for M in (p.A, p.G):
        assert M is not None
        for row in M:
            touched = {n for n, c in cols.items() if row[c].any()}
            assert len(touched) == 1  # every row belongs to exactly one finger
    assert p.lb is not None and p.ub is not None
    np.testing.assert_array_equal(p.ub[V.slice("tau:thumb")], ticks["thumb"].limits.tau_max)
    assert len(f.blocks("pivot")) == 2 and len(f.blocks("regularization")) == 1


@pytest.mark.parametrize("backend", ["daqp", "proxsuite_warm"])
def test_two_fingers_in_one_qp_solve_as_two_single_finger_qps(
    recipe: QPRecipe, backend: str
) -> None:
    """Two uncoupled contacts (index and thumb) in one formulation give the torques of two
    single-finger formulations of the same recipe, tick after tick."""
    fingers = {"index": SyntheticFinger("index", seed=3), "thumb": SyntheticFinger("thumb", seed=4)}
    both = recipe.build(chains=[(n, 4) for n in fingers])
    single = {n: recipe.build(chains=[(n, 4)]) for n in fingers}
    options = recipe.solver_options if backend.startswith("proxsuite") else {}
    solver_both = both.make_solver(backend, options)
    solvers = {n: single[n].make_solver(backend, options) for n in fingers}
    tol = 1e-9 if backend == "daqp" else 1e-6  # DAQP is exact; proxsuite stops at eps_abs
    worst = 0.0
    for k in range(40):
        ticks = {n: s.tick(normal_force=float(s.rng.uniform(0.2, 1.5))) for n, s in fingers.items()}
        for n, tick in ticks.items():
            apply_tick(both, tick, contact=n, rng=np.random.default_rng(k))
            apply_tick(single[n], tick, contact=n, rng=np.random.default_rng(k))
        x = solver_both.solve(both.assemble()).x
        for n in fingers:
            x_n = solvers[n].solve(single[n].assemble()).x
            for var in (f"tau:{n}", f"force:{n}", f"qdd:{n}"):
                a = x[both.variables.slice(var)]
                b = x_n[single[n].variables.slice(var)]
                # relative to the size of the entry (accelerations reach 1e3 rad/s^2)
                worst = max(worst, float((np.abs(a - b) / np.maximum(1.0, np.abs(b))).max()))
    assert worst <= tol


def test_a_chain_has_one_contact_and_blocks_stay_in_their_formulation() -> None:
    chain = Chain("index", 4)
    contact = FingertipContact("index", chain)
    with pytest.raises(ConfigError, match="one contact point"):
        FingertipContact("index_2", chain)
    other_chain = Chain("thumb", 4)
    foreign = FingertipContact("thumb", other_chain)
    with pytest.raises(ConfigError, match="another formulation"):
        Formulation([chain], [contact], [NormalForceTask(foreign, 1.0), TorqueBounds(chain)])
    with pytest.raises(ConfigError, match="a chain the formulation lacks"):
        Formulation([chain], [contact, foreign], [TorqueBounds(chain)])


def test_register_block_refuses_shipped_and_taken_names() -> None:
    class Pivot(NormalForceTask):
        name = "pivot"

    with pytest.raises(ConfigError, match="shipped"):
        register_block(Pivot)

    class Nameless(NormalForceTask):
        name = "block"

    with pytest.raises(ConfigError, match="needs a class attribute 'name'"):
        register_block(Nameless)


def test_synthetic_ticks_load_every_contact(recipe: QPRecipe) -> None:
    """apply_ticks loads one tick into each contact of a three-finger formulation (each
    contact's data and chain are its own finger's, as apply_tick on that contact gives them);
    apply_tick without a name refuses a formulation of several contacts."""
    names = ("index", "middle", "thumb")
    ticks = {n: SyntheticFinger(n, seed=30 + i).tick() for i, n in enumerate(names)}
    three = recipe.build(chains=[(n, 4) for n in names])
    loaded = apply_ticks(three, ticks, rng=np.random.default_rng(4))
    assert list(loaded) == list(names)
    rng = np.random.default_rng(4)
    for n in names:
        one = recipe.build(chains=[(n, 4)])
        c = apply_tick(one, ticks[n], rng=rng)
        assert loaded[n] is three.contact(n) and three.chain(n).kinematics is ticks[n].kinematics
        for field in ("normal", "tangents", "ratio", "anchor", "orientation", "axis"):
            np.testing.assert_array_equal(getattr(loaded[n], field), getattr(c, field))
        assert loaded[n].theta == c.theta
    x = three.make_solver("daqp").solve(three.assemble()).x
    assert np.all(np.isfinite(x))
    with pytest.raises(InputError, match=r"3 contacts \(index, middle, thumb\)"):
        apply_tick(three, ticks["index"])
    with pytest.raises(InputError, match=r"missing: \['thumb'\], unknown: \['ring'\]"):
        apply_ticks(
            three, {"index": ticks["index"], "middle": ticks["middle"], "ring": ticks["index"]}
        )
