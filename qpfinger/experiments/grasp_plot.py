"""The picture of a grasp: the object's centre, each contact point and its force arrows.

One 3-D view of the end of a grasp episode (the median of the last 0.3 s): the object's
centre and its path, for each contact its point and three arrows, the TRUE contact force
(solid), the MEASURED one (dashed; in newtons when the sensor is calibrated, else scaled to
the true force's length) and the force the hand QP planned (dotted), the arrows 10 mm per
newton.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qpfinger.experiments.figure_style import plt, save_png  # pyplot on the Agg backend
from qpfinger.experiments.grasp_metrics import FINAL_WINDOW
from qpfinger.simulation.grasp_runner import GraspEpisodeLog

ARROW_M_PER_N = 0.01
"""Arrow length per newton [m/N]."""
COLOURS = {"thumb": "tab:red", "index": "tab:blue", "middle": "tab:green", "ring": "tab:purple"}


def _final(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    window = x[t >= t[-1] - FINAL_WINDOW]
    window = window[np.isfinite(window).all(axis=1)]
    return np.median(window, axis=0) if len(window) else np.full(3, np.nan)


def grasp_figure(log: GraspEpisodeLog, path: str | Path, title: str | None = None) -> Path:
    """Draw the grasp at the end of the episode (see the module docstring) as PNG."""
    s = log.series
    t = s["t"]
    fig = plt.figure(figsize=(6.0, 5.5))
    ax = fig.add_subplot(projection="3d")
    path_o = s["object_position"]
    ax.plot(path_o[:, 0], path_o[:, 1], path_o[:, 2], color="0.5", lw=1, label="object centre")
    c = path_o[-1]
    ax.scatter(*c, color="0.3", s=30)
    for f in log.meta["fingers"]:
        p = _final(s[f"p_contact:{f}"], t)
        if not np.isfinite(p).all():
            continue
        colour = COLOURS.get(f, "k")
        ax.scatter(*p, color=colour, s=20)
        true = _final(s[f"f_true:{f}"], t)
        meas = _final(s[f"f_meas:{f}"], t)
        plan = _final(s[f"force_qp:{f}"], t)
        if np.isfinite(meas).all() and np.linalg.norm(meas) > 0 and np.isfinite(true).all():
            calibrated = log.meta["scenario"]["sensor"]["calibration"] != "none"
            if not calibrated:  # counts: the direction only, at the true force's length
                meas = meas / np.linalg.norm(meas) * np.linalg.norm(true)
        for vec, style, label in ((true, "-", "true"), (meas, "--", "measured"),
                                  (plan, ":", "planned")):  # fmt: skip
            if np.isfinite(vec).all() and np.linalg.norm(vec) > 0:
                d = ARROW_M_PER_N * vec
                ax.plot([p[0], p[0] + d[0]], [p[1], p[1] + d[1]], [p[2], p[2] + d[2]],
                        ls=style, color=colour, lw=2, label=f"{f} {label}")  # fmt: skip
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    span = 0.04
    ax.set_xlim(c[0] - span, c[0] + span)
    ax.set_ylim(c[1] - span, c[1] + span)
    ax.set_zlim(c[2] - span, c[2] + span)
    ax.set_title(title or str(log.meta["scenario"]["name"]))
    ax.legend(fontsize=6, loc="upper left")
    return save_png(fig, path)
