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
