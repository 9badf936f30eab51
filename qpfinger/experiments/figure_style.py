"""The one style of every figure the tools draw (reports, sweeps, evaluations): sizes, fonts,
the success bound drawn and labelled, percentages, counts on bars, legends that cover no data,
and the atomic PNG writer.

Every figure is built as a :class:`matplotlib.figure.Figure` by a ``..._of`` function (tests
read its elements back: legends, labels, lines, texts) and saved by :func:`save_png`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import PercentFormatter

from qpfinger.resources import write_atomic

DPI = 110
"""Resolution of every PNG [dots per inch]."""
FONT_SIZE = 9.0
"""Base font size [pt]; tick labels one point less, titles one more."""
SUCCESS_COLOR = "0.25"
"""Colour of the success bound's line."""


def new_figure(nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (6.0, 4.0),
               **kw: Any) -> tuple[Figure, Any]:  # fmt: skip
    """A figure with the house style (constrained layout: titles, colour bars and outside
    legends are never clipped) and its axes (a 2-D array unless ``squeeze``)."""
    kw.setdefault("squeeze", False)
    with plt.rc_context(_RC):  # type: ignore[arg-type]
        fig, axes = plt.subplots(nrows, ncols, figsize=size, layout="constrained", **kw)
    return fig, axes


_RC: dict[str, Any] = {
    "font.size": FONT_SIZE,
    "axes.titlesize": FONT_SIZE + 1,
    "axes.labelsize": FONT_SIZE,
    "xtick.labelsize": FONT_SIZE - 1,
    "ytick.labelsize": FONT_SIZE - 1,
    "legend.fontsize": FONT_SIZE - 1,
}


def style_axes(ax: Axes) -> None:
    """Grid and font sizes of the house style on one axes."""
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=FONT_SIZE - 1)


def bound_line(ax: Axes, value: float, label: str, horizontal: bool = True) -> Any:
    """The success bound (e.g. 0.05 rad) as a dotted line with its label in the legend."""
    draw = ax.axhline if horizontal else ax.axvline
    return draw(value, color=SUCCESS_COLOR, ls=":", lw=1.2, label=label)


def percent_axis(ax: Axes, axis: str = "y") -> None:
    """Rates in [0, 1] read as percentages on ``axis``, from 0 to 100 % with room above."""
    fmt = PercentFormatter(1.0, decimals=0)
    if axis == "y":
        ax.yaxis.set_major_formatter(fmt)
        ax.set_ylim(0.0, 1.15)
    else:
        ax.xaxis.set_major_formatter(fmt)
        ax.set_xlim(0.0, 1.15)


def label_bars(ax: Axes, bars: Any, texts: Sequence[str]) -> None:
    """Write a text over every bar (its value, its count), so that a bar of height 0 is
    read as 0 and not as missing."""
    for bar, text in zip(bars, texts, strict=True):
        ax.annotate(
            text,
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            xytext=(0, 2),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=FONT_SIZE - 2.5,
        )


def legend_outside(
    fig: Figure,
    ax: Axes | None = None,
    ncols: int = 4,
    title: str | None = None,
    handles: Any = None,
    labels: Any = None,
    where: str = "below",
) -> Any:
    """The legend outside the axes, ``"below"`` them (in ``ncols`` columns) or on the
    ``"right"`` (one column: for long lists), so that it covers no data; the handles of
    ``ax`` (default the figure's first axes) unless given."""
    if handles is None:
        handles, labels = (ax or fig.axes[0]).get_legend_handles_labels()
    if where == "right":
        return fig.legend(handles, labels, loc="outside right upper", ncols=1, title=title,
                          frameon=False)  # fmt: skip
    return fig.legend(handles, labels, loc="outside lower center", ncols=ncols, title=title,
                      frameon=False)  # fmt: skip


def unit_label(name: str, unit: str) -> str:
    """An axis label with its unit: ``target.angle [rad]`` (no brackets without a unit)."""
    return f"{name} [{unit}]" if unit else name


def save_png(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (usual file mode) and close it."""
    try:
        return write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    finally:
        plt.close(fig)
