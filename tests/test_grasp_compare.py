"""compare-controllers on a grasp suite: the hand QP beside the per-finger baseline, the
report with its per-contact table."""

from __future__ import annotations

import json
from pathlib import Path

from qpfinger.cli import _run
from qpfinger.cli import build_parser as _parser

SUITE = """kind = "grasp"
[[scenario]]
name = "short_pinch"
duration = 0.4
fingers = ["thumb", "index"]
object = { shape = "sphere", size = [0.02], mass = 0.05, friction = 0.8 }
sensor = { calibration = "ideal" }
contacts.thumb = { target = { frame = "normal", angle = 0.0, normal_force = 1.0 } }
contacts.index = { target = { frame = "normal", angle = 0.0, normal_force = 1.0 } }
"""


def test_compare_controllers_runs_a_grasp_suite(tmp_path: Path) -> None:
    suite = tmp_path / "pinch.toml"
    suite.write_text(SUITE)
    out = tmp_path / "run"
    code = _run(_parser(), ["compare", "--suite", str(suite), "--out", str(out), "--quiet",
                            "--json", str(tmp_path / "m.json")])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "grasp_summary.json").read_text())
    assert {"qp_grasp", "paper_proportional"} <= set(summary)
    qp = summary["qp_grasp"]
    assert qp["episodes"] == 1 and qp["dropped"] == 0 and qp["errors"] == 0
    episodes = json.loads((tmp_path / "m.json").read_text())["episodes"]
    grasp = next(e for e in episodes if e["formulation"] == "qp_grasp")
    assert grasp["object_position_drift_mm"] < 2.0
    assert [c["finger"] for c in grasp["contacts"]] == ["thumb", "index"]
    report = (out / "report.md").read_text()
    assert "| short_pinch | qp_grasp |" in report and "| thumb |" in report
    # the picture of the grasp, with a force arrow per contact
    assert "![short_pinch qp_grasp](figures/short_pinch__qp_grasp.png)" in report
    png = out / "figures" / "short_pinch__qp_grasp.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
