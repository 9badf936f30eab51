"""Stage benchmarks of the control loop: ``qpfinger bench [--json] [--quick] [--scaling] [--tsid]``.

Every stage is timed in ONE process, after a warm-up, over many calls, with the garbage
collector off during the timed calls; the numbers reported are the median and the 99th
percentile of the wall time of one call [us]. Ratios are taken between paths measured in the
same run (and, for the solvers, interleaved on the same assembled problems), so that they do
not depend on how busy the machine was.

Stages (``result["stages"]``):

* ``tactile_sensor``: one sample of the simulated uSkin (:meth:`XelaSensor.measure`, one
  contact, 30 taxels): the cost at every tactile sample (150 Hz).
* ``contact_estimation``: :meth:`ContactEstimator.estimate` of one frame (raw counts, the
  suite's default uncalibrated sensor).
* ``contact_estimation_calibrated``: the same frame through a calibration (a per-taxel map of
  the default degree 2, :class:`~qpfinger.tactile.TaxelForceMap`, its linear weights the
  sensor's inverse gains: the cost does not depend on the weights' values), forces in N.
* ``stability``: :meth:`StabilityClassifier.update` with a NEW frame (window, features,
  logistic regression).
* ``qp_assembly``: :func:`~qpfinger.control.qp.assemble` of the ``qp_direction`` recipe
  (11 variables) on smooth synthetic trajectories of the real hand model.
* ``qp_solve_fast``: the solve alone on the shipped recipe's backend (``daqp_warm``: DAQP
  warm-started from the previous working set; an alias of that backend's stage).
* ``qp_solve_proxsuite_warm``, ``qp_solve_daqp_warm``: the two warm-started backends.
* ``qp_solve_qpsolvers_proxqp``: the solve alone through ``qpsolvers.solve_problem(...,
  solver="proxqp")`` (one-shot, nothing reused; same tolerance as the fast path).
* ``qp_solve_qpsolvers_daqp``: the solve alone through ``qpsolvers`` with DAQP.
* ``qp_solve_daqp_direct``, ``qp_solve_proxsuite_cold``: the project's two cold direct
  backends (the fastest cold path is the bar of ``qp_warm_vs_fastest_cold``).
* ``tick_<part>`` (``tick_hand_update``, ``tick_tip_pose``, ``tick_estimation``,
  ``tick_stability``, ``tick_kinematics``, ``tick_observation``, ``tick_compute``): the parts of
  ``control_tick_qp``, each timed inside the same replayed ticks (their medians add up to
  about the tick's; the timers cost about 0.1 us each).
* ``control_tick_qp``: everything the loop does for the controller at a control tick where a
  new tactile frame arrived: ``HandModel.update`` (16 joints), the tip pose, contact
  estimation, the stability classifier, ``finger_kinematics`` at the estimated contact, the
  :class:`Observation` and ``QPController.compute`` (assembly + warm solve + checks), in the
  direction phase. States and frames are replayed from a closed-loop episode of the default
  suite, so the contact, the stability output and the controller's phase are the real ones.
* ``control_tick_qp_any``: the same over every direction-phase tick (control 333 Hz, tactile
  150 Hz: on about half of the ticks no frame arrives and estimation is skipped, as in the
  runner).
* ``control_tick_baseline`` (and ``_any``): the same replay with the paper's law, over the
  ticks of every phase (its cost hardly depends on the phase, and with the QP episode's
  states its own classifier-gated phase is mostly "approach").
* ``hand_model_update``: ``HandModel.update`` + ``finger_kinematics`` alone.
* ``joint_force_estimation``: what the perception chain adds per tick for the force from the
  joints: the :class:`~qpfinger.perception.MomentumObserver` update, the
  :class:`~qpfinger.perception.FrictionIdentifier` update and estimate, and the
  :class:`~qpfinger.perception.ForceFusion` of the joints' and the taxels' force, on the
  reference episode's states (its logged torques, a calibrated force along its logged true
  force); the issue-23 budget is 20 us.
* ``control_tick_in_loop``: the world's whole tick in the closed loop (``world_tick_us``:
  reading the joint state, the control loop's tick, ``set_torques``) in the timed reference
  episode, on the same ticks as
  ``control_tick_qp`` (direction phase, a new frame); ``control_tick_in_loop_any``: every
  direction-phase tick. It adds the runner's own per-tick work (monitors, fault hooks,
  torque check, the hold PD of the other fingers, ``set_torques``), the garbage collector and
  the MuJoCo steps between ticks; the ratio ``control_tick_in_loop_vs_control_tick_qp`` is
  the in-loop cost of one replayed tick. ``control_tick_loop_only``: the control loop's own
  ``tick_us`` on the same ticks (what ``qpfinger run`` and ``compare-controllers`` report).

``closed_loop_rtf``: simulated seconds per wall second of one episode of the default suite
(``index_flat_pad``, MuJoCo 1 kHz, control 333 Hz, tactile 150 Hz) with the QP controller,
the world built inside the timed call, the hand model and classifier given; the same episode
runs once untimed before (the compiled kernels loaded, the caches warm).

``control_tick_hand_qp_1`` ... ``control_tick_hand_qp_4`` and ``qp_hand_4``: the whole-hand
grasp QP with 1-4 contacts and the object (:mod:`qpfinger.experiments.hand_benchmark`); the
ratio ``control_tick_hand_qp_4_vs_1`` of the same run.

``--scaling`` adds ``result["scaling"]``: the tick with 1, 2 and 4 fingers controlled at once
(one 11-variable QP per finger vs one stacked block-diagonal QP for all; the project uses one
QP per finger) and 30 vs 120 taxels per fingertip for sensor + estimation. ``--tsid`` adds
``result["tsid"]`` (see :mod:`qpfinger.experiments.tsid_peer`).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError, NoSolutionFound, QPFingerError
from qpfinger.experiments.timing import summary, time_calls
from qpfinger.types import FINGERS, ContactPoint, Observation, Stability, TactileFrame

REFERENCE_SCENARIO = "index_flat_pad"
"""The default-suite scenario of the closed-loop stages."""
QP_RECIPE = "qp_direction.toml"
WARM_BACKENDS = ("proxsuite_warm", "daqp_warm")
"""The warm-started backends whose answers :func:`check_warm_path` checks."""
COLD_PATHS = ("qp_solve_proxsuite_cold", "qp_solve_daqp_direct", "qp_solve_qpsolvers_proxqp",
              "qp_solve_qpsolvers_daqp")  # fmt: skip
"""The cold solver paths of :func:`bench_qp` (nothing carried from the previous tick)."""
TICK_PARTS = ("hand_update", "tip_pose", "estimation", "stability", "kinematics", "observation",
              "compute")  # fmt: skip
"""The parts of ``control_tick_qp`` timed inside the replayed ticks (``tick_<part>``)."""
_BENCH_PATH = {"daqp": "daqp_direct"}
"""Stage name of a backend in :func:`bench_qp` where it differs from the backend's name."""
BASELINE_RECIPE = "paper_proportional.toml"

