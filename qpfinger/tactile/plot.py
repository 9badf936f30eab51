"""Picture of one fingertip's taxel readings and the estimated contact (PNG, matplotlib Agg).

Two panels:

* left, the fingertip in 3-D ({E}, mm): the capsule's outline, the taxels coloured by their
  normal reading z_k, their shear (x_k, y_k) as arrows in the tangent plane, and the estimated
  contact point with its normal;
* right, the taxelised surface unrolled into its chart (r phi across, arc length s from the
  tip pole down, mm): the same colours and shear arrows (x_k points across, y_k up, towards
  the pole), the estimated contact point and, if given, the true one.

It uses ``matplotlib.figure.Figure`` with the Agg canvas directly (no pyplot state), so it
works without a display and from threads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.axes3d import Axes3D

from qpfinger.exceptions import InputError
from qpfinger.resources import write_atomic
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.types import ContactEstimate, FloatArray, TactileFrame


def plot_taxel_frame(
    frame: TactileFrame,
    layout: TaxelLayout,
    path: str | Path | None = None,
    estimate: ContactEstimate | None = None,
    true_position_E: FloatArray | None = None,
    title: str | None = None,
    dpi: int = 120,
) -> Figure:
    """Draw one fingertip's frame; save it as PNG when ``path`` is given.

    Args:
        frame: the tactile frame (counts in each taxel's frame).
        layout: the fingertip's layout (the same finger as the frame).
        path: PNG file to write (parent folders are created).
        estimate: contact estimate to mark (drawn only when valid).
        true_position_E: ground-truth contact point in {E} [m], to compare.
        title: figure title (default: finger and timestamp).
        dpi: resolution of the PNG.

    Returns:
        The matplotlib figure.

    Raises:
        InputError: frame of another finger or of the wrong shape, non-finite counts.
    """
    counts = np.asarray(frame.counts, dtype=float)
    if frame.finger != layout.finger:
        raise InputError(f"frame of {frame.finger!r} drawn on the layout of {layout.finger!r}")
    if counts.shape != (layout.n_taxels, 3) or not np.isfinite(counts).all():
        raise InputError(
            f"frame counts must be finite with shape ({layout.n_taxels}, 3), got {counts.shape}"
        )
    fig = Figure(figsize=(10.0, 4.6), dpi=dpi)
    FigureCanvasAgg(fig)
    P = layout.positions * 1e3
    R = layout.rotations
    normal = counts[:, 2]
    vmax = max(float(np.abs(normal).max()), 1.0)
    shear = counts[:, :2]
    smax = max(float(np.linalg.norm(shear, axis=1).max()), 1.0)
    arrow = 3.0 / smax  # longest shear arrow: 3 mm
    cmap = "coolwarm"

    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    assert isinstance(ax3, Axes3D)
    if layout.surface is not None:
        _draw_capsule(ax3, layout)
    sc = ax3.scatter(
        P[:, 0],
        P[:, 1],
        P[:, 2],
        c=normal,
        cmap=cmap,
        vmin=-vmax,
        vmax=vmax,
        s=40,
        depthshade=False,
    )
    d = (R[:, :, 0] * shear[:, :1] + R[:, :, 1] * shear[:, 1:2]) * arrow
    ax3.quiver(P[:, 0], P[:, 1], P[:, 2], d[:, 0], d[:, 1], d[:, 2], color="k", linewidth=0.8)
    valid = estimate is not None and estimate.valid
    if valid and estimate is not None:
        c = estimate.position_E * 1e3
        n = estimate.R_EC[:, 2] * 6.0
        ax3.scatter([c[0]], [c[1]], [c[2]], marker="x", s=80, color="green", depthshade=False)
        ax3.quiver([c[0]], [c[1]], [c[2]], [n[0]], [n[1]], [n[2]], color="green")
    if true_position_E is not None:
        tp = np.asarray(true_position_E, dtype=float) * 1e3
        ax3.scatter([tp[0]], [tp[1]], [tp[2]], marker="+", s=80, color="magenta", depthshade=False)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.set_box_aspect((1.0, 1.0, 1.4))
    ax3.view_init(elev=15.0, azim=-20.0)
    ax3.set_title("fingertip {E}")

    ax = fig.add_subplot(1, 2, 2)
    if layout.surface is not None:
        surf = layout.surface
        phi, s = surf.to_chart(layout.positions)
        u, v = phi * surf.radius * 1e3, -s * 1e3
        s0, s1 = surf.s_cylinder
        for sv in (s0, s1):
            ax.axhline(-sv * 1e3, color="0.7", linewidth=0.8, linestyle="--")
    else:  # no surface: plain y-z view of the pad
        u, v = P[:, 1], P[:, 2]
    ax.scatter(
        u, v, c=normal, cmap=cmap, vmin=-vmax, vmax=vmax, s=160, edgecolors="k", linewidths=0.5
    )
    ax.quiver(
        u,
        v,
        shear[:, 0] * arrow,
        shear[:, 1] * arrow,
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.004,
    )
    for k in range(layout.n_taxels):
        ax.annotate(str(k), (u[k], v[k]), fontsize=6, ha="center", va="center", color="0.15")
    if valid and estimate is not None:
        _mark(ax, layout, estimate.position_E, "x", "green", "estimate")
    if true_position_E is not None:
        _mark(ax, layout, np.asarray(true_position_E, dtype=float), "+", "magenta", "truth")
    ax.set_aspect("equal")
    ax.set_xlabel("r phi [mm] (palmar side at 0)")
    ax.set_ylabel("-s [mm] (tip pole at 0)" if layout.surface is not None else "z [mm]")
    ax.set_title("unrolled skin: colour = normal, arrows = shear")
    if valid or true_position_E is not None:
        ax.legend(loc="upper right", fontsize=7)
    fig.colorbar(sc, ax=ax, label="normal reading z_k [counts]", shrink=0.85)
    status = ""
    if estimate is not None:
        status = (
            f", contact valid ({estimate.active_taxels} active taxels)"
            if estimate.valid
            else ", no valid contact"
        )
    fig.suptitle(title or f"{frame.finger} fingertip, t = {frame.timestamp:.3f} s{status}")
    if path is not None:
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    return fig


def _mark(
    ax: Axes, layout: TaxelLayout, p_E: FloatArray, marker: str, color: str, label: str
) -> None:
    if layout.surface is not None:
        phi, s = layout.surface.to_chart(p_E)
        u, v = float(phi[0]) * layout.surface.radius * 1e3, -float(s[0]) * 1e3
    else:
        u, v = float(p_E[1]) * 1e3, float(p_E[2]) * 1e3
    ax.scatter([u], [v], marker=marker, s=120, color=color, label=label, zorder=5)


def _draw_capsule(ax: Axes3D, layout: TaxelLayout) -> None:
    surf = layout.surface
    assert surf is not None
    r, L, zc = surf.radius * 1e3, surf.half_length * 1e3, surf.centre_z * 1e3
    ang = np.linspace(0.0, 2.0 * np.pi, 60)
    for z in (zc - L, zc + L):
        ax.plot(r * np.cos(ang), r * np.sin(ang), np.full_like(ang, z), color="0.75", linewidth=0.6)
    th = np.linspace(0.0, np.pi / 2.0, 20)
    for phi in np.linspace(0.0, 2.0 * np.pi, 9)[:-1]:
        x = np.concatenate([r * np.sin(th[::-1]) * np.cos(phi), [r * np.cos(phi)] * 2])
        y = np.concatenate([r * np.sin(th[::-1]) * np.sin(phi), [r * np.sin(phi)] * 2])
        zz = np.concatenate([zc + L + r * np.cos(th[::-1]), [zc + L, zc - L]])
        ax.plot(x, y, zz, color="0.75", linewidth=0.6)
