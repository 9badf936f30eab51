"""The whole-hand grasp controller: finite torques within the limits whatever it is given and
whatever the object does."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpfinger.control.factory import build_grasp_controller
from qpfinger.control.qp import HandQPController
from qpfinger.hand import HandModel
from qpfinger.scenario import load_grasp_suite
from qpfinger.simulation.grasp_runner import run_grasp_episode
from qpfinger.simulation.grasp_world import build_grasp_episode
from qpfinger.types import ObjectState, Observation, Stability


@pytest.fixture(scope="module")
def pinch() -> tuple[HandQPController, dict[str, Observation], ObjectState]:
    hand = HandModel.load()
    sc = load_grasp_suite("grasp").get("pinch_thumb_index_sphere")
    setup = build_grasp_episode(sc, hand)
    ctrl = build_grasp_controller("qp_grasp.toml", sc.fingers)
    assert isinstance(ctrl, HandQPController)
    ctrl.reset({f: -setup.surface_normals[f] for f in sc.fingers})
    hand.update(setup.q_start, np.zeros(16))
    obs = {}
    for f in sc.fingers:
        kin = hand.finger_kinematics(f, setup.contact_points_E[f])
        obs[f] = Observation(
            t=0.0, finger=f, kinematics=kin, limits=hand.limits(f), tactile=None, contact=None,
            stability=Stability(0.0, 0), q_target=kin.q, desired_direction_W=None,
            normal_force_target=1.0, friction_estimate=0.8,
        )  # fmt: skip
    pos = np.asarray(setup.obj.position)
    return ctrl, obs, ObjectState(pos, np.eye(3), np.zeros(3), np.zeros(3))


def _within_limits(taus: dict[str, np.ndarray], obs: dict[str, Observation]) -> bool:
    return all(
        np.isfinite(t).all() and (np.abs(t) <= obs[f].limits.tau_max).all() for f, t in taus.items()
    )


def test_a_static_pinch_solves(pinch) -> None:  # type: ignore[no-untyped-def]
    ctrl, obs, obj = pinch
    taus, info = ctrl.compute(obs, obj)
    assert "fallback" not in info and _within_limits(taus, obs)
    assert info["normal_force_qp:thumb"] > 0.0 and info["normal_force_qp:index"] > 0.0


@pytest.mark.parametrize("what", ["nan_kinematics", "nan_object", "huge_object", "no_index"])
def test_bad_input_gives_a_safe_command(pinch, what: str) -> None:  # type: ignore[no-untyped-def]
    ctrl, full, obj = pinch
    obs = dict(full)
    if what == "nan_kinematics":
        k = obs["index"].kinematics
        M = k.M.copy()
        M[0, 0] = np.nan
        obs["index"] = dataclasses.replace(obs["index"], kinematics=dataclasses.replace(k, M=M))
    elif what == "nan_object":
        obj = dataclasses.replace(obj, velocity=np.array([np.nan, 0.0, 0.0]))
    elif what == "huge_object":
        obj = dataclasses.replace(obj, angular_velocity=np.full(3, 1e200))
    else:
        del obs["index"]
    taus, info = ctrl.compute(obs, obj)
    assert "fallback" in info
    assert set(taus) == {"thumb", "index"} and _within_limits(taus, full)


def test_no_nan_and_no_torque_over_its_limit_when_the_object_is_knocked_away() -> None:
    """A 20 N bump throws the sphere out of the pinch: the loop keeps commanding finite
    torques within every joint's limit (the QP then fails or plans nothing useful)."""
    sc = load_grasp_suite("grasp").get("pinch_bump")
    sc = sc.model_copy(update={
        "duration": 0.6,
        "faults": sc.faults.model_copy(update={"bump_at": 0.2, "bump_force": (0.0, 20.0, 0.0),
                                               "bump_duration": 0.05}),
    })  # fmt: skip
    hand = HandModel.load()
    log = run_grasp_episode(sc, build_grasp_controller("qp_grasp.toml", sc.fingers), hand)
    tau = log.series["tau"]
    assert np.isfinite(tau).all() and (np.abs(tau) <= hand.tau_max + 1e-12).all()
    assert log.meta["counts"]["nonfinite_commands"] == 0
    assert log.meta["mujoco_warnings"] == {}
    moved = np.linalg.norm(log.series["object_position"][-1] - log.series["object_position"][0])
    assert moved > 0.01  # the object did leave the grasp
