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

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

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


def success_by_axis(frame: Any, axes: list[str], path: Path) -> Path:
    """Success rate against each axis, one line per formulation."""
    forms = list(dict.fromkeys(frame["formulation"]))
    ncol = min(3, max(1, len(axes)))
    nrow = math.ceil(len(axes) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.2 * nrow), squeeze=False)
    ok = _success(frame)
    for k, axis in enumerate(axes):
        ax = axs[k // ncol][k % ncol]
        lab, names = _labels(frame, axis)
        for form in forms:
            sel = frame["formulation"] == form
            rates = ok[sel].groupby(lab[sel]).mean()
            ax.plot(range(len(names)), [rates.get(n, np.nan) for n in names], "o-", label=form)
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=7)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(axis, fontsize=9)
        ax.set_ylabel("success rate")
        ax.grid(alpha=0.3)
    for k in range(len(axes), nrow * ncol):
        axs[k // ncol][k % ncol].axis("off")
    axs[0][0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: Any, path: Path) -> Path:
    def draw(tmp: Path) -> None:
        fig.savefig(tmp, dpi=90, format="png")

    out = write_atomic(path, draw)
    plt.close(fig)
    return out


def heatmap(frame: Any, a: str, b: str, path: Path) -> Path:
    """Success rate over axes ``a`` x ``b``, one panel per (formulation, finger)."""
    forms = list(dict.fromkeys(frame["formulation"]))
    fingers = sorted(frame[FINGER].dropna().unique()) if FINGER in frame else ["all"]
    la, na = _labels(frame, a)
    lb, nb = _labels(frame, b)
    ok = _success(frame)
    fig, axs = plt.subplots(
        len(forms),
        len(fingers),
        figsize=(2.2 + 2.3 * len(fingers), 0.9 + 2.1 * len(forms)),
        squeeze=False,
    )
    for i, form in enumerate(forms):
        for j, finger in enumerate(fingers):
            sel = frame["formulation"] == form
            if FINGER in frame:
                sel &= frame[FINGER] == finger
            grid = np.full((len(nb), len(na)), np.nan)
            counts = ok[sel].groupby([lb[sel], la[sel]]).agg(["mean", "size"])
            for (vb, va), row in counts.iterrows():
                grid[nb.index(vb), na.index(va)] = row["mean"]
            ax = axs[i][j]
            ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", origin="lower", aspect="auto")
            ax.set_xticks(range(len(na)), na, rotation=40, ha="right", fontsize=6)
            ax.set_yticks(range(len(nb)), nb, fontsize=6)
            ax.set_title(f"{form}: {finger}", fontsize=8)
            if i == len(forms) - 1:
                ax.set_xlabel(a, fontsize=7)
            if j == 0:
                ax.set_ylabel(b, fontsize=7)
    fig.suptitle(f"success rate (green 1, red 0, blank: no episode): {a} x {b}", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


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
    if axes:
        success_by_axis(frame, axes, folder / "success_by_axis.png")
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
