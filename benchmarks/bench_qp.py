"""Benchmark one QP tick of the force-direction controller (one finger).

Times, over smooth synthetic trajectories of the real hand model (several fingers, some with
a target outside the friction cone):

* ``warm``: assembly + solve on the persistent, warm-started proxsuite QP (the fast path);
* ``cold``: assembly + solve on the persistent proxsuite QP, cold each tick;
* ``daqp direct``: assembly + DAQP called directly on persistent buffers (backend ``daqp``);
* ``qpsolvers daqp``: assembly + ``qpsolvers.solve_problem(problem, solver="daqp")``;
* ``one-shot``: assembly + ``qpsolvers.solve_qp(P, q, G, h, A, b, lb, ub, solver="proxqp")``,
  the path without reuse, with qpsolvers' defaults (and ``one-shot tight`` with the same
  tolerance as the fast path);
* ``assembly``: the assembly alone;
* ``controller``: a whole ``QPController.compute`` call in the direction phase (target
  clamping, rotation error, feedback, assembly, solve, checks), the kinematics given, with
  the recipe's solver (and ``controller daqp`` with the ``daqp`` backend).

Usage::

    python benchmarks/bench_qp.py [--ticks 300] [--rounds 5] [--json out.json]

Targets (issue 6): warm tick median <= 60 us; whole control tick <= 100 us; warm path >= 5x
faster than the one-shot qpsolvers proxqp path.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import gc
import json
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import qpsolvers

from qpfinger.control.qp import QPController, load_recipe, make_solver, validate_recipe
from qpfinger.control.qp.synthetic import (
    ContactData,
    SyntheticFinger,
    SyntheticTick,
    apply_tick,
    tilted,
)
from qpfinger.types import ContactEstimate, Observation, Stability, TactileFrame

Loaded = tuple[SyntheticTick, ContactData]


def make_ticks(n: int) -> list[list[SyntheticTick]]:
    """Smooth trajectories: index and thumb, feasible and clamped targets."""
    trajectories = []
    for i, finger in enumerate(("index", "thumb")):
        traj = SyntheticFinger(finger, seed=40 + i).trajectory(n)
        trajectories.append(traj)
        trajectories.append(
            [dataclasses.replace(t, desired=tilted(t.normal, 1.2, 0.5)) for t in traj]
        )
    return trajectories


def observation(tick: SyntheticTick, t: float) -> Observation:
    kin = tick.kinematics
    contact = ContactEstimate(True, kin.point_E, np.eye(3), np.array([0.0, 0.0, 1.0]),
                              2.0 * tick.measured, tick.normal, 8, 2.0)  # fmt: skip
    return Observation(
        t=t, finger=kin.finger, kinematics=kin, limits=tick.limits,
        tactile=TactileFrame(t - t % (1 / 150), kin.finger, np.zeros((30, 3))),
        contact=contact, stability=Stability(0.9, 1), q_target=kin.q,
        desired_direction_W=tick.desired, normal_force_target=tick.normal_force,
        friction_estimate=tick.friction,
    )  # fmt: skip


def time_path(step: Callable[[int], object], n: int) -> list[float]:
    """Wall time of ``step(k)`` for k in range(n) [us], garbage collector off."""
    out = []
    gc.disable()
    try:
        for k in range(n):
            t0 = time.perf_counter()
            step(k)
            out.append((time.perf_counter() - t0) * 1e6)
    finally:
        gc.enable()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=300, help="ticks per trajectory")
    parser.add_argument("--rounds", type=int, default=5, help="passes over every trajectory")
    parser.add_argument("--recipe", default="qp_direction.toml")
    parser.add_argument("--json", help="write the numbers to this file")
    args = parser.parse_args(argv)

    recipe = validate_recipe(load_recipe(args.recipe))
    formulation = recipe.build()
    contact, chain = formulation.contacts[0], formulation.chains[0]
    dims: dict[str, Any] = {
        "n": formulation.variables.size, "n_eq": formulation.n_eq, "n_in": formulation.n_in,
        "box": True,
    }  # fmt: skip
    trajectories = make_ticks(args.ticks)
    datas: list[list[Loaded]] = [
        [(t, ContactData.capture(apply_tick(formulation, t, rng=np.random.default_rng(0))))
         for t in traj]
        for traj in trajectories
    ]  # fmt: skip

    def assemble(loaded: Loaded) -> Any:
        """The tick's QP: its contact data set, its chain updated, assembled."""
        tick, data = loaded
        data.restore(contact)
        chain.update(tick.kinematics, tick.limits)
        return formulation.assemble()

    tight: dict[str, Any] = {
        "eps_abs": recipe.solver_options.get("eps_abs", 1e-9), "eps_rel": 0.0,
    }  # fmt: skip

    samples: dict[str, list[float]] = {}
    iterations: dict[str, list[int]] = {"warm": [], "cold": []}
    for _ in range(args.rounds):
        for traj_data in datas:
            warm = make_solver("proxsuite_warm", **dims, options=recipe.solver_options)
            cold = make_solver("proxsuite_cold", **dims, options=recipe.solver_options)
            daqp = make_solver("qpsolvers:daqp", **dims)
            direct = make_solver("daqp", **dims)

            def tick_warm(k: int, d: list[Loaded] = traj_data, s=warm) -> None:
                iterations["warm"].append(s.solve(assemble(d[k])).iterations)

            def tick_cold(k: int, d: list[Loaded] = traj_data, s=cold) -> None:
                iterations["cold"].append(s.solve(assemble(d[k])).iterations)

            def tick_daqp(k: int, d: list[Loaded] = traj_data, s=daqp) -> None:
                s.solve(assemble(d[k]))

            def tick_direct(k: int, d: list[Loaded] = traj_data, s=direct) -> None:
                s.solve(assemble(d[k]))

            def tick_oneshot(k: int, d: list[Loaded] = traj_data, **opts: Any) -> None:
                p = assemble(d[k])
                qpsolvers.solve_qp(
                    p.P, p.q, p.G, p.h, p.A, p.b, p.lb, p.ub, solver="proxqp", **opts
                )

            def tick_assembly(k: int, d: list[Loaded] = traj_data) -> None:
                assemble(d[k])

            paths: dict[str, Callable[[int], object]] = {
                "warm": tick_warm,
                "cold": tick_cold,
                "daqp direct": tick_direct,
                "qpsolvers daqp": tick_daqp,
                "one-shot": tick_oneshot,
                "one-shot tight": functools.partial(tick_oneshot, **tight),
                "assembly": tick_assembly,
            }
            for name, step in paths.items():
                samples.setdefault(name, []).extend(time_path(step, len(traj_data)))
        # the synthetic ticks move: without the settle gate the controller runs its QP at once
        moving = dataclasses.replace(recipe, contact={**recipe.contact, "settle_speed": 0.0})
        daqp_recipe = dataclasses.replace(moving, backend="daqp", solver_options={})
        for traj in trajectories:
            obs = [observation(t, 0.003 * k) for k, t in enumerate(traj)]
            for name, r in (("controller", moving), ("controller daqp", daqp_recipe)):
                controller = QPController(r)
                controller.compute(obs[0])  # enter the direction phase

                def tick_controller(
                    k: int, c: QPController = controller, o: list[Observation] = obs
                ) -> None:
                    c.compute(o[k])

                samples.setdefault(name, []).extend(time_path(tick_controller, len(obs))[1:])

    stats = {
        name: {
            "median_us": float(np.median(v)),
            "p99_us": float(np.percentile(v, 99)),
            "min_us": float(np.min(v)),
            "n": len(v),
        }
        for name, v in samples.items()
    }
    med = {k: v["median_us"] for k, v in stats.items()}
    ratio = med["one-shot"] / med["warm"]
    ratio_solve = (med["one-shot"] - med["assembly"]) / (med["warm"] - med["assembly"])
    print(f"QP tick benchmark ({args.recipe}; {len(trajectories)} trajectories x {args.ticks} "
          f"ticks x {args.rounds} rounds; python {platform.python_version()}, "
          f"{platform.machine()})")  # fmt: skip
    print(f"{'path':<16}{'median [us]':>12}{'p99 [us]':>12}{'min [us]':>10}")
    for name, s in stats.items():
        print(f"{name:<16}{s['median_us']:>12.1f}{s['p99_us']:>12.1f}{s['min_us']:>10.1f}")
    print(f"iterations per tick: warm {np.mean(iterations['warm']):.2f}, "
          f"cold {np.mean(iterations['cold']):.2f}")  # fmt: skip
    print(f"one-shot / warm (whole QP tick): {ratio:.1f}x; solve only: {ratio_solve:.1f}x")
    checks = {
        "warm tick median <= 60 us": med["warm"] <= 60.0,
        "controller tick median <= 100 us": med["controller"] <= 100.0,
        "warm >= 5x faster than one-shot": ratio >= 5.0,
    }
    for name, ok in checks.items():
        print(f"  [{'ok' if ok else 'MISSED'}] {name}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"stats": stats, "ratio": ratio, "ratio_solve": ratio_solve,
                       "checks": checks}, fh, indent=2)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