TARGETS: dict[str, tuple[str, str, float]] = {
    "control_tick_qp median <= 60 us": ("stages.control_tick_qp.median_us", "<=", 60.0),
    "control_tick_qp p99 <= 150 us": ("stages.control_tick_qp.p99_us", "<=", 150.0),
    "control_tick_qp <= 1.5x TSID's tick": ("tsid.timing.ours_vs_tsid", "<=", 1.5),
    "warm QP path no slower than the fastest cold path": (
        "ratios.qp_warm_vs_fastest_cold", "<=", 1.0,
    ),
    "warm QP path never infeasible where a cold solve solves": (
        "qp_problem.warm_false_infeasible", "<=", 0.0,
    ),
    "control_tick_baseline <= 0.5x control_tick_qp": (
        "ratios.control_tick_baseline_vs_qp", "<=", 0.5,
    ),
    "in-loop tick <= 1.3x the replayed tick": (
        "ratios.control_tick_in_loop_vs_control_tick_qp", "<=", 1.3,
    ),
    "closed_loop_rtf >= 20": ("closed_loop_rtf", ">=", 20.0),
    "4 contacts <= 3x the 1-contact tick": ("scaling.fingers.tick_4_vs_1", "<=", 3.0),
    "contact_estimation_calibrated median <= 20 us": (
        "stages.contact_estimation_calibrated.median_us", "<=", 20.0,
    ),
    "joint_force_estimation median <= 20 us": (
        "stages.joint_force_estimation.median_us", "<=", 20.0,
    ),
    "qp_hand_4 median <= 300 us": ("stages.qp_hand_4.median_us", "<=", 300.0),
    "control_tick_hand_qp_4 <= 3x control_tick_hand_qp_1": (
        "ratios.control_tick_hand_qp_4_vs_1", "<=", 3.0,
    ),
}  # fmt: skip
"""Targets (issue 24, the calibrated estimator's and the joint-torque force estimate's; the
whole-hand grasp QP's): name -> (path in the result, comparison, bound)."""


# -- settings and timing ----------------------------------------------------------------------
@dataclass(frozen=True)
class BenchSettings:
    """How much to measure.

    Attributes:
        samples: timed calls per micro-stage (tactile, estimation, stability) [-].
        warmup: untimed calls before them [-].
        qp_ticks: ticks per synthetic QP trajectory [-].
        qp_rounds: passes over the QP trajectories [-].
        replay_rounds: passes over the replayed closed-loop episode [-].
        episode_duration: duration of the closed-loop episode [s] (None: the scenario's).
        scaling_ticks: ticks per finger-count in the scaling study [-].
        tsid_states: random finger states of the TSID comparison [-].
        seed: random seed of the synthetic data.
    """

    samples: int = 5000
    warmup: int = 300
    qp_ticks: int = 300
    qp_rounds: int = 3
    replay_rounds: int = 4
    episode_duration: float | None = None
    scaling_ticks: int = 1500
    tsid_states: int = 200
    seed: int = 0

    @classmethod
    def quick(cls) -> BenchSettings:
        """A run of a few seconds (for tests and smoke checks; numbers are noisy)."""
        return cls(samples=150, warmup=20, qp_ticks=60, qp_rounds=1, replay_rounds=1,
                   episode_duration=1.2, scaling_ticks=80, tsid_states=100)  # fmt: skip


class _Clock:
    """Accumulates timed samples per name (for loops that time several things per item)."""

    def __init__(self) -> None:
        self.samples: dict[str, list[float]] = {}

    def add(self, name: str, us: float) -> None:
        self.samples.setdefault(name, []).append(us)

    def stats(self) -> dict[str, dict[str, float]]:
        return {k: summary(v) for k, v in self.samples.items()}


