"""Tests of qpfinger.experiments.run_manifest: write, read, and compare with current inputs."""

from __future__ import annotations

import hashlib
import json
from importlib import metadata
from pathlib import Path

import pytest

from qpfinger.exceptions import DataFileError
from qpfinger.experiments.run_manifest import (
    MANIFEST_FILE,
    file_sha256,
    manifest_differences,
    read_manifest,
    write_manifest,
)


@pytest.fixture
def inputs(tmp_path: Path) -> tuple[dict, list[Path]]:
    suite = tmp_path / "suite.toml"
    suite.write_text("name = 'x'\n")
    recipe = tmp_path / "recipe.toml"
    recipe.write_text("controller = 'qp'\n")
    return (
        {"suites": [str(suite)], "formulations": [str(recipe)], "seed": 0, "video": False},
        [suite, recipe],
    )


def test_write_then_read_round_trips(tmp_path: Path, inputs: tuple[dict, list[Path]]) -> None:
    values, files = inputs
    run = tmp_path / "run"
    written = write_manifest(
        run, "compare", values, files, argv=["--jobs", "2"], command_line="compare-controllers"
    )
    data = json.loads((run / MANIFEST_FILE).read_text())
    assert data["format"] == "qpfinger-run-manifest" and data["format_version"] == 1
    assert data["qpfinger_version"] == metadata.version("qpfinger")
    assert data["argv"] == ["--jobs", "2"]
    for f in files:
        assert data["files"][str(f.resolve())] == hashlib.sha256(f.read_bytes()).hexdigest()
    back = read_manifest(run)
    assert back == written
    assert back.inputs == values
    assert manifest_differences(back, "compare", {}) == []
    assert manifest_differences(back, "compare", values) == []


def test_differences_name_each_conflict(tmp_path: Path, inputs: tuple[dict, list[Path]]) -> None:
    values, files = inputs
    m = write_manifest(tmp_path / "run", "compare", values, files)
    diffs = manifest_differences(m, "compare", {"seed": 3, "formulations": ["/other.toml"]})
    assert len(diffs) == 2
    assert any(d.startswith("seed: the run used 0, now 3") for d in diffs)
    assert any(d.startswith("formulations:") and "/other.toml" in d for d in diffs)
    assert "written by 'compare', not 'sweep'" in manifest_differences(m, "sweep", {})[0]
    assert "no such input" in manifest_differences(m, "compare", {"backend": "ray"})[0]


def test_a_changed_or_missing_file_is_a_difference(
    tmp_path: Path, inputs: tuple[dict, list[Path]]
) -> None:
    values, (suite, recipe) = inputs
    m = write_manifest(tmp_path / "run", "compare", values, [suite, recipe])
    before = file_sha256(suite)
    suite.write_text("name = 'x'\n# edited\n")
    recipe.unlink()
    diffs = manifest_differences(m, "compare", {})
    assert len(diffs) == 2
    assert f"{suite.resolve()} changed since the run started (sha256 {before[:12]}" in diffs[0]
    assert f"{recipe.resolve()} is missing" in diffs[1]


def test_reading_a_folder_without_or_with_a_bad_manifest(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match=r"no manifest\.json"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST_FILE).write_text("{not json")
    with pytest.raises(DataFileError, match="cannot be read"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST_FILE).write_text(json.dumps({"format": "something else"}))
    with pytest.raises(DataFileError, match="not a qpfinger run manifest"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST_FILE).write_text(
        json.dumps({"format": "qpfinger-run-manifest", "format_version": 99})
    )
    with pytest.raises(DataFileError, match="version 99"):
        read_manifest(tmp_path)


def test_an_unreadable_input_file(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match="cannot be read"):
        write_manifest(tmp_path / "run", "compare", {}, [tmp_path / "nope.toml"])
