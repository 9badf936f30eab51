"""The report of a comparison: ``report.md``, ``metrics.json``, ``metrics.csv`` and pictures."""

from __future__ import annotations

import csv
import io
import platform
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from qpfinger.experiments.compare import EPISODE_KEYS, write_json_atomic
from qpfinger.resources import output_dir, write_atomic

CSV_WHY = ("failure_reason", "error")
"""The last columns of ``metrics.csv``: why an episode failed, or how it crashed."""

FAULT_KEYS = (
    "scenario",
    "formulation",
    "fault",
    "persistent",
    "detected",
    "time_to_detect_s",
    "recovered",
    "time_to_recover_s",
    "worst_torque_ratio",
)


def versions() -> dict[str, str]:
    """Versions of Python and the libraries that decide the numbers."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("qpfinger", "mujoco", "pin", "proxsuite", "qpsolvers", "numpy", "scikit-learn"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def _percent(v: Any) -> str:
    """A rate as README gives it: ``85%`` (``-`` without episodes)."""
    return "-" if v is None else f"{v:.0%}"


def summary_table_md(summary: dict[str, dict[str, Any]]) -> str:
    """Markdown table: one row per formulation (success rates as percentages)."""
    cols = (
        "episodes",
        "success_rate",
        "feasible",
        "success_rate_feasible",
        "infeasible",
        "success_rate_infeasible",
        "median_theta_true_final_rad",
        "p90_theta_true_final_rad",
        "median_theta_meas_final_rad",
        "contact_losses",
        "slip_episodes",
        "tick_us_median",
        "tick_us_p99",
        "force_infeasible",
        "success_rate_force_infeasible",
    )
    head = "| formulation | " + " | ".join(cols) + " |"
    sep = "|---" * (len(cols) + 1) + "|"
    rows = [
        f"| {n} | "
        + " | ".join(
            _percent(s.get(c)) if c.startswith("success_rate") else _fmt(s.get(c)) for c in cols
        )
        + " |"
        for n, s in summary.items()
    ]
    return "\n".join([head, sep, *rows, "", calibration_table_md(summary)])


def calibration_table_md(summary: dict[str, dict[str, Any]]) -> str:
    """Markdown table: one row per formulation and calibration mode, success and the TRUE
    force's direction and normal force (``compare.by_calibration``)."""
    cols = ("episodes", "success_rate", "true_direction_rate", "true_normal_force_rate")
    head = "| formulation | calibration | " + " | ".join(cols) + " |"
    sep = "|---" * (len(cols) + 2) + "|"
    rows = [
        f"| {n} | {mode} | " + " | ".join(_fmt(m.get(c)) for c in cols) + " |"
        for n, s in summary.items()
        for mode, m in (s.get("by_calibration") or {}).items()
    ]
    return "\n".join([head, sep, *rows])


def episodes_table_md(episodes: Sequence[dict[str, Any]]) -> str:
    """Markdown table: one row per episode."""
    cols = (
        "scenario",
        "formulation",
        "finger",
        "feasible",
        "calibration",
        "success",
        "theta_meas_final_rad",
        "theta_true_final_rad",
        "settle_time_s",
        "contact_losses",
        "slip_fraction",
        "normal_force_rel_error",
        "max_torque_ratio",
    )
    head = "| " + " | ".join(cols) + " | why not |"
    sep = "|---" * (len(cols) + 1) + "|"
    rows = []
    for e in episodes:
        why = e.get("error") or e.get("failure_reason") or ""
        rows.append("| " + " | ".join(_fmt(e.get(c)) for c in cols) + f" | {why} |")
    return "\n".join([head, sep, *rows])


def write_report(
    out_dir: Path,
    result: dict[str, Any],
    command_line: str,
    figures: bool = True,
) -> Path:
    """Write ``report.md``, ``metrics.json``, ``metrics.csv`` (and pictures) into ``out_dir``."""
    out_dir = output_dir(out_dir)
    write_json_atomic(out_dir / "metrics.json", result)
    table = io.StringIO(newline="")
    fields = [*EPISODE_KEYS, "reached_direction_phase", "normal_force_mean", *CSV_WHY]
    w = csv.DictWriter(table, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    for e in result["episodes"]:
        w.writerow({k: e.get(k) for k in fields})
    write_atomic(out_dir / "metrics.csv", table.getvalue())
    pics = []
    if figures:
        from qpfinger.experiments.plots import summary_bars, theta_overview
        from qpfinger.simulation.episode_log import EpisodeLog

        logs: dict[str, list[EpisodeLog]] = {f: [] for f in result["formulations"]}
        for e in result["episodes"]:
            p = out_dir / "episodes" / f"{e['suite']}__{e['scenario']}__{e['formulation']}.npz"
            if p.is_file() and not e.get("error"):
                logs.setdefault(e["formulation"], []).append(EpisodeLog.load(p))
        theta_overview(logs, out_dir / "theta_true_overview.png")
        summary_bars(result["episodes"], out_dir / "success_by_finger.png")
        pics = ["theta_true_overview.png", "success_by_finger.png"]
    lines = [
        "# qpfinger: controller comparison",
        "",
        f"Suite(s): {result['suite']}; formulations: {', '.join(result['formulations'])}.",
        "",
        "```",
        command_line,
        "```",
        "",
        "## Summary",
        "",
        summary_table_md(result["summary"]),
        "",
    ]
    for pic in pics:
        lines += [f"![{pic}]({pic})", ""]
    if result.get("faults"):
        lines += [
            "## Faults",
            "",
            "| " + " | ".join(FAULT_KEYS) + " |",
            "|---" * len(FAULT_KEYS) + "|",
        ]
        lines += [
            "| " + " | ".join(_fmt(r.get(k)) for k in FAULT_KEYS) + " |" for r in result["faults"]
        ]
        lines.append("")
    lines += [
        "## Episodes",
        "",
        episodes_table_md(result["episodes"]),
        "",
        "Per-episode figures (the paper's three panels) are in `figures/`, logs in `episodes/`.",
        "",
        "## Versions",
        "",
    ]
    lines += [f"- {k}: {v}" for k, v in versions().items()]
    return write_atomic(out_dir / "report.md", "\n".join(lines) + "\n")
