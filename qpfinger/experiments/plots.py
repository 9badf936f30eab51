"""Pictures: the paper's three-panel figure of an episode, and suite summaries."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from qpfinger.resources import write_atomic
from qpfinger.simulation.episode_log import EpisodeLog

TACTILE_RATE_HZ = 150.0


def _save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (usual file mode) and close it."""
    try:
        return write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)


def paper_figure(log: EpisodeLog, path: str | Path, title: str | None = None) -> Path:
    """The paper's figure of an episode (:func:`paper_figure_of`), saved as PNG."""
    return _save(paper_figure_of(log, title), path)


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
    unit = "N" if sensor.get("calibrated") else "counts"
    k = t * rate
    fig, ax = plt.subplots(
        4, 1, figsize=(7, 8.0), sharex=True, gridspec_kw={"height_ratios": [1, 1, 1, 0.6]}
    )
    names = ("$f_x$", "$f_y$", "$f_z$")
    for i, (c, lab) in enumerate(zip("rgb", names, strict=True)):
        ax[0].plot(k, s["f_meas_W"][:, i], c, lw=1.2, label=lab)
        ax[1].plot(k, s["f_true_W"][:, i], c, lw=1.2, label=lab)
    ax[0].set_ylabel(f"measured f in {{W}} [{unit}]")
    ax[1].set_ylabel("true f in {W} [N]")
    for a in ax[:2]:
        a.legend(ncol=3, fontsize=7, loc="upper left")
        a.grid(alpha=0.3)
    ax[2].plot(k, s["theta_meas"], "k", lw=1.3, label=r"$\theta$ measured")
    ax[2].plot(k, s["theta_true"], "k--", lw=1.0, label=r"$\theta$ true")
    if log.meta.get("feasible") is False:
        ax[2].plot(k, s["theta_true_ref"], "m:", lw=1.0, label=r"$\theta$ true to cone boundary")
    ax[2].set_ylabel(r"$\theta$ [rad]")
    ax[2].legend(fontsize=7)
    ax[2].grid(alpha=0.3)
    ax[3].step(k, s["y"], "b", where="post", label="y")
    ax[3].plot(k, s["in_contact"] * 0.9, "0.6", lw=0.8, label="true contact (x0.9)")
    ax[3].set_ylabel("y")
    ax[3].set_xlabel(f"time step k at {rate:.0f} Hz")
    ax[3].set_ylim(-0.1, 1.1)
    ax[3].legend(fontsize=7)
    sc = log.meta.get("scenario", {})
    fig.suptitle(
        title or f"{sc.get('name', '')} - {log.meta.get('controller', {}).get('name', '')}"
    )
    fig.tight_layout()
    return fig


def theta_overview(logs: dict[str, list[EpisodeLog]], path: str | Path) -> Path:
    """theta_true over time (from the start of the direction phase) for all episodes, one
    panel per formulation."""
    names = list(logs)
    fig, axes = plt.subplots(
        1, max(1, len(names)), figsize=(4.5 * max(1, len(names)), 3.6), sharey=True, squeeze=False
    )
    for ax, name in zip(axes[0], names, strict=True):
        for log in logs[name]:
            s = log.series
            idx = np.flatnonzero(s["phase"] == 1)
            if idx.size == 0:
                continue
            t0 = s["t"][idx[0]]
            ax.plot(s["t"][idx[0] :] - t0, s["theta_true_ref"][idx[0] :], lw=0.9, alpha=0.8)
        ax.axhline(0.05, color="k", ls=":", lw=0.8)
        ax.set_title(name)
        ax.set_xlabel("time in direction phase [s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(r"$\theta_{true}$ to reference [rad]")
    fig.tight_layout()
    return _save(fig, path)


def summary_bars(episodes: list[dict[str, Any]], path: str | Path) -> Path:
    """Success rate and median final angle per formulation and per finger."""
    forms = sorted({e["formulation"] for e in episodes})
    fingers = sorted({e["finger"] for e in episodes})
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    width = 0.8 / max(1, len(forms))
    x = np.arange(len(fingers))
    for i, f in enumerate(forms):
        rate, med = [], []
        for fi in fingers:
            sel = [e for e in episodes if e["formulation"] == f and e["finger"] == fi]
            rate.append(np.mean([bool(e.get("success")) for e in sel]) if sel else 0.0)
            # an error row (a crashed episode) has no metrics: it counts as a failure
            vals = [
                e["theta_true_final_rad"] for e in sel if e.get("theta_true_final_rad") is not None
            ]
            med.append(float(np.median(vals)) if vals else np.nan)
        ax[0].bar(x + i * width, rate, width, label=f)
        ax[1].bar(x + i * width, med, width, label=f)
    for a, lab in ((ax[0], "success rate"), (ax[1], r"median $\theta_{true}$ final [rad]")):
        a.set_xticks(x + width * (len(forms) - 1) / 2, fingers)
        a.set_ylabel(lab)
        a.grid(alpha=0.3, axis="y")
    ax[0].set_ylim(0, 1.05)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