def machine_info() -> dict[str, Any]:
    """CPU, cores, Python and the versions of the numerical packages."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions: dict[str, str] = {}
    for mod, name in (("numpy", "numpy"), ("numba", "numba"), ("pinocchio", "pin"),
                      ("mujoco", "mujoco"), ("proxsuite", "proxsuite"), ("qpsolvers", "qpsolvers"),
                      ("daqp", "daqp"), ("sklearn", "scikit-learn"), ("tsid", "tsid")):  # fmt: skip
        try:
            from importlib.metadata import version

            versions[name] = version(name)
        except Exception:  # not installed, or installed without metadata
            try:
                versions[name] = str(getattr(__import__(mod), "__version__", "?"))
            except ImportError:
                versions[name] = "not installed"
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "machine": platform.machine(),
        "system": platform.system(),
        "python": platform.python_version(),
        "versions": versions,
        # other work on the machine during the run inflates every number (2 cores)
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }


# -- tactile stages -----------------------------------------------------------------------------
def _tip_pose() -> tuple[np.ndarray, np.ndarray]:
    from qpfinger.geometry import rpy_to_matrix

    return np.array([0.09, 0.04, 0.05]), rpy_to_matrix(0.3, -0.6, 1.2)


def _press(layout: Any, phi: float, s: float, f_n: float, shear: Sequence[float]) -> ContactPoint:
    """A contact on the skin at chart (phi, s) in {W} for the pose of :func:`_tip_pose`."""
    p_tip, R = _tip_pose()
    p, n = layout.surface.from_chart(np.array([phi]), np.array([s]))
    f = f_n * n[0] + np.asarray(shear, dtype=float)
    return ContactPoint(p_tip + R @ p[0], R @ n[0], R @ f, 0.0)


def dense_layout(finger: str = "index", description: Any = None) -> Any:
    """A 120-taxel layout on the same fingertip capsule (half the pitch of the 30-taxel one).

    Cylinder: 8 rings alternating 10 and 9 taxels (phi every 12 deg within +-54 deg); tip
    dome: rings at polar angles 84, 72, ..., 0 deg with 10, 9, 8, 6, 5, 3, 2, 1 taxels,
    76 + 44 = 120. Only for the scaling study (the bundled sensor has 30).
    """
    from qpfinger.tactile.taxel_layout import TaxelLayout, taxel_frames

    base = TaxelLayout.load(finger, description=description)
    surf = base.surface
    assert surf is not None
    deg = math.pi / 180.0
    r, L = surf.radius, surf.half_length
    s0, _ = surf.s_cylinder
    ten = [-54.0 + 12.0 * i for i in range(10)]
    nine = [-48.0 + 12.0 * i for i in range(9)]
    band = 2.0 * L / 8.0
    rows: list[tuple[float, list[float]]] = []
    for i in range(8):
        rows.append((s0 + 2.0 * L - band * (i + 0.5), ten if i % 2 == 0 else nine))
    for polar, count in ((84, 10), (72, 9), (60, 8), (48, 6), (36, 5), (24, 3), (12, 2), (0, 1)):
        cols = [0.0] if count == 1 else list(np.linspace(-54.0, 54.0, count))
        rows.append((r * polar * deg, cols))
    phi = np.array([c * deg for _, cols in rows for c in cols])
    s = np.array([sv for sv, cols in rows for _ in cols])
    pos, n = surf.from_chart(phi, s)
    return TaxelLayout(finger, pos, taxel_frames(n), surf)


def bench_tactile(settings: BenchSettings, layout: Any = None) -> dict[str, dict[str, float]]:
    """``tactile_sensor`` and ``contact_estimation`` for one fingertip layout."""
    from qpfinger.tactile import ContactEstimator, TactileSensorSettings, TaxelLayout, XelaSensor

    layout = layout or TaxelLayout.load("index")
    sensor = XelaSensor(layout, TactileSensorSettings(seed=settings.seed))
    estimator = ContactEstimator.from_sensor(sensor, calibrated=False)
    p_tip, R = _tip_pose()
    contacts = [_press(layout, 0.2, 0.025, 1.0, (0.0, 0.1, 0.2))]
    period = 1.0 / 150.0

    def sample(k: int) -> object:
        return sensor.measure(k * period, contacts, p_tip, R)

    out = {"tactile_sensor": summary(time_calls(sample, settings.samples, settings.warmup))}
    frame = sensor.measure(1.0, contacts, p_tip, R)
    if not estimator.estimate(frame, R).valid:  # pragma: no cover - a broken sensor model
        raise QPFingerError("benchmark frame gave an invalid contact estimate")
    out["contact_estimation"] = summary(
        time_calls(lambda k: estimator.estimate(frame, R), settings.samples, settings.warmup)
    )
    from qpfinger.tactile.taxel_force_map import TaxelForceMap, n_features

    degree, scale = 2, 1000.0
    weights = np.zeros((layout.n_taxels, 3, n_features(degree)))
    weights[:, :, 1:4] = np.linalg.inv(sensor.gain_matrices) * scale
    calibrated = ContactEstimator(
        layout, force_map=TaxelForceMap(layout.finger, weights, degree, scale)
    )
    if not calibrated.estimate(frame, R).valid:  # pragma: no cover - a broken force map
        raise QPFingerError("benchmark frame gave an invalid calibrated contact estimate")
    out["contact_estimation_calibrated"] = summary(
        time_calls(lambda k: calibrated.estimate(frame, R), settings.samples, settings.warmup)
    )
    return out


def _stability_stream(n: int, seed: int) -> list[TactileFrame]:
    """Frames of the index fingertip that press, load, slide and release (150 Hz)."""
    from qpfinger.tactile import TactileSensorSettings, TaxelLayout, XelaSensor

    layout = TaxelLayout.load("index")
    sensor = XelaSensor(layout, TactileSensorSettings(seed=seed + 3))
    p_tip, R = _tip_pose()
    frames = []
    for i in range(n):
        phase = (i % 150) / 150.0
        cs: list[ContactPoint] = []
        if phase <= 0.85:
            s = 0.02 + 0.01 * max(0.0, phase - 0.5)
            cs = [_press(layout, 0.1, s, 0.3 + 1.5 * phase, (0.0, 0.1 * phase, 0.3 * phase))]
        frames.append(sensor.measure(i / 150.0, cs, p_tip, R))
    return frames


def bench_stability(settings: BenchSettings) -> dict[str, float]:
    """``stability``: one classifier update with a new frame."""
    from qpfinger.stability import StabilityClassifier

    frames = _stability_stream(settings.samples + settings.warmup, settings.seed)
    clf = StabilityClassifier.default("index")

    def update(k: int) -> object:
        fr = frames[k % len(frames)]
        return clf.update(fr, fr.received)

    for k in range(settings.warmup):
        update(k)
    return summary(time_calls(lambda k: update(k + settings.warmup), settings.samples))


# -- QP stages ------------------------------------------------------------------------------------
def _qp_trajectories(settings: BenchSettings) -> list[list[Any]]:
    """Smooth synthetic ticks: index and thumb, targets inside and outside the cone."""
    from qpfinger.control.qp.synthetic import SyntheticFinger, tilted

    out = []
    for i, finger in enumerate(("index", "thumb")):
        traj = SyntheticFinger(finger, seed=40 + i + settings.seed).trajectory(settings.qp_ticks)
        out.append(traj)
        out.append([replace(t, desired=tilted(t.normal, 1.2, 0.5)) for t in traj])
    return out


def bench_qp(settings: BenchSettings) -> tuple[dict[str, dict[str, float]], dict[str, Any]]:
    """The QP stages, the solvers interleaved on the same assembled problems.

    Returns:
        (stages, extras) with extras the mean iteration counts and the problem size.
    """
    from qpfinger.control.qp import load_recipe, make_solver, validate_recipe
    from qpfinger.control.qp.synthetic import apply_tick

    recipe = validate_recipe(load_recipe(QP_RECIPE))
    formulation = recipe.build()
    chain = formulation.chains[0]
    nx = formulation.variables.size
    dims: dict[str, Any] = {
        "n": nx, "n_eq": formulation.n_eq, "n_in": formulation.n_in, "box": True,
    }  # fmt: skip
    trajectories = _qp_trajectories(settings)
    clock = _Clock()
    iterations: dict[str, list[int]] = {}
    failures: dict[str, int] = {}
    perf = time.perf_counter_ns
    for rnd in range(settings.qp_rounds + 1):  # round 0: warm-up
        for traj in trajectories:
            paths = {
                "qp_solve_proxsuite_warm": make_solver("proxsuite_warm", **dims),
                "qp_solve_proxsuite_cold": make_solver("proxsuite_cold", **dims),
                "qp_solve_daqp_direct": make_solver("daqp", **dims),
                "qp_solve_daqp_warm": make_solver("daqp_warm", **dims),
                "qp_solve_qpsolvers_proxqp": make_solver("qpsolvers:proxqp", **dims),
                "qp_solve_qpsolvers_daqp": make_solver("qpsolvers:daqp", **dims),
            }  # fmt: skip
            gc.disable()
            try:
                for tick in traj:
                    # the contact's data as the controller would set it (not timed)
                    apply_tick(formulation, tick, rng=np.random.default_rng(settings.seed),
                               update_chain=False)  # fmt: skip
                    t0 = perf()
                    chain.update(tick.kinematics, tick.limits)
                    problem = formulation.assemble()
                    t1 = perf()
                    if rnd:
                        clock.add("qp_assembly", (t1 - t0) * 1e-3)
                    for name, solver in paths.items():
                        t0 = perf()
                        try:
                            sol = solver.solve(problem)
                        except NoSolutionFound:
                            failures[name] = failures.get(name, 0) + 1
                            continue
                        t1 = perf()
                        if rnd:
                            clock.add(name, (t1 - t0) * 1e-3)
                            iterations.setdefault(name, []).append(sol.iterations)
            finally:
                gc.enable()
    stats = clock.stats()
    # the shipped recipe's backend, under the name the targets use
    stats["qp_solve_fast"] = stats[f"qp_solve_{_BENCH_PATH.get(recipe.backend, recipe.backend)}"]
    extras = {
        "variables": nx,
        "equalities": formulation.n_eq,
        "inequalities": formulation.n_in,
        "bounds": nx,
        "fast_backend": recipe.backend,
        "iterations_mean": {
            k.removeprefix("qp_solve_"): round(float(np.mean(v)), 2) for k, v in iterations.items()
        },
        "failures": failures,
        "warm_path": check_warm_path(settings),
    }
    return stats, extras


def _stress_ticks(n: int) -> list[Any]:
    """Independent random ticks of the index and the thumb, alternating (each a cold-like
    jump for a warm start), with normal-force targets up to 4 N and desired directions up to
    3 rad off the normal, drawn like those of ``tests/test_qp_solvers.py``'s cone and
    torque-limit test (seed 7)."""
    from qpfinger.control.qp.synthetic import SyntheticFinger

    rng = np.random.default_rng(7)
    fingers = [SyntheticFinger(f, seed=200 + i) for i, f in enumerate(("index", "thumb"))]
    return [
        (fingers[k % 2].tick(normal_force=float(rng.uniform(0.1, 4.0)),
                             desired_tilt=float(rng.uniform(0.0, 3.0))), rng)
        for k in range(n)
    ]  # fmt: skip


def check_warm_path(settings: BenchSettings) -> dict[str, Any]:
    """The warm paths' answers against two cold solvers on the bench's problems: its smooth
    trajectories (as the timed stages solve them) and 200 independent random stress ticks.

    For each warm backend (``proxsuite_warm`` with the recipe's options, ``daqp_warm``) and
    each set: ``problems``, ``warm_failures`` (NoSolutionFound), ``false_infeasible`` (of
    those, the problems a cold DAQP or a cold proxsuite solves), ``false_infeasible_rate``,
    ``cold_retries`` (warm attempts that failed and were solved again cold within the same
    call; ``false_infeasible`` counts what is left after them), ``cold_infeasible`` (neither
    cold solver solves) and ``max_abs_dx`` (the largest difference from DAQP's solution).
    """
    from qpfinger.control.qp import load_recipe, make_solver, validate_recipe
    from qpfinger.control.qp.solvers import PROXSUITE_OPTIONS
    from qpfinger.control.qp.synthetic import apply_tick

    recipe = validate_recipe(load_recipe(QP_RECIPE))
    formulation = recipe.build()
    dims: dict[str, Any] = {
        "n": formulation.variables.size, "n_eq": formulation.n_eq, "n_in": formulation.n_in,
        "box": True,
    }  # fmt: skip
    prox_options = {k: v for k, v in recipe.solver_options.items() if k in PROXSUITE_OPTIONS}
    options: dict[str, dict[str, Any]] = {"proxsuite_warm": prox_options, "daqp_warm": {}}
    out: dict[str, Any] = {}
    for backend in WARM_BACKENDS:
        out[backend] = {}
        smooth = [[(t, np.random.default_rng(settings.seed)) for t in traj]
                  for traj in _qp_trajectories(settings)]  # fmt: skip
        for label, sets in (("trajectories", smooth), ("stress", [_stress_ticks(200)])):
            counts = {"problems": 0, "warm_failures": 0, "false_infeasible": 0,
                      "cold_retries": 0, "cold_infeasible": 0}  # fmt: skip
            max_dx = 0.0
            for ticks in sets:
                warm = make_solver(backend, **dims, options=options[backend])
                refs = [make_solver("daqp", **dims),
                        make_solver("proxsuite_cold", **dims, options=prox_options)]  # fmt: skip
                for tick, rng in ticks:
                    apply_tick(formulation, tick, rng=rng)
                    problem = formulation.assemble()
                    counts["problems"] += 1
                    x_refs: list[np.ndarray | None] = []
                    for ref in refs:
                        try:
                            x_refs.append(ref.solve(problem).x)
                        except NoSolutionFound:
                            x_refs.append(None)
                    solvable = any(x is not None for x in x_refs)
                    counts["cold_infeasible"] += not solvable
                    try:
                        x = warm.solve(problem).x
                    except NoSolutionFound:
                        counts["warm_failures"] += 1
                        counts["false_infeasible"] += solvable
                        continue
                    if x_refs[0] is not None:
                        max_dx = max(max_dx, float(np.abs(x - x_refs[0]).max()))
                counts["cold_retries"] += int(getattr(warm, "cold_retries", 0))
            out[backend][label] = {**counts, "false_infeasible_rate": counts["false_infeasible"]
                                   / max(counts["problems"], 1), "max_abs_dx": max_dx}  # fmt: skip
    return out


# -- the closed loop ------------------------------------------------------------------------------
@dataclass
class EpisodeReplay:
    """What a closed-loop episode gives the control-tick benchmarks.

    Attributes:
        scenario: the scenario that was run.
        log: its :class:`~qpfinger.simulation.episode_log.EpisodeLog` (with frames).
        wall_s: wall time of ``run_episode`` [s].
    """

    scenario: Any
    log: Any
    wall_s: float

    @property
    def rtf(self) -> float:
        """Simulated seconds per wall second."""
        return float(self.scenario.duration) / self.wall_s


def run_reference_episode(settings: BenchSettings, hand: Any = None) -> EpisodeReplay:
    """One episode of :data:`REFERENCE_SCENARIO` with the QP controller, timed.

    The same episode runs once untimed first (the warm-up of every other stage): the
    compiled kernels are loaded (or, on a new install, compiled) and the caches are warm.
    """
    from qpfinger.control.factory import build_controller
    from qpfinger.hand import HandModel
    from qpfinger.scenario import default_suite_path, load_suite
    from qpfinger.simulation.runner import run_episode
    from qpfinger.stability import StabilityClassifier

    scenario = load_suite(default_suite_path()).get(REFERENCE_SCENARIO)
    if settings.episode_duration is not None:
        scenario = scenario.model_copy(update={"duration": settings.episode_duration})
    hand = hand or HandModel()
    stability = StabilityClassifier.default(scenario.finger)
    controller = build_controller(QP_RECIPE)
    run_episode(scenario, controller, hand=hand, stability=stability)  # warm-up
    controller = build_controller(QP_RECIPE)
    t0 = time.perf_counter()
    log = run_episode(scenario, controller, hand=hand, stability=stability, record_frames=True)
    wall = time.perf_counter() - t0
    return EpisodeReplay(scenario, log, wall)


def _replay_ticks(
    replay: EpisodeReplay, recipe: str, rounds: int, hand: Any, direction_only: bool = True
) -> tuple[dict[str, list[float]], dict[str, Any]]:
    """Replay the episode's states and frames through the loop's per-tick work.

    Args:
        replay: the recorded episode.
        recipe: the formulation to run.
        rounds: timed passes over the episode (one untimed pass first).
        hand: the controller's hand model.
        direction_only: keep only the ticks the controller spent in the direction phase.

    Returns:
        ({"new_frame": [...], "any": [...], "model": [...]} tick times [us], counts of ticks
        per phase).
    """
    from qpfinger.control.factory import build_controller
    from qpfinger.simulation.runner import sensor_settings
    from qpfinger.simulation.scenario_world import build_episode
    from qpfinger.stability import StabilityClassifier
    from qpfinger.tactile import ContactEstimator, TaxelLayout, XelaSensor

    scenario, log = replay.scenario, replay.log
    finger = scenario.finger
    fs = hand.description.finger_slice(finger)
    setup = build_episode(scenario, hand)
    layout = TaxelLayout.load(finger, description=hand.description)
    sensor = XelaSensor(layout, sensor_settings(scenario))
    estimator = ContactEstimator.from_sensor(sensor, calibrated=scenario.sensor.calibrated)
    latency = sensor.settings.latency_s
    frames = [TactileFrame(ts, finger, np.asarray(c, dtype=float), ts + latency)
              for ts, c in log.meta["frames"]]  # fmt: skip
    received = np.array([f.received for f in frames])
    t_log = np.asarray(log["t"])
    latest = np.searchsorted(received, t_log + 1e-9, side="right") - 1  # -1: none yet
    f_d_meta = log.meta.get("desired_direction_W")
    f_d = None if f_d_meta is None else np.asarray(f_d_meta, dtype=float)
    limits = hand.limits(finger)
    pad_E = setup.contact_point_E
    q16s, v16s = [], []
    for k in range(len(t_log)):
        q16 = setup.q_hold.copy()
        v16 = np.zeros(16)
        q16[fs] = log["q"][k]
        v16[fs] = log["v"][k]
        q16s.append(q16)
        v16s.append(v16)
    controller = build_controller(recipe)
    stability = StabilityClassifier.default(finger)
    times: dict[str, list[float]] = {"new_frame": [], "any": [], "model": []}
    phases = {"approach": 0, "direction": 0, "fallback": 0}
    perf = time.perf_counter_ns
    mu = scenario.friction_estimate
    f_n = scenario.target.normal_force
    for rnd in range(rounds + 1):  # round 0: warm-up
        controller.reset()
        stability.reset()
        contact = None
        stab = Stability(0.0, 0, "no frame yet")
        frame: TactileFrame | None = None
        f_d_now: np.ndarray | None = None  # fixed at the first stable valid contact
        gc.disable()
        try:
            for k in range(len(t_log)):
                t = float(t_log[k])
                j = int(latest[k])
                new = j >= 0 and (frame is None or frames[j] is not frame)
                t0 = perf()
                hand.update(q16s[k], v16s[k])
                t1 = perf()
                ta = tb = tc = t1
                if new:
                    frame = frames[j]
                    _, R_WE = hand.tip_pose(finger)
                    ta = perf()
                    contact = estimator.estimate(frame, R_WE)
                    tb = perf()
                    stab = stability.update(frame, t)
                    tc = perf()
                valid = contact is not None and contact.valid
                point_E = contact.position_E if (contact is not None and valid) else pad_E
                if f_d_now is None and valid and stab.y == 1:
                    f_d_now = f_d
                t2 = perf()
                kin = hand.finger_kinematics(finger, point_E)
                t3 = perf()
                obs = Observation(
                    t=t, finger=finger, kinematics=kin, limits=limits, tactile=frame,
                    contact=contact, stability=stab, q_target=setup.q_target,
                    desired_direction_W=f_d_now,
                    normal_force_target=f_n, friction_estimate=mu,
                )  # fmt: skip
                t3b = perf()
                cmd = controller.compute(obs)
                t4 = perf()
                phase = str(cmd.info.get("phase", "approach"))
                if rnd:
                    phases[phase] = phases.get(phase, 0) + 1
                    if phase == "direction" or not direction_only:
                        us = (t4 - t0) * 1e-3
                        times["any"].append(us)
                        if new:
                            times["new_frame"].append(us)
                            for part, dt in (("hand_update", t1 - t0), ("tip_pose", ta - t1),
                                             ("estimation", tb - ta), ("stability", tc - tb),
                                             ("kinematics", t3 - t2),
                                             ("observation", (t2 - tc) + (t3b - t3)),
                                             ("compute", t4 - t3b)):  # fmt: skip
                                times.setdefault(f"tick_{part}", []).append(dt * 1e-3)
                        times["model"].append(((t1 - t0) + (t3 - t2)) * 1e-3)
        finally:
            gc.enable()
    return times, {"ticks_per_round": len(t_log), "phases": phases}


def in_loop_ticks(replay: EpisodeReplay) -> dict[str, dict[str, float]]:
    """``control_tick_in_loop``: the world's whole tick (``world_tick_us``) of the timed
    reference episode, on the ticks ``control_tick_qp`` replays: the direction
    phase, a new tactile frame arrived; ``control_tick_in_loop_any``: every direction-phase
    tick. The runner's tick also holds the sensor and model monitors, the fault hooks, the
    torque check, the hold PD of the other fingers and ``set_torques``, and it runs between
    MuJoCo steps with the garbage collector on (docs/benchmarks.md measures each part)."""
    from qpfinger.simulation.episode_log import PHASES

    log = replay.log
    t = np.asarray(log["t"])
    latency = replay.scenario.sensor.latency_s
    received = np.sort([ts + latency for ts, _ in log.meta["frames"]])
    # a frame is new at the first tick at or after its arrival
    arrived = np.searchsorted(received, t + 1e-9, side="right")
    new = np.diff(np.concatenate([[0], arrived])) > 0
    direction = np.asarray(log["phase"]) == PHASES["direction"]
    # the world's whole tick (joint state, the loop's tick, set_torques): the span of before
    tick = np.asarray(log["world_tick_us"] if "world_tick_us" in log.series else log["tick_us"])
    loop_only = np.asarray(log["tick_us"])
    return {
        "control_tick_in_loop": summary(tick[direction & new]),
        "control_tick_in_loop_any": summary(tick[direction]),
        "control_tick_loop_only": summary(loop_only[direction & new]),
    }


def bench_joint_force(
    settings: BenchSettings, replay: EpisodeReplay, hand: Any
) -> dict[str, float]:
    """``joint_force_estimation``: observer + friction identification + fusion per tick."""
    from qpfinger.perception import ForceFusion, FrictionIdentifier, MomentumObserver
    from qpfinger.perception.friction_identifier import joint_torque_uncertainty

    log = replay.log
    finger = replay.scenario.finger
    fs = hand.description.finger_slice(finger)
    damping = hand.model.damping[hand.idx_v[fs]]
    t_log = np.asarray(log["t"])
    q16 = hand.neutral()
    kins = []
    for k in range(len(t_log)):
        q16[fs] = log["q"][k]
        v16 = np.zeros(16)
        v16[fs] = log["v"][k]
        hand.update(q16, v16)
        kins.append(hand.finger_kinematics(finger, np.array([0.0, 0.0, 0.012])))
    taus = np.asarray(log["tau"])
    f_true = np.nan_to_num(np.asarray(log["f_true_W"]))
    touching = np.asarray(log["in_contact"]) > 0.5
    obs, fric, fusion = MomentumObserver(damping), FrictionIdentifier(len(damping)), ForceFusion()
    cache: dict[str, Any] = {"of": None}
    normal = np.array([0.0, 0.0, 1.0])
    n = len(t_log)

    def tick(k: int) -> object:
        i = k % n
        if i == 0:
            obs.reset()
            fric.reset()
        kin = kins[i]
        r = obs.update(float(t_log[i]), kin, taus[i - 1] if i else None)
        fric.update(float(t_log[i]), kin.v, obs.impulse_rate, not touching[i])
        est = fric.estimate()
        if touching[i]:
            if est is not cache["of"]:  # as the chain: again only when the estimate changes
                cache.update(of=est, u=joint_torque_uncertainty(est, len(damping), 0.002, 0.01))
            sigma, offset = cache["u"]
            fusion.fuse(kin.J_v, r - offset, sigma, f_true[i], 0.2, normal)
        return est

    return summary(time_calls(tick, max(settings.samples, n), warmup=n))


def bench_control_ticks(
    settings: BenchSettings, replay: EpisodeReplay, hand: Any
) -> tuple[dict[str, dict[str, float]], dict[str, Any]]:
    """``control_tick_qp``, ``control_tick_baseline`` (and their ``_any`` variants)."""
    stages: dict[str, dict[str, float]] = {}
    info: dict[str, Any] = {}
    for name, recipe in (("qp", QP_RECIPE), ("baseline", BASELINE_RECIPE)):
        # the QP runs only in the direction phase; the paper's law costs the same in both
        times, counts = _replay_ticks(replay, recipe, settings.replay_rounds, hand,
                                      direction_only=name == "qp")  # fmt: skip
        stages[f"control_tick_{name}"] = summary(times["new_frame"])
        stages[f"control_tick_{name}_any"] = summary(times["any"])
        if name == "qp":
            stages["hand_model_update"] = summary(times["model"])
            for part in TICK_PARTS:
                stages[f"tick_{part}"] = summary(times[f"tick_{part}"])
        info[name] = counts
    return stages, info


# -- scaling ---------------------------------------------------------------------------------------
FINGER_SETS: dict[int, tuple[str, ...]] = {
    1: ("index",),
    2: ("index", "middle"),
    4: ("index", "middle", "ring", "thumb"),
}


def _finger_ticks(n_ticks: int, seed: int) -> dict[str, list[Any]]:
    """Smooth synthetic ticks of every finger, the contact on its taxel pad (the azimuth of the
    pad's normal), so that every fingertip's simulated sensor sees its contact."""
    from qpfinger.control.qp.synthetic import SyntheticFinger
    from qpfinger.tactile import TaxelLayout

    out = {}
    for i, f in enumerate(FINGERS):
        _, n = TaxelLayout.load(f).pad_centre()
        out[f] = SyntheticFinger(f, seed=seed + 7 * i).trajectory(
            n_ticks, azimuth=math.atan2(float(n[1]), float(n[0]))
        )
    return out


def bench_scaling_fingers(settings: BenchSettings, hand: Any) -> dict[str, Any]:
    """The tick with 1, 2, 4 fingers: per-finger QPs vs one stacked QP, and whole ticks.

    * ``qp_per_finger``: HandModel.update + per finger (finger_kinematics + assemble + warm
      solve of its 11-variable QP);
    * ``qp_stacked``: HandModel.update + per finger (finger_kinematics + chain update) + the
      assembly and one warm solve of ONE formulation of the N fingers (N chains, N contacts,
      11N variables: :class:`~qpfinger.control.qp.Formulation` with several chains);
    * ``per_finger_qp``: the whole tick as the loop would run it for N fingers at once, every
      fingertip with a new frame: HandModel.update + per finger (tip pose, estimation,
      stability, finger_kinematics, ``QPController.compute``). The frames are synthetic
      presses, which the classifier does not always call stable: its output is computed
      (and timed) but the observation says stable, so that every finger runs its QP.
    """
    from qpfinger.control.qp import Formulation, QPController, load_recipe, validate_recipe
    from qpfinger.control.qp.synthetic import apply_tick
    from qpfinger.stability import StabilityClassifier
    from qpfinger.tactile import ContactEstimator, TactileSensorSettings, TaxelLayout, XelaSensor

    n = settings.scaling_ticks
    ticks = _finger_ticks(n, settings.seed)
    recipe = validate_recipe(load_recipe(QP_RECIPE))
    slices = {f: hand.description.finger_slice(f) for f in FINGERS}
    q16 = np.zeros((n, 16))
    v16 = np.zeros((n, 16))
    for f in FINGERS:
        for k, tk in enumerate(ticks[f]):
            q16[k, slices[f]] = tk.kinematics.q
            v16[k, slices[f]] = tk.kinematics.v
    out: dict[str, Any] = {"qp_per_finger": {}, "qp_stacked": {}, "per_finger_qp": {}}
    perf = time.perf_counter_ns

    def load(formulation: Formulation, f: str, k: int) -> None:
        """Finger f's tick k into its contact (the data a controller would set; not timed)."""
        apply_tick(formulation, ticks[f][k], contact=f, rng=np.random.default_rng(settings.seed),
                   update_chain=False)  # fmt: skip

    # (1) and (2): the QP part, one formulation per finger vs one formulation of all of them
    for count, fingers in FINGER_SETS.items():
        single = {f: recipe.build(chains=[(f, 4)]) for f in fingers}
        together = recipe.build(chains=[(f, 4) for f in fingers])
        separate = {f: single[f].make_solver(recipe.backend, recipe.solver_options)
                    for f in fingers}  # fmt: skip
        stacked = together.make_solver(recipe.backend, recipe.solver_options)
        tau = {f: together.variables.slice(f"tau:{f}") for f in fingers}
        tau1 = single[fingers[0]].variables.slice(f"tau:{fingers[0]}")
        sep_t: list[float] = []
        stk_t: list[float] = []
        max_dx = 0.0
        gc.disable()
        try:
            for rnd in range(2):
                for k in range(n):
                    for f in fingers:
                        load(single[f], f, k)
                        load(together, f, k)
                    # one formulation per finger
                    t0 = perf()
                    hand.update(q16[k], v16[k])
                    xs = []
                    for f in fingers:
                        tk = ticks[f][k]
                        kin = hand.finger_kinematics(f, tk.kinematics.point_E)
                        single[f].chains[0].update(kin, tk.limits)
                        xs.append(separate[f].solve(single[f].assemble()).x)
                    t1 = perf()
                    # one formulation of every finger
                    hand.update(q16[k], v16[k])
                    for f in fingers:
                        tk = ticks[f][k]
                        kin = hand.finger_kinematics(f, tk.kinematics.point_E)
                        together.chain(f).update(kin, tk.limits)
                    xk = stacked.solve(together.assemble()).x
                    t2 = perf()
                    if rnd:
                        sep_t.append((t1 - t0) * 1e-3)
                        stk_t.append((t2 - t1) * 1e-3)
                        for f, a in zip(fingers, xs, strict=True):
                            max_dx = max(max_dx, float(np.abs(a[tau1] - xk[tau[f]]).max()))
        finally:
            gc.enable()
        out["qp_per_finger"][str(count)] = summary(sep_t)
        out["qp_stacked"][str(count)] = summary(stk_t)
        out["qp_stacked"][str(count)]["max_tau_difference_Nm"] = max_dx

    # (3): whole ticks, one QPController per finger
    for count, fingers in FINGER_SETS.items():
        per: dict[str, Any] = {}
        for i, f in enumerate(fingers):
            tl = TaxelLayout.load(f, description=hand.description)
            sensor = XelaSensor(tl, TactileSensorSettings(seed=settings.seed + i))
            est = ContactEstimator.from_sensor(sensor, calibrated=False)
            frames = []
            for k, tk in enumerate(ticks[f]):
                kin = tk.kinematics
                force = tk.normal_force * tk.measured / float(tk.measured @ tk.normal)
                cp = ContactPoint(kin.p_point, tk.normal, force, 0.0)
                frames.append(sensor.measure(k / 150.0, [cp], kin.p_tip, kin.R_WE))
            per[f] = (est, StabilityClassifier.default(f), QPController(recipe), frames)
        samples: list[float] = []
        stable = 0
        total = 0
        gc.disable()
        try:
            for rnd in range(2):
                for f in fingers:
                    per[f][1].reset()
                    per[f][2].reset()
                for k in range(n):
                    t_k = k / 150.0 + 0.005
                    t0 = perf()
                    hand.update(q16[k], v16[k])
                    for f in fingers:
                        est, clf, ctrl, frames = per[f]
                        tk = ticks[f][k]
                        frame = frames[k]
                        _, R_WE = hand.tip_pose(f)
                        contact = est.estimate(frame, R_WE)
                        stab = clf.update(frame, t_k)
                        if stab.y != 1:  # synthetic frames: run every finger's QP anyway
                            stab = Stability(0.9, 1)
                        point = contact.position_E if contact.valid else tk.kinematics.point_E
                        kin = hand.finger_kinematics(f, point)
                        obs = Observation(
                            t=t_k, finger=f, kinematics=kin, limits=tk.limits, tactile=frame,
                            contact=contact, stability=stab, q_target=kin.q,
                            desired_direction_W=tk.desired, normal_force_target=tk.normal_force,
                            friction_estimate=tk.friction,
                        )  # fmt: skip
                        cmd = ctrl.compute(obs)
                        if rnd:
                            total += 1
                            stable += cmd.info.get("phase") == "direction"
                    t1 = perf()
                    if rnd:
                        samples.append((t1 - t0) * 1e-3)
        finally:
            gc.enable()
        s = summary(samples)
        s["direction_phase_share"] = round(stable / max(total, 1), 3)
        out["per_finger_qp"][str(count)] = s
    out["project_uses"] = "per_finger_qp"
    # the grasp's question: 4 contacts against 1, whole ticks and the stacked QP
    pf, st = out["per_finger_qp"], out["qp_stacked"]
    out["tick_4_vs_1"] = round(pf["4"]["median_us"] / pf["1"]["median_us"], 2)
    out["qp_stacked_4_vs_1"] = round(st["4"]["median_us"] / st["1"]["median_us"], 2)
    return out


def bench_scaling_taxels(settings: BenchSettings) -> dict[str, Any]:
    """Sensor sample + contact estimation with 30 and 120 taxels per fingertip."""
    from qpfinger.tactile import TaxelLayout

    out: dict[str, Any] = {}
    for label, layout in (("30", TaxelLayout.load("index")), ("120", dense_layout("index"))):
        r = bench_tactile(settings, layout)
        out[label] = {
            "tactile_sensor": r["tactile_sensor"],
            "contact_estimation": r["contact_estimation"],
            "sensor_plus_estimation_median_us": round(
                r["tactile_sensor"]["median_us"] + r["contact_estimation"]["median_us"], 2
            ),
        }
    return out


# -- profile ---------------------------------------------------------------------------------------
def profile_control_tick(settings: BenchSettings, interval: float = 1e-4) -> str:
    """pyinstrument profiles (text) of the replayed ``control_tick_qp`` loop and of the
    reference episode in the closed loop.

    Raises:
        MissingDependencyError: pyinstrument is not installed (it is in the ``dev`` extra).
    """
    try:
        from pyinstrument import Profiler
    except ImportError as exc:
        from qpfinger.experiments.tsid_peer import MissingDependencyError

        raise MissingDependencyError("pyinstrument", "the profile", "dev") from exc
    from qpfinger.control.factory import build_controller
    from qpfinger.hand import HandModel
    from qpfinger.simulation.runner import run_episode
    from qpfinger.stability import StabilityClassifier

    hand = HandModel()
    replay = run_reference_episode(settings, hand)
    profiler = Profiler(interval=interval)
    profiler.start()
    _replay_ticks(replay, QP_RECIPE, max(1, settings.replay_rounds), hand)
    profiler.stop()
    out = ["# control_tick_qp (the replayed ticks)",
           str(profiler.output_text(unicode=False, color=False, show_all=False))]  # fmt: skip
    # the same episode in the closed loop: the runner's tick among the physics
    stability = StabilityClassifier.default(replay.scenario.finger)
    profiler = Profiler(interval=interval)
    profiler.start()
    run_episode(replay.scenario, build_controller(QP_RECIPE), hand=hand, stability=stability)
    profiler.stop()
    out += ["# the closed-loop episode (closed_loop_rtf, control_tick_in_loop)",
            str(profiler.output_text(unicode=False, color=False, show_all=False))]  # fmt: skip
    return "\n".join(out)


# -- the whole run ---------------------------------------------------------------------------------
def _lookup(result: dict[str, Any], path: str) -> float | None:
    node: Any = result
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return float(node) if isinstance(node, int | float) else None


def check_targets(result: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each target with its measured value and whether it is met (None: not run)."""
    out: dict[str, dict[str, Any]] = {}
    for name, (path, op, bound) in TARGETS.items():
        value = _lookup(result, path)
        met = None if value is None else (value <= bound if op == "<=" else value >= bound)
        out[name] = {"value": value, "met": met}
    return out


def run_benchmarks(
    settings: BenchSettings | None = None,
    scaling: bool = False,
    tsid: bool = False,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every stage; optionally the scaling study and the TSID comparison.

    Returns:
        ``{"machine", "settings", "stages", "ratios", "closed_loop_rtf", "qp_problem",
        "episode", ["scaling"], ["tsid"], "targets"}`` (times in us).

    Raises:
        MissingDependencyError: ``tsid`` requested and TSID is not installed.
    """
    from qpfinger.hand import HandModel

    settings = settings or BenchSettings()
    say = progress or (lambda _msg: None)
    if tsid:  # fail before the long part
        from qpfinger.experiments.tsid_peer import import_tsid

        import_tsid()
    result: dict[str, Any] = {"machine": machine_info(), "settings": vars(settings).copy()}
    stages: dict[str, dict[str, float]] = {}
    say("tactile sensor and contact estimation")
    stages.update(bench_tactile(settings))
    say("stability classifier")
    stages["stability"] = bench_stability(settings)
    say("QP assembly and solvers")
    qp_stages, qp_extra = bench_qp(settings)
    stages.update(qp_stages)
    hand = HandModel()
    say("closed-loop episode")
    replay = run_reference_episode(settings, hand)
    say("control ticks (replay)")
    tick_stages, tick_info = bench_control_ticks(settings, replay, hand)
    stages.update(tick_stages)
    stages.update(in_loop_ticks(replay))
    stages["joint_force_estimation"] = bench_joint_force(settings, replay, hand)
    say("whole-hand grasp QP (1-4 contacts)")
    from qpfinger.experiments.hand_benchmark import bench_hand_qp

    stages.update(bench_hand_qp(settings.qp_ticks, hand, settings.seed))
    order = ["tactile_sensor", "contact_estimation", "contact_estimation_calibrated",
             "stability", "qp_assembly", "qp_solve_fast",
             "qp_solve_qpsolvers_proxqp", "qp_solve_qpsolvers_daqp", "control_tick_qp",
             "control_tick_baseline"]  # fmt: skip
    result["stages"] = {k: stages[k] for k in order} | {
        k: v for k, v in stages.items() if k not in order
    }
    fast = stages["qp_solve_fast"]["median_us"]
    fastest_cold = min(stages[k]["median_us"] for k in COLD_PATHS)
    result["ratios"] = {
        "qp_warm_vs_fastest_cold": round(fast / fastest_cold, 2),
        "qp_fast_vs_qpsolvers_proxqp": round(stages["qp_solve_qpsolvers_proxqp"]["median_us"]
                                             / fast, 2),
        "qp_fast_plus_assembly_vs_qpsolvers_proxqp_plus_assembly": round(
            (stages["qp_solve_qpsolvers_proxqp"]["median_us"]
             + stages["qp_assembly"]["median_us"])
            / (fast + stages["qp_assembly"]["median_us"]), 2),
        "qp_fast_vs_qpsolvers_daqp": round(stages["qp_solve_qpsolvers_daqp"]["median_us"]
                                           / fast, 2),
        "control_tick_qp_vs_baseline": round(stages["control_tick_qp"]["median_us"]
                                             / stages["control_tick_baseline"]["median_us"], 2),
        "control_tick_baseline_vs_qp": round(stages["control_tick_baseline"]["median_us"]
                                             / stages["control_tick_qp"]["median_us"], 2),
        "control_tick_in_loop_vs_control_tick_qp": round(
            stages["control_tick_in_loop"]["median_us"]
            / stages["control_tick_qp"]["median_us"], 2),
        "control_tick_hand_qp_4_vs_1": round(stages["control_tick_hand_qp_4"]["median_us"]
                                             / stages["control_tick_hand_qp_1"]["median_us"], 2),
    }  # fmt: skip
    result["closed_loop_rtf"] = round(replay.rtf, 2)
    result["qp_problem"] = qp_extra
    # feasible problems a warm path gave up on (every backend, every problem set)
    result["qp_problem"]["warm_false_infeasible"] = sum(
        c["false_infeasible"] for sets in qp_extra["warm_path"].values() for c in sets.values()
    )
    meta = replay.log.meta
    result["episode"] = {
        "scenario": replay.scenario.name,
        "duration_s": float(replay.scenario.duration),
        "wall_s": round(replay.wall_s, 3),
        "physics_hz": float(replay.scenario.control.physics_hz),
        "control_hz": float(replay.scenario.control.control_hz),
        "tactile_hz": float(replay.scenario.sensor.rate_hz),
        "runner_tick_us_median": round(float(np.median(replay.log["tick_us"])), 2),
        "solver_failures": int(meta["counts"]["solver_failures"]),
        "replay": tick_info,
    }
    if scaling:
        say("scaling: fingers")
        result["scaling"] = {"fingers": bench_scaling_fingers(settings, hand)}
        say("scaling: taxels")
        result["scaling"]["taxels"] = bench_scaling_taxels(settings)
    if tsid:
        from qpfinger.experiments.tsid_peer import compare_with_tsid

        say("TSID comparison")
        result["tsid"] = compare_with_tsid(n_states=settings.tsid_states, seed=settings.seed,
                                           timing_ticks=max(settings.qp_ticks, 100))  # fmt: skip
    result["targets"] = check_targets(result)
    return result


def format_report(result: dict[str, Any]) -> str:
    """A human-readable summary of :func:`run_benchmarks`'s result."""
    m = result["machine"]
    lines = [f"qpfinger bench: {m['cpu']}, {m['cores']} cores, python {m['python']}", ""]
    lines.append(f"{'stage':<34}{'median [us]':>12}{'p99 [us]':>11}{'n':>8}")
    for name, s in result["stages"].items():
        lines.append(f"{name:<34}{s['median_us']:>12.1f}{s['p99_us']:>11.1f}{s['n']:>8d}")
    lines.append("")
    for name, v in result["ratios"].items():
        lines.append(f"ratio {name}: {v:.2f}")
    lines.append(f"closed_loop_rtf: {result['closed_loop_rtf']:.1f} "
                 f"({result['episode']['scenario']}, {result['episode']['duration_s']} s "
                 f"simulated in {result['episode']['wall_s']} s)")  # fmt: skip
    sc = result.get("scaling")
    if sc:
        lines += ["", "fingers at once   per-finger QPs   stacked QP   whole tick (per-finger QPs)"]
        fg = sc["fingers"]
        for c in ("1", "2", "4"):
            lines.append(f"{c:>15}   {fg['qp_per_finger'][c]['median_us']:>10.1f} us"
                         f"   {fg['qp_stacked'][c]['median_us']:>8.1f} us"
                         f"   {fg['per_finger_qp'][c]['median_us']:>8.1f} us"
                         f" (p99 {fg['per_finger_qp'][c]['p99_us']:.1f})")  # fmt: skip
        lines.append("taxels   sensor [us]   estimation [us]")
        for c, s in sc["taxels"].items():
            lines.append(f"{c:>6}   {s['tactile_sensor']['median_us']:>11.1f}"
                         f"   {s['contact_estimation']['median_us']:>15.1f}")  # fmt: skip
    ts = result.get("tsid")
    if ts:
        lines += ["", "TSID comparison (torque difference max [N m], per-tick median [us])"]
        for cfg, a in ts["agreement"].items():
            lines.append(f"  {cfg:<16} states {a['states']:>4}  max |dtau| {a['tau_max_abs']:.2e}"
                         f"  median {a['tau_median_abs']:.2e}")  # fmt: skip
        for k, v in ts["timing"].items():
            if isinstance(v, dict):
                lines.append(f"  {k:<38} median {v['median_us']:>8.1f}  p99 {v['p99_us']:>8.1f}")
        lines.append(f"  ours / TSID: {ts['timing']['ours_vs_tsid']:.2f}")
    lines += ["", "targets:"]
    for name, t in result["targets"].items():
        flag = "not run" if t["met"] is None else ("ok" if t["met"] else "MISSED")
        val = "-" if t["value"] is None else f"{t['value']:.2f}"
        lines.append(f"  [{flag}] {name} (measured {val})")
    return "\n".join(lines)


# -- command line ----------------------------------------------------------------------------------
def cmd_bench(args: argparse.Namespace) -> int:
    """``qpfinger bench``: run, print the report (or the JSON), return 0."""
    import sys

    if args.repeat is not None and args.repeat < 10:
        raise ConfigError(f"--repeat must be >= 10, got {args.repeat}")
    settings = BenchSettings.quick() if args.quick else BenchSettings()
    if args.repeat is not None:
        settings = replace(settings, samples=args.repeat)
    if args.profile:
        print(profile_control_tick(settings))
        return 0

    def say(msg: str) -> None:
        if not args.json:
            print(f"... {msg}", file=sys.stderr, flush=True)

    result = run_benchmarks(settings, scaling=args.scaling, tsid=args.tsid, progress=say)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(format_report(result))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``qpfinger bench [--json] [--quick] [--scaling] [--tsid] [--profile]``."""
    p = subparsers.add_parser("bench", help="the cost of every stage of the loop")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="few iterations (seconds; noisy)")
    p.add_argument("--scaling", action="store_true",
                   help="also 1/2/4 fingers at once and 30 vs 120 taxels")  # fmt: skip
    p.add_argument("--tsid", action="store_true",
                   help="also compare with TSID (needs the bench extra: tsid)")  # fmt: skip
    p.add_argument("--profile", action="store_true",
                   help="print a pyinstrument profile of control_tick_qp instead")  # fmt: skip
    p.add_argument("--repeat", type=int, help="timed calls per micro-stage (default 5000)")
    p.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(handler=cmd_bench)
