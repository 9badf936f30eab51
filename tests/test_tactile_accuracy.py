"""Accuracy of the tactile pipeline against MuJoCo's ground truth (issue 3, item 4).

Runs the real World: >= 200 sticking contacts of 0.2-2 N over the whole taxelised surface of
the four fingertips, pressed by a box face, a cylinder and a sphere (about 3 s).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np
import pytest

from qpfinger.exceptions import ConfigError
from qpfinger.experiments.tactile_evaluation import (
    TARGETS,
    ContactSample,
    EvaluationSettings,
    check_targets,
    collect_samples,
    format_table,
    main_evaluate,
    register_cli,
    summarise,
)
from qpfinger.tactile.taxel_layout import TaxelLayout
from qpfinger.types import FINGERS


@pytest.fixture(scope="module")
def run() -> tuple[list[ContactSample], dict[str, int]]:
    return collect_samples(EvaluationSettings())


@pytest.fixture(scope="module")
def result(run: tuple[list[ContactSample], dict[str, int]]) -> dict[str, Any]:
    return summarise(run[0])


def test_enough_contacts_over_the_whole_surface(
    run: tuple[list[ContactSample], dict[str, int]],
) -> None:
    samples, rejected = run
    assert len(samples) >= 200
    for shape in ("box", "cylinder", "sphere"):
        assert sum(s.shape == shape for s in samples) >= 50, shape
    for f in FINGERS:
        assert sum(s.finger == f for s in samples) >= 40, f
    # accepted draws are the large majority: the placement does what it is meant to
    assert sum(rejected.values()) < 0.3 * len(samples)
    for f in ("index", "thumb"):
        lay = TaxelLayout.load(f)
        assert lay.surface is not None
        pts = np.array([s.position_E for s in samples if s.finger == f])
        phi, s_arc = lay.surface.to_chart(pts)
        on_dome = s_arc < lay.surface.s_cylinder[0]
        assert 0.2 < on_dome.mean() < 0.8  # both the pad and the tip
        assert np.degrees(phi).min() < -35.0 and np.degrees(phi).max() > 35.0  # both sides
    normal = np.array([s.force_W @ s.normal_W for s in samples])
    assert normal.min() >= 0.2 and normal.max() <= 2.0
    assert normal.min() < 0.4 and normal.max() > 1.6  # the whole range is used
    tangential = np.array(
        [np.linalg.norm(s.force_W - (s.force_W @ s.normal_W) * s.normal_W) for s in samples]
    )
    assert np.median(tangential / normal) > 0.1  # sheared contacts, not only pure presses


def test_accuracy_targets(result: dict[str, Any]) -> None:
    loc = result["location_error_mm"]
    nrm = result["normal_error_deg"]
    frc = result["force_direction_error_deg"]
    assert isinstance(loc, dict) and isinstance(nrm, dict) and isinstance(frc, dict)
    assert loc["median"] <= TARGETS["location_median_mm"] == 1.5
    assert loc["p95"] <= TARGETS["location_p95_mm"] == 3.0
    assert nrm["median"] <= TARGETS["normal_median_deg"] == 5.0
    assert frc["calibrated"]["median"] <= TARGETS["force_direction_calibrated_median_deg"] == 5.0
    assert check_targets(result) == []


def test_uncalibrated_force_direction_is_reported(
    run: tuple[list[ContactSample], dict[str, int]], result: dict[str, Any]
) -> None:
    """The uncalibrated gains (shear 1.5x normal) visibly tilt the raw pseudo-force."""
    frc = result["force_direction_error_deg"]
    assert isinstance(frc, dict)
    raw = frc["uncalibrated"]["median"]
    assert math.isfinite(raw)
    assert raw > 2.0 * frc["calibrated"]["median"]
    assert all(s.raw.valid and s.calibrated.valid for s in run[0])


def test_json_shape(result: dict[str, Any]) -> None:
    assert set(result) == {
        "contacts",
        "location_error_mm",
        "normal_error_deg",
        "force_direction_error_deg",
        "by_shape_location",
    }
    per = result["by_shape_location"]
    assert set(per) <= {"box", "cylinder", "sphere"} and per
    for locs in per.values():
        assert set(locs) <= {"inside", "edge"}
        for v in locs.values():
            assert v["contacts"] > 0 and set(v["normal_error_deg"]) == {"median", "p95"}
    n_per = sum(v["contacts"] for locs in per.values() for v in locs.values())
    assert n_per == result["contacts"]
    assert set(result["location_error_mm"]) == {"median", "p95"}
    assert set(result["normal_error_deg"]) == {"median", "p95"}
    frc = result["force_direction_error_deg"]
    assert frc == {
        "calibrated": {"median": frc["calibrated"]["median"]},
        "uncalibrated": {"median": frc["uncalibrated"]["median"]},
    }
    json.dumps(result)


def test_table(run: tuple[list[ContactSample], dict[str, int]]) -> None:
    text = format_table(*run)
    assert "shape cylinder" in text and "finger thumb" in text
    assert "box inside" in text


def test_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main_evaluate(["--json", "--contacts", "8", "--seed", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["contacts"] == 8
    assert main_evaluate(["--contacts", "8"]) == 0
    assert "tactile accuracy" in capsys.readouterr().out
    with pytest.raises(ConfigError, match="--contacts"):
        main_evaluate(["--contacts", "0"])


def test_registers_as_a_qpfinger_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="qpfinger")
    register_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["tactile", "evaluate", "--json", "--contacts", "4"])
    assert args.handler(args) == 0
    assert json.loads(capsys.readouterr().out)["contacts"] == 4


def test_the_docs_table_is_what_the_evaluation_gives(result: dict[str, Any]) -> None:
    """docs/tactile.md's accuracy table (first number of each cell) equals this evaluation
    to the digits it shows: a change of the estimator or the sensor model that moves them
    must update the docs."""
    import re
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "docs" / "tactile.md"
    if not doc.is_file():
        pytest.skip("docs/ is not beside the tests (an installed package)")
    rows = {
        line.split("|")[1].strip(): line.split("|")[2].split("(")[0]
        for line in doc.read_text().splitlines()
        if line.startswith("| ") and line.count("|") == 4
    }
    loc, nrm = result["location_error_mm"], result["normal_error_deg"]
    frc = result["force_direction_error_deg"]
    want = {
        "location error, median / p95": [loc["median"], loc["p95"]],
        "normal error, median / p95": [nrm["median"], nrm["p95"]],
        "force direction, ideal (calibrated) sensor, median": [frc["calibrated"]["median"]],
        "force direction, uncalibrated raw counts, median": [frc["uncalibrated"]["median"]],
    }
    for row, values in want.items():
        shown = re.findall(r"\d+\.\d+", rows[row])
        assert len(shown) == len(values), row
        for text, value in zip(shown, values, strict=True):
            digits = len(text.split(".")[1])
            assert abs(float(text) - value) <= 0.5 * 10**-digits + 1e-9, (row, text, value)
