"""The faults table on hand-made logs: "recovered" means the task recovered (theta_meas back
within 0.05 rad of the reference, in contact, no slip, within 1 s), with the time it took."""

from __future__ import annotations

import numpy as np
import pytest

from qpfinger.experiments.faults_report import RECOVERY_TIME, fault_rows
from qpfinger.simulation.episode_log import SERIES_SHAPES, EpisodeLog

DT = 0.003
N = 1334  # 4 s at 333 Hz


def _log(theta: np.ndarray, faults: dict[str, list[float]], **series: np.ndarray) -> EpisodeLog:
    s = {k: np.zeros((N, *shape)) for k, shape in SERIES_SHAPES.items()}
    s["t"] = np.arange(N) * DT
    s["phase"][60:] = 1
    s["in_contact"][30:] = 1
    s["theta_meas_ref"] = theta
    s["tau"][:] = 0.05
    s.update(series)
    meta = {
        "scenario": {"name": "syn"},
        "controller": {"name": "c", "solver": "proxsuite_warm"},
        "faults": faults,
        "fault_events": [{"t": 1.01, "what": "non_finite"}],
        "limits_tau_max": [0.2] * 4,
        "slip_threshold": 1e-3,
    }
    return EpisodeLog(s, meta)


def _theta(back_at: float, low: float = 0.02, high: float = 0.3) -> np.ndarray:
    t = np.arange(N) * DT
    return np.where((t >= 1.0) & (t < back_at), high, low)


def _row(log: EpisodeLog) -> dict:
    rows = fault_rows(log, "c")
    assert len(rows) == 1
    return rows[0]


def test_back_within_a_second_is_recovered_with_its_time() -> None:
    r = _row(_log(_theta(1.5), {"nan_frames": [1.0, 1.1]}))
    assert r["recovered"] is True and r["detected"] is True and not r["persistent"]
    assert r["time_to_recover_s"] == pytest.approx(0.4, abs=DT)
    assert r["time_to_detect_s"] == pytest.approx(0.01)


def test_back_too_late_is_not_recovered_but_says_when() -> None:
    r = _row(_log(_theta(2.3), {"nan_frames": [1.0, 1.1]}))
    assert r["recovered"] is False
    assert r["time_to_recover_s"] == pytest.approx(1.2, abs=DT)
    assert r["time_to_recover_s"] > RECOVERY_TIME


def test_in_contact_but_off_target_is_not_recovered() -> None:
    """The old meaning (in contact at some moment after the fault) counted this."""
    log = _log(_theta(10.0), {"bump": [1.0, 1.02]})
    assert np.all(log["in_contact"][400:] == 1)
    r = _row(log)
    assert r["recovered"] is False and r["time_to_recover_s"] is None


@pytest.mark.parametrize("what", ["loss", "slip"])
def test_a_contact_loss_or_slip_after_coming_back_counts(what: str) -> None:
    """Back at 1.5 s, then the contact is lost (30 ms) or slides at 2.5 s: the task is back for
    good only after that, 1.4 s after the fault."""
    t = np.arange(N) * DT
    extra = {}
    if what == "loss":
        contact = np.ones(N)
        contact[:30] = 0
        contact[(t >= 2.5) & (t < 2.53)] = 0
        extra["in_contact"] = contact
    else:
        extra["slip_speed"] = np.where((t >= 2.5) & (t < 2.53), 5e-3, 0.0)
    r = _row(_log(_theta(1.5), {"drop_frames": [1.0, 1.1]}, **extra))
    assert r["recovered"] is False
    assert r["time_to_recover_s"] == pytest.approx(1.43, abs=2 * DT)


def test_a_single_good_tick_is_not_back() -> None:
    """theta drops below 0.05 rad for one tick at 1.3 s and only stays there from 1.9 s."""
    theta = _theta(1.9)
    theta[int(1.3 / DT)] = 0.01
    r = _row(_log(theta, {"saturate": [1.0, 1.1]}))
    assert r["time_to_recover_s"] == pytest.approx(0.8, abs=DT)


@pytest.mark.parametrize(("final", "ok"), [(0.02, True), (0.1, False)])
def test_a_persistent_fault_is_judged_at_the_end(final: float, ok: bool) -> None:
    t = np.arange(N) * DT
    theta = np.where(t < 2.0, 0.3, final)
    r = _row(_log(theta, {"friction_drop": [1.0, -1.0]}))
    assert r["persistent"] and r["recovered"] is ok
    if ok:
        assert r["time_to_recover_s"] == pytest.approx(1.0, abs=DT)
    else:
        assert r["time_to_recover_s"] is None


def test_a_persistent_fault_that_slides_at_the_end_is_not_recovered() -> None:
    t = np.arange(N) * DT
    r = _row(
        _log(
            np.full(N, 0.01),
            {"friction_drop": [1.0, -1.0]},
            slip_speed=np.where(t > 3.8, 2e-3, 0.0),
        )
    )
    assert r["recovered"] is False
