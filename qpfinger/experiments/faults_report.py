"""The faults table of a comparison: for each episode with injected faults, whether the
controller detected each fault, how fast, whether contact was recovered, the worst torque."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.simulation.episode_log import EpisodeLog

DETECTED_AS: dict[str, tuple[str, ...]] = {
    "nan_frames": ("non_finite",),
    "drop_frames": ("stale",),
    "freeze_sensor": ("frozen", "stale"),
    "saturate": ("saturated",),
    "extra_latency": ("late",),
    "noise": ("noisy",),
    "friction_drop": ("contact_unstable",),
    "bump": ("contact_unstable",),
    "solver_fail": ("solver_failure",),
    "mass_mismatch": ("model_mismatch",),
    "joint_friction": ("model_mismatch",),
    "torque_offset": ("model_mismatch",),
}
"""Which events of the loop count as detecting each injected fault."""

DETECTION_WINDOW = 0.5  # [s] after the end of a fault, a detection still counts


def fault_rows(log: EpisodeLog, formulation: str) -> list[dict[str, Any]]:
    """Rows of the faults table for one episode (empty without faults)."""
    windows = log.meta.get("faults", {})
    if not windows:
        return []
    s = log.series
    t = s["t"]
    events = log.meta.get("fault_events", [])
    tau_max = np.asarray(log.meta["limits_tau_max"])
    worst = float(np.max(np.abs(s["tau"]) / tau_max)) if len(t) else 0.0
    rows = []
    has_solver = log.meta.get("controller", {}).get("solver") is not None
    for name, (start, end) in windows.items():
        persistent = end < 0
        end = float(t[-1]) if persistent else end
        kinds = DETECTED_AS.get(name, ())
        detections = [
            e["t"]
            for e in events
            if e["what"] in kinds and start - 1e-9 <= e["t"] <= end + DETECTION_WINDOW
        ]
        detected: bool | None = bool(detections)
        if name == "solver_fail" and not has_solver:
            detected = None  # a controller without a solver: nothing to fail
        # recovered: in contact after the fault ends (a persistent fault: at the end)
        after = t > t[-1] - 0.2 if persistent else t > max(end, start) + 0.2
        recovered = bool(np.any(s["in_contact"][after] > 0.5)) if np.any(after) else False
        rows.append(
            {
                "scenario": log.meta["scenario"]["name"],
                "formulation": formulation,
                "fault": name,
                "detected": detected,
                "time_to_detect_s": (detections[0] - start) if detections else None,
                "recovered": recovered,
                "worst_torque_ratio": worst,
            }
        )
    return rows


def faults_table(out_dir: Path, episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Faults rows of every episode of a run folder."""
    rows: list[dict[str, Any]] = []
    for e in episodes:
        if e.get("error"):
            continue
        p = out_dir / "episodes" / f"{e['suite']}__{e['scenario']}__{e['formulation']}.npz"
        if p.is_file():
            log = EpisodeLog.load(p)
            rows += fault_rows(log, e["formulation"])
    return rows
