"""Pictures: the paper's figure of an episode, and a comparison's summaries, in the style of
:mod:`qpfinger.experiments.figure_style` (each built by a ``..._of`` function, saved as PNG).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from qpfinger.experiments.figure_style import (
    bound_line,
    label_bars,
    legend_outside,
    new_figure,
    percent_axis,
    save_png,
    style_axes,
)
from qpfinger.experiments.metrics import SUCCESS_ANGLE
from qpfinger.simulation.episode_log import EpisodeLog

SUCCESS_LABEL = f"success bound {SUCCESS_ANGLE} rad"
DIRECTION_LABEL = "direction phase starts"

TACTILE_RATE_HZ = 150.0


def paper_figure(log: EpisodeLog, path: str | Path, title: str | None = None) -> Path:
    """The paper's figure of an episode (:func:`paper_figure_of`), saved as PNG."""
    return save_png(paper_figure_of(log, title), path)


def paper_figure_of(log: EpisodeLog, title: str | None = None) -> Figure:
    """The paper's figure, over the time step k at the tactile rate, in four panels:

    1. the three components of the MEASURED force f in {W}: sensor counts where the sensor is
       uncalibrated (the paper's pseudo-force), N where it is calibrated;
    2. the TRUE contact force of the fingertip on the object in {W} [N], on its own axis (the
       counts are hundreds, the force below a newton: on one axis it would be a flat line);
    3. theta [rad], measured (solid) and true (dashed), and for a target outside the friction
       cone the true angle to the cone's boundary;
    4. the contact state y of the classifier and the true contact.
    """
    s = log.series
    t = s["t"]
    sensor = log.meta.get("scenario", {}).get("sensor", {})
    rate = float(sensor.get("rate_hz", TACTILE_RATE_HZ))
    calibrated = sensor.get("calibration", "none") != "none" or bool(sensor.get("calibrated"))
    unit = "N" if calibrated else "counts"
    k = t * rate
    fig, axes = new_figure(
        4, 1, size=(7.0, 8.4), sharex=True, gridspec_kw={"height_ratios": [1, 1, 1, 0.6]}
    )
    ax = axes[:, 0]
    names = ("$f_x$", "$f_y$", "$f_z$")
    for i, (c, lab) in enumerate(zip("rgb", names, strict=True)):
        ax[0].plot(k, s["f_meas_W"][:, i], c, lw=1.2, label=lab)
        ax[1].plot(k, s["f_true_W"][:, i], c, lw=1.2, label=lab)
    ax[0].set_ylabel(f"measured f in {{W}} [{unit}]")
    ax[1].set_ylabel("true f in {W} [N]")
    ax[2].plot(k, s["theta_meas"], "k", lw=1.3, label=r"$\theta$ measured")
    ax[2].plot(k, s["theta_true"], "k--", lw=1.0, label=r"$\theta$ true")
    if log.meta.get("feasible") is False:
        ax[2].plot(k, s["theta_true_ref"], "m:", lw=1.0, label=r"$\theta$ true to cone boundary")
    bound_line(ax[2], SUCCESS_ANGLE, SUCCESS_LABEL)
    ax[2].set_ylabel(r"$\theta$ [rad]")
    ax[3].step(k, s["y"], "b", where="post", label="y")
    ax[3].plot(k, s["in_contact"] * 0.9, "0.6", lw=0.8, label="true contact (x0.9)")
    ax[3].set_ylabel("y")
    ax[3].set_xlabel(f"time step k at {rate:.0f} Hz")
    ax[3].set_ylim(-0.1, 1.1)
    start = np.flatnonzero(s["phase"] == 1)
    for a in ax:
        if start.size:  # where the controller entered its direction phase
            a.axvline(k[start[0]], color="tab:purple", ls="-.", lw=1.0, label=DIRECTION_LABEL)
        style_axes(a)
    for a in ax[:2]:
        handles, labels = a.get_legend_handles_labels()
        a.legend(handles[:3], labels[:3], ncol=3, loc="upper left")
    ax[2].legend(loc="upper right")
    ax[3].legend(loc="center right")
    sc = log.meta.get("scenario", {})
    fig.suptitle(
        title or f"{sc.get('name', '')} - {log.meta.get('controller', {}).get('name', '')}"
    )
    return fig


def theta_overview(logs: dict[str, list[EpisodeLog]], path: str | Path) -> Path:
    """:func:`theta_overview_of`, saved as PNG."""
    return save_png(theta_overview_of(logs), path)


