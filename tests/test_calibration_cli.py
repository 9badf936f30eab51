"""``qpfinger calibrate collect | fit | evaluate`` and their errors (exit 2, one line)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from qpfinger.calibration import CalibrationDataset, TactileCalibration
from qpfinger.cli import main


def test_collect_then_fit_reference_and_in_situ(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "data"
    assert (
        main(["calibrate", "collect", "--finger", "index", "--out", str(out), "--seed", "3"]) == 0
    )
    collected = capsys.readouterr()  # a result, like fit's: on stdout
    assert collected.out.startswith(f"wrote {out}: ") and collected.err == ""
    data = CalibrationDataset.load(out)
    assert data.finger == "index" and data.n_samples == 40 * 51
    assert data.metadata["sensor"]["seed"] == 3
    for flag, source in (([], "reference"), (["--in-situ"], "in_situ")):
        path = tmp_path / f"{source}.json"
        assert main(["calibrate", "fit", str(out), "--out", str(path), *flag]) == 0
        cal = TactileCalibration.load(path, finger="index", n_taxels=30)
        assert cal.source == source
        assert cal.fit["stats"]["training"]["direction_deg_median"] < 3.0
    assert "wrote" in capsys.readouterr().out
    assert main(["calibrate", "fit", str(out), "--out", str(tmp_path / "j.json"), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["source"] == "reference" and stats["alpha"] == 0.3


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: "), err
    return err


def test_bad_input_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(["calibrate", "fit", str(tmp_path / "none"), "--out", str(tmp_path / "c.json")]) == 2
    )
    assert "does not exist" in _error_line(capsys)
    (tmp_path / "empty").mkdir()
    assert (
        main(["calibrate", "fit", str(tmp_path / "empty"), "--out", str(tmp_path / "c.json")]) == 2
    )
    assert "calibrate collect" in _error_line(capsys)
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    assert main(["calibrate", "collect", "--finger", "index", "--out", str(a_file)]) == 2
    assert "is a file" in _error_line(capsys)
    assert main(["calibrate", "fit", str(tmp_path), "--out", str(tmp_path), "--in-situ"]) == 2
    assert "is a folder" in _error_line(capsys)
    assert (
        main(["calibrate", "fit", str(tmp_path / "empty"), "--out", "c.json", "--degree", "5"]) == 2
    )
    assert "--degree" in _error_line(capsys)
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "collect", "--finger", "pinky", "--out", str(tmp_path / "d")])
    assert exc.value.code == 2


def test_fit_refuses_a_degenerate_data_set(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "data"
    assert main(["calibrate", "collect", "--finger", "index", "--out", str(out)]) == 0
    capsys.readouterr()
    data = CalibrationDataset.load(out)
    data.subset(np.arange(120)).save(tmp_path / "few")
    assert main(["calibrate", "fit", str(tmp_path / "few"), "--out", str(tmp_path / "c.json")]) == 2
    assert "usable contacts" in _error_line(capsys)
    assert not (tmp_path / "c.json").exists()
    n = data.normal_E
    normal = data.subset(np.arange(data.n_samples))
    normal.force_E = np.einsum("ij,ij->i", data.force_E, n)[:, None] * n
    normal.save(tmp_path / "normal")
    assert (
        main(["calibrate", "fit", str(tmp_path / "normal"), "--out", str(tmp_path / "c.json")]) == 2
    )
    assert "contact normal" in _error_line(capsys)


def test_evaluate_json_has_the_documented_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate", "evaluate", "--json", "--fingers", "index", "--contacts", "6"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) == {"contacts", "raw", "reference", "in_situ"} and result["contacts"] == 6
    for reading in ("raw", "reference", "in_situ"):
        assert set(result[reading]) == {
            "direction_error_deg",
            "magnitude_rel_error",
            "magnitude_abs_error_n",
        }
        for stats in result[reading].values():
            assert set(stats) == {"median", "p95"}
            assert all(np.isfinite(v) for v in stats.values())
    assert (
        result["reference"]["direction_error_deg"]["median"]
        < result["raw"]["direction_error_deg"]["median"]
    )
