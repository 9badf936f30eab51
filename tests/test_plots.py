"""The paper's figure: the true force on its own axis in N, the measured force in counts
(uncalibrated sensor) or N (calibrated), theta and y."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from qpfinger.experiments.plots import paper_figure, paper_figure_of
from qpfinger.simulation.episode_log import SERIES_SHAPES, EpisodeLog


def _log(calibrated: bool) -> EpisodeLog:
    n = 300
    s = {k: np.zeros((n, *shape)) for k, shape in SERIES_SHAPES.items()}
    s["t"] = np.arange(n) * 0.003
    ramp = np.linspace(0.0, 1.0, n)
    scale = 1.0 if calibrated else 600.0  # counts are hundreds, newtons below one
    s["f_true_W"][:] = np.outer(ramp, [0.1, -0.2, 0.5])
    s["f_meas_W"][:] = scale * np.outer(ramp, [0.12, -0.25, 0.45])
    s["theta_meas"][:] = 0.3 * (1 - ramp)
    s["theta_true"][:] = 0.35 * (1 - ramp)
    meta = {
        "scenario": {"name": "syn", "sensor": {"calibrated": calibrated, "rate_hz": 150.0}},
        "controller": {"name": "c"},
        "feasible": True,
    }
    return EpisodeLog(s, meta)


@pytest.mark.parametrize(("calibrated", "unit"), [(False, "[counts]"), (True, "[N]")])
def test_the_true_force_has_its_own_axis_in_newtons(calibrated: bool, unit: str) -> None:
    log = _log(calibrated)
    fig = paper_figure_of(log)
    try:
        measured, true, theta, y = fig.axes[:4]
        assert measured.get_ylabel() == f"measured f in {{W}} {unit}"
        assert true.get_ylabel() == "true f in {W} [N]"
        assert theta.get_ylabel() == r"$\theta$ [rad]" and y.get_ylabel() == "y"
        assert len(true.get_lines()) == 3 and len(measured.get_lines()) == 3
        for i, line in enumerate(true.get_lines()):
            np.testing.assert_array_equal(line.get_ydata(), log["f_true_W"][:, i])
        for i, line in enumerate(measured.get_lines()):
            np.testing.assert_array_equal(line.get_ydata(), log["f_meas_W"][:, i])
        # the true force fills its axis instead of a flat line beside the counts
        lo, hi = true.get_ylim()
        span = np.ptp(log["f_true_W"])
        assert hi - lo <= 1.5 * span
    finally:
        plt.close(fig)


def test_paper_figure_writes_a_png(tmp_path: Path) -> None:
    p = paper_figure(_log(False), tmp_path / "f.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == []  # closed after saving


def _episode_log(name: str, theta_end: float, start: int = 100) -> EpisodeLog:
    log = _log(False)
    s = log.series
    s["phase"][start:] = 1
    s["theta_true_ref"][:] = np.linspace(0.4, theta_end, log.n)
    log.meta["scenario"]["name"] = name
    return log


def _labels(legend: object) -> list[str]:
    return [t.get_text() for t in legend.get_texts()]  # type: ignore[attr-defined]


def test_the_episode_figure_marks_the_direction_phase_and_the_bound() -> None:
    from qpfinger.experiments.plots import DIRECTION_LABEL, SUCCESS_LABEL

    log = _episode_log("syn", 0.01, start=120)
    fig = paper_figure_of(log)
    try:
        k0 = log["t"][120] * 150.0
        for ax in fig.axes[:4]:
            marks = [ln for ln in ax.get_lines() if ln.get_label() == DIRECTION_LABEL]
            assert len(marks) == 1 and marks[0].get_xdata()[0] == pytest.approx(k0)
        theta = fig.axes[2]
        bound = [ln for ln in theta.get_lines() if ln.get_label() == SUCCESS_LABEL]
        assert len(bound) == 1 and bound[0].get_ydata()[0] == 0.05
        assert SUCCESS_LABEL in _labels(theta.get_legend())
        assert DIRECTION_LABEL in _labels(theta.get_legend())
    finally:
        plt.close(fig)


def test_theta_overview_names_every_scenario_and_the_bound() -> None:
    from qpfinger.experiments.plots import SUCCESS_LABEL, theta_overview_of

    logs = {
        "qp": [_episode_log(f"s{i}", 0.01 * i) for i in range(15)],
        "paper": [_episode_log(f"s{i}", 0.2) for i in range(15)],
    }
    fig = theta_overview_of(logs)
    try:
        (legend,) = fig.legends
        assert _labels(legend) == [*sorted(f"s{i}" for i in range(15)), SUCCESS_LABEL]
        assert legend.get_title().get_text() == "scenario"
        for ax in fig.axes:
            colours = {ln.get_label(): ln.get_color() for ln in ax.get_lines()}
            assert colours[SUCCESS_LABEL] and ax.get_legend() is None  # no legend over data
            bound = [ln for ln in ax.get_lines() if ln.get_label() == SUCCESS_LABEL]
            assert bound[0].get_ydata()[0] == 0.05
        a, b = ({ln.get_label(): ln.get_color() for ln in ax.get_lines()} for ax in fig.axes)
        assert all(a[f"s{i}"] == b[f"s{i}"] for i in range(15))  # one colour per scenario
        assert len({a[f"s{i}"] for i in range(15)}) == 15
    finally:
        plt.close(fig)


def test_success_by_finger_reads_at_a_glance() -> None:
    """Legend outside the axes, a value over every bar (a 0 % bar too), the count per finger,
    percentages, the 0.05 rad bound; a crashed episode counts as a failure."""
    from qpfinger.experiments.plots import SUCCESS_LABEL, summary_bars_of

    episodes = [
        {"formulation": f, "finger": fi, "success": f == "qp" and fi == "index",
         "theta_true_final_rad": 0.02 if f == "qp" else 0.3}
        for f in ("qp", "paper") for fi in ("index", "index", "thumb")
    ] + [{"formulation": "qp", "finger": "thumb", "success": False, "error": "boom"}]  # fmt: skip
    fig = summary_bars_of(episodes)
    try:
        rate, angle = fig.axes
        assert rate.get_legend() is None and angle.get_legend() is None
        (legend,) = fig.legends
        assert _labels(legend) == ["paper", "qp", SUCCESS_LABEL]
        texts = [t.get_text() for t in rate.texts]
        assert texts == ["0%", "0%", "100%", "0%"]  # paper: index, thumb; qp: index, thumb
        ticks = [t.get_text() for t in rate.get_xticklabels()]
        assert ticks == ["index\n(4 episodes)", "thumb\n(3 episodes)"]
        assert rate.yaxis.get_major_formatter()(0.5, 0) == "50%"
        bound = [ln for ln in angle.get_lines() if ln.get_label() == SUCCESS_LABEL]
        assert bound[0].get_ydata()[0] == 0.05
        assert angle.get_ylabel() == r"median $\theta_{true}$ final [rad]"
    finally:
        plt.close(fig)