def theta_overview_of(logs: dict[str, list[EpisodeLog]]) -> Figure:
    """theta_true to the reference over the direction phase (from its start) for every
    episode, one panel per formulation; one colour per scenario, the same in every panel,
    named in the legend below; the success bound drawn and labelled."""
    names = list(logs) or [""]
    scenarios = sorted(
        {str(log.meta.get("scenario", {}).get("name", "")) for ls in logs.values() for log in ls}
    )
    cmap = colormaps["tab20"]
    colour = {name: cmap(i % 20) for i, name in enumerate(scenarios)}
    fig, axes = new_figure(1, len(names), size=(2.0 + 4.4 * len(names), 4.2), sharey=True)
    handles: dict[str, Any] = {}
    for ax, name in zip(axes[0], names, strict=True):
        for log in logs.get(name, []):
            s = log.series
            idx = np.flatnonzero(s["phase"] == 1)
            if idx.size == 0:
                continue
            scen = str(log.meta.get("scenario", {}).get("name", ""))
            t0 = s["t"][idx[0]]
            (line,) = ax.plot(
                s["t"][idx[0] :] - t0, s["theta_true_ref"][idx[0] :], lw=0.9, alpha=0.85,
                color=colour[scen], label=scen,
            )  # fmt: skip
            handles.setdefault(scen, line)
        bound = bound_line(ax, SUCCESS_ANGLE, SUCCESS_LABEL)
        ax.set_title(name)
        ax.set_xlabel("time in direction phase [s]")
        style_axes(ax)
    axes[0][0].set_ylabel(r"$\theta_{true}$ to reference [rad]")
    labels = [*sorted(handles), SUCCESS_LABEL]
    legend_outside(
        fig, title="scenario", handles=[*(handles[n] for n in sorted(handles)), bound],
        labels=labels, where="right",
    )  # fmt: skip
    return fig


def summary_bars(episodes: list[dict[str, Any]], path: str | Path) -> Path:
    """:func:`summary_bars_of`, saved as PNG."""
    return save_png(summary_bars_of(episodes), path)


def summary_bars_of(episodes: list[dict[str, Any]]) -> Figure:
    """Success rate [%] and median final theta_true [rad] per finger and formulation; every
    bar carries its value (a 0 % bar is read as 0 %), every finger its episode count, the
    angle panel the success bound; the legend sits below, over no bar. An error row (a
    crashed episode) counts as a failure and has no angle."""
    forms = sorted({e["formulation"] for e in episodes})
    fingers = sorted({e["finger"] for e in episodes})
    fig, axes = new_figure(1, 2, size=(10.0, 4.4))
    ax = axes[0]
    width = 0.8 / max(1, len(forms))
    x = np.arange(len(fingers))
    for i, f in enumerate(forms):
        rate, med, counts = [], [], []
        for fi in fingers:
            sel = [e for e in episodes if e["formulation"] == f and e["finger"] == fi]
            counts.append(len(sel))
            rate.append(float(np.mean([bool(e.get("success")) for e in sel])) if sel else 0.0)
            vals = [
                e["theta_true_final_rad"] for e in sel if e.get("theta_true_final_rad") is not None
            ]
            med.append(float(np.median(vals)) if vals else np.nan)
        bars = ax[0].bar(x + i * width, rate, width, label=f)
        label_bars(ax[0], bars, [f"{r:.0%}" for r in rate])
        bars = ax[1].bar(x + i * width, np.nan_to_num(med), width, label=f)
        label_bars(ax[1], bars, ["-" if np.isnan(m) else f"{m:.3f}" for m in med])
    n = {fi: sum(1 for e in episodes if e["finger"] == fi) for fi in fingers}
    ticks = [f"{fi}\n({n[fi]} episodes)" for fi in fingers]
    for a, lab in ((ax[0], "success rate"), (ax[1], r"median $\theta_{true}$ final [rad]")):
        a.set_xticks(x + width * (len(forms) - 1) / 2, ticks)
        a.set_ylabel(lab)
        style_axes(a)
        a.grid(alpha=0.3, axis="y")
    percent_axis(ax[0])
    bound_line(ax[1], SUCCESS_ANGLE, SUCCESS_LABEL)
    ax[0].set_title("success per finger")
    ax[1].set_title(r"median final $\theta_{true}$ per finger")
    handles, labels = ax[1].get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i] == SUCCESS_LABEL)  # bound last
    legend_outside(
        fig,
        ncols=len(labels),
        handles=[handles[i] for i in order],
        labels=[labels[i] for i in order],
    )
    return fig
