"""The map of a sweep, drawn from its table alone: ``report.md`` and PNG figures.

* ``success_by_axis.png``: success rate against each swept axis, one line per formulation
  (numbers in :data:`BINS` equal-width bins; text and booleans by value);
* ``heatmap_<a>__<b>.png``: success rate per finger over a pair of swept axes, one panel per
  (formulation, finger). Every pair when there are at most :data:`MAX_HEATMAP_AXES` axes
  (finger aside, which is the panels' split); otherwise the pairs of the
  :data:`MAX_HEATMAP_AXES` axes along which success varies most (the others are in the
  per-axis figure);
* in report.md: per formulation and finger the success rate, the failure reasons counted,
  and the worst scenarios per formulation with their swept values and failure reasons.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import PercentFormatter

from qpfinger.experiments.figure_style import (
    legend_outside,
    new_figure,
    percent_axis,
    save_png,
    style_axes,
    unit_label,
)
from qpfinger.experiments.wording import plural
from qpfinger.resources import output_dir, write_atomic

BINS = 5
MAX_HEATMAP_AXES = 5
WORST = 10
FINGER = "finger"


def _labels(frame: Any, axis: str) -> tuple[Any, list[str]]:
    """Per-row bin label of an axis, and the labels in order."""
    import pandas as pd

    col = frame[axis]
    numeric = pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)
    if numeric and col.nunique() > BINS:
        lo, hi = float(col.min()), float(col.max())
        edges = np.linspace(lo, hi, BINS + 1)
        idx = np.clip(np.searchsorted(edges, col.to_numpy(float), side="right") - 1, 0, BINS - 1)
        names = [f"{edges[i]:.3g}-{edges[i + 1]:.3g}" for i in range(BINS)]
        return pd.Series([names[i] for i in idx], index=frame.index), names
    values = sorted(col.dropna().unique(), key=lambda v: (str(type(v)), v))
    names = [f"{v:.3g}" if isinstance(v, float) else str(v) for v in values]
    mapping = dict(zip(values, names, strict=True))
    return col.map(lambda v: mapping.get(v, "none")), names


def _success(frame: Any) -> Any:
    return frame["success"].fillna(False).astype(bool)


def _spread(frame: Any, axis: str) -> float:
    """How much the success rate varies along an axis (max - min over its bins)."""
    lab, _ = _labels(frame, axis)
    rates = _success(frame).groupby(lab).mean()
    return float(rates.max() - rates.min()) if len(rates) > 1 else 0.0


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _axis_label(axis: str) -> str:
    from qpfinger.scenario.schema import field_unit

    return unit_label(axis, field_unit(axis))


def success_by_axis(frame: Any, axes: list[str], path: Path) -> Path:
    """:func:`success_by_axis_of`, saved as PNG."""
    return save_png(success_by_axis_of(frame, axes), path)


def success_by_axis_of(frame: Any, axes: list[str]) -> Figure:
    """Success rate [%] against each axis (numbers binned, text and booleans such as the
    finger by value), one line per formulation, each point with its episode count; the axis
    named with its unit."""
    forms = list(dict.fromkeys(frame["formulation"]))
    ncol = min(3, max(1, len(axes)))
    nrow = math.ceil(len(axes) / ncol)
    fig, axs = new_figure(nrow, ncol, size=(5.0 * ncol, 3.6 * nrow + 0.6))
    ok = _success(frame)
    for k, axis in enumerate(axes):
        ax = axs[k // ncol][k % ncol]
        lab, names = _labels(frame, axis)
        for form in forms:
            sel = frame["formulation"] == form
            grouped = ok[sel].groupby(lab[sel]).agg(["mean", "size"])
            rates = [grouped["mean"].get(n, np.nan) for n in names]
            counts = [int(grouped["size"].get(n, 0)) for n in names]
            (line,) = ax.plot(range(len(names)), rates, "o-", label=form)
            for x, (r, c) in enumerate(zip(rates, counts, strict=True)):
                if c:
                    ax.annotate(f"n={c}", (x, r), xytext=(0, 4), textcoords="offset points",
                                ha="center", fontsize=6.5, color=line.get_color())  # fmt: skip
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        percent_axis(ax)
        ax.set_xlabel(_axis_label(axis))
        ax.set_ylabel("success rate")
        style_axes(ax)
    for k in range(len(axes), nrow * ncol):
        axs[k // ncol][k % ncol].axis("off")
    legend_outside(fig, axs[0][0], ncols=max(1, len(forms)))
    return fig


def heatmap(frame: Any, a: str, b: str, path: Path) -> Path:
    """:func:`heatmap_of`, saved as PNG."""
    return save_png(heatmap_of(frame, a, b), path)


def heatmap_of(frame: Any, a: str, b: str) -> Figure:
    """Success rate over axes ``a`` x ``b``, one panel per (formulation, finger): colour by
    rate (the colour bar), each cell's ``successes/episodes`` written in it, a cell whose
    target lies outside the friction cone in some episode hatched and starred, the axes
    named with their units; blank: no episode."""
    forms = list(dict.fromkeys(frame["formulation"]))
    fingers = sorted(frame[FINGER].dropna().unique()) if FINGER in frame else ["all"]
    la, na = _labels(frame, a)
    lb, nb = _labels(frame, b)
    ok = _success(frame)
    outside = frame["feasible"].eq(False) if "feasible" in frame else ok & False
    fig, axs = new_figure(
        len(forms), len(fingers), size=(1.8 + 2.9 * len(fingers), 1.4 + 2.6 * len(forms))
    )
    image = None
    for i, form in enumerate(forms):
        for j, finger in enumerate(fingers):
            sel = frame["formulation"] == form
            if FINGER in frame:
                sel &= frame[FINGER] == finger
            grid = np.full((len(nb), len(na)), np.nan)
            ax = axs[i][j]
            for (vb, va), (rate, n, n_ok, n_out) in _cells(
                ok[sel], outside[sel], lb[sel], la[sel]
            ).items():
                y, x = nb.index(vb), na.index(va)
                grid[y, x] = rate
                ax.text(x, y, f"{n_ok}/{n}{'*' if n_out else ''}", ha="center", va="center",
                        fontsize=6.5)  # fmt: skip
                if n_out:
                    ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, hatch="///",
                                           edgecolor="0.3", lw=0))  # fmt: skip
            image = ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", origin="lower", aspect="auto")
            ax.set_xticks(range(len(na)), na, rotation=40, ha="right")
            ax.set_yticks(range(len(nb)), nb)
            ax.set_title(f"{form}: {finger}")
            if i == len(forms) - 1:
                ax.set_xlabel(_axis_label(a))
            if j == 0 and b != "_all":
                ax.set_ylabel(_axis_label(b))
    if image is not None:
        bar = fig.colorbar(image, ax=axs, shrink=0.8, format=PercentFormatter(1.0, decimals=0))
        bar.set_label("success rate")
    fig.suptitle(
        f"success over {a}{'' if b == '_all' else ' x ' + b}: successes/episodes per cell\n"
        "* and hatched: a target outside the friction cone"
    )
    return fig


def _cells(
    ok: Any, outside: Any, lb: Any, la: Any
) -> dict[tuple[str, str], tuple[float, int, int, int]]:
    """Per (b, a) cell: (success rate, episodes, successes, episodes whose target lay outside
    the friction cone)."""
    out: dict[tuple[str, str], tuple[float, int, int, int]] = {}
    for key, idx in ok.groupby([lb, la]).groups.items():
        n = len(idx)
        n_ok = int(ok.loc[idx].sum())
        out[(str(key[0]), str(key[1]))] = (n_ok / n, n, n_ok, int(outside.loc[idx].sum()))
    return out


def reason_kinds(reason: str | None, error: str | None) -> list[str]:
    """The kinds of a failure reason (numbers dropped): ``slip``, ``contact losses``, ..."""
    if error:
        return ["error: " + str(error).split(":")[0]]
    out = []
    for part in str(reason or "").split(";"):
        part = part.strip()
        if not part:
            continue
        kind = re.sub(r"\(.*?\)|\{.*\}", "", part)
        kind = re.sub(
            r"([-+]?\d[\d.e+-]*|\bnan\b|\binf\b)\s*(%|rad\b|mm\b|N\b|s\b|deg\b)?", "", kind
        )
        kind = re.sub(r"\s*>\s*", " ", kind)
        kind = re.sub(r"\s+", " ", kind).strip()
        out.append(kind or part)
    return out


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _md_table(head: list[str], rows: list[list[Any]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    lines += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return lines


def _calibration_rows(frame: Any, forms: list[str]) -> list[str]:
    """Per formulation and calibration mode: episodes, success, the true direction within
    the success angle and the true normal force within 10 % (``compare.by_calibration``);
    the force-infeasible targets counted apart."""
    from qpfinger.experiments.compare import by_calibration, is_false

    rows: list[list[Any]] = []
    for form in forms:
        eps = frame[frame["formulation"] == form].to_dict("records")
        for mode, c in by_calibration(eps).items():
            rates = (c["success_rate"], c["true_direction_rate"], c["true_normal_force_rate"])
            rows.append([form, mode, c["episodes"], *(_pct(r) for r in rates)])
        if "force_feasible" in frame:
            n_inf = sum(1 for e in eps if is_false(e.get("force_feasible")))
            rows.append([form, "force-infeasible targets", n_inf, "", "", ""])
    head = ["formulation", "calibration", "episodes", "success", "true direction",
            "true normal force +-10 %"]  # fmt: skip
    return _md_table(head, rows)


def _pct(v: Any) -> str:
    return "-" if v is None else f"{v:.0%}"


def write_sweep_report(folder: Path, frame: Any, swept: list[str], command_line: str = "") -> Path:
    """Draw the figures and write ``report.md`` into ``folder``; return report.md's path."""
    folder = output_dir(folder, "report folder")
    axes = [a for a in swept if a in frame.columns and a != FINGER and frame[a].nunique() > 1]
    forms = list(dict.fromkeys(frame["formulation"]))
    ok = _success(frame)
    lines = ["# qpfinger: sweep report", ""]
    if command_line:
        lines += ["```", command_line, "```", ""]
    n_scen = frame["episode"].nunique() if "episode" in frame else len(frame)
    lines += [
        f"{plural(n_scen, 'scenario')} x {plural(len(forms), 'formulation')} = "
        f"{plural(len(frame), 'episode')}; swept: " + (", ".join(swept) or "nothing"),
        "",
        "## Success",
        "",
    ]
    fingers = sorted(frame[FINGER].dropna().unique()) if FINGER in frame else []
    rows = []
    for form in forms:
        sel = frame["formulation"] == form
        r: list[Any] = [form, int(sel.sum()), f"{ok[sel].mean():.0%}"]
        for f in fingers:
            fs = sel & (frame[FINGER] == f)
            r.append(f"{ok[fs].mean():.0%} ({int(fs.sum())})" if fs.any() else "-")
        r.append(int(frame.loc[sel, "error"].notna().sum()) if "error" in frame else 0)
        rows.append(r)
    lines += _md_table(["formulation", "episodes", "success", *fingers, "errors"], rows)
    lines += ["", "## Success per calibration mode, on the true force", ""]
    lines += _calibration_rows(frame, forms)
    lines += ["", "## Failure reasons", "", "An episode can fail for several reasons.", ""]
    for form in forms:
        sel = (frame["formulation"] == form) & ~ok
        kinds: Counter[str] = Counter()
        for _, e in frame[sel].iterrows():
            kinds.update(
                set(reason_kinds(e.get("failure_reason"), e.get("error") if "error" in e else None))
            )
        if not kinds:
            lines += [f"**{form}**: no failures", ""]
            continue
        lines += [f"**{form}** ({plural(int(sel.sum()), 'failure')})", ""]
        lines += _md_table(["reason", "episodes"], [[k, v] for k, v in kinds.most_common()])
        lines.append("")
    by_axis = [*axes, FINGER] if len(fingers) > 1 else axes  # the finger: a panel by value
    if by_axis:
        success_by_axis(frame, by_axis, folder / "success_by_axis.png")
        lines += ["## Success against each axis", "", "![success by axis](success_by_axis.png)", ""]
        pick = axes
        if len(axes) > MAX_HEATMAP_AXES:
            pick = sorted(axes, key=lambda a: -_spread(frame, a))[:MAX_HEATMAP_AXES]
            lines += [
                f"Heat maps for the {MAX_HEATMAP_AXES} axes along which success varies most: "
                + ", ".join(pick),
                "",
            ]
        if len(pick) >= 2:
            lines += ["## Success per finger over pairs of axes", ""]
            for a, b in itertools.combinations(pick, 2):
                name = f"heatmap_{_safe(a)}__{_safe(b)}.png"
                heatmap(frame, a, b, folder / name)
                lines += [f"![{a} x {b}]({name})", ""]
        elif len(pick) == 1 and fingers:
            name = f"heatmap_{_safe(pick[0])}__finger.png"
            heatmap(frame.assign(_all="all"), pick[0], "_all", folder / name)
            lines += [f"![{pick[0]} per finger]({name})", ""]
    lines += ["## Worst scenarios", ""]
    shown = [c for c in swept if c in frame.columns]
    for form in forms:
        sel = frame[frame["formulation"] == form].copy()
        sel["_fail"] = ~_success(sel)
        sel["_err"] = sel.get("theta_meas_final_rad", 0.0)
        worst = sel[sel["_fail"]].sort_values("_err", ascending=False, na_position="first")
        if not len(worst):
            lines += [f"**{form}**: none of {plural(len(sel), 'episode')} failed", ""]
            continue
        lines += [f"**{form}**: {int(sel['_fail'].sum())} of {len(sel)} failed", ""]
        if len(worst):
            head = ["scenario", *shown, "θ_meas", "θ_true", "why"]
            body = []
            for _, e in worst.head(WORST).iterrows():
                why = e.get("error") if isinstance(e.get("error"), str) else e.get("failure_reason")
                body.append(
                    [
                        e["scenario"],
                        *[e.get(c) for c in shown],
                        e.get("theta_meas_final_rad"),
                        e.get("theta_true_final_rad"),
                        why,
                    ]
                )
            lines += _md_table(head, body)
            lines.append("")
    path = write_atomic(folder / "report.md", "\n".join(lines) + "\n")
    return path
