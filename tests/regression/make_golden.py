"""Regenerate ``golden_metrics.json`` of the regression suite (run after an intended change)."""

from __future__ import annotations

import json
from pathlib import Path

from qpfinger.control.factory import default_formulations
from qpfinger.experiments.compare import make_jobs, run_jobs
from qpfinger.scenario import load_suite

KEYS = (
    "scenario",
    "formulation",
    "success",
    "contact_losses",
    "theta_meas_final_rad",
    "theta_true_final_rad",
    "normal_force_rel_error",
    "slip_fraction",
    "slip_distance_mm",
    "solver_failures",
    "friction_ratio_max",
)

if __name__ == "__main__":
    forms = [p for p in default_formulations() if p.stem in ("paper_proportional", "qp_direction")]
    results = run_jobs(make_jobs([load_suite("regression.toml")], forms), out_dir=None, n_jobs=2)
    out = {"episodes": [{k: e[k] for k in KEYS} for e in results]}
    Path(__file__).with_name("golden_metrics.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
