"""Command-line errors: exit code 2 and one clear line, no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        timeout=300,
    )


def _assert_clean_error(out: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr
    lines = [x for x in out.stderr.strip().splitlines() if x]
    assert len(lines) == 1, out.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_unknown_suite(tmp_path: Path) -> None:
    _assert_clean_error(
        _run("compare", "--suite", str(tmp_path / "nope.toml")), "nope.toml", "not found"
    )


def test_unknown_formulation(tmp_path: Path) -> None:
    _assert_clean_error(
        _run("compare", "--formulation", "nope.toml", "--out", str(tmp_path)), "nope.toml"
    )


def test_malformed_suite(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[[scenario]\n")
    _assert_clean_error(
        _run("compare", "--suite", str(bad), "--out", str(tmp_path)), "not valid TOML"
    )


def test_formulation_with_unknown_controller(tmp_path: Path) -> None:
    f = tmp_path / "f.toml"
    f.write_text('controller = "magic"\n')
    _assert_clean_error(
        _run("compare", "--formulation", str(f), "--out", str(tmp_path)), "paper_proportional", "qp"
    )


@pytest.mark.parametrize("jobs", ["0", "-3"])
def test_bad_jobs(tmp_path: Path, jobs: str) -> None:
    _assert_clean_error(_run("compare", "--jobs", jobs, "--out", str(tmp_path)), "--jobs")


def test_run_unknown_scenario(tmp_path: Path) -> None:
    _assert_clean_error(
        _run(
            "run",
            "default.toml",
            "--scenario",
            "nope",
            "--formulation",
            "paper_proportional.toml",
            "--out",
            str(tmp_path),
        ),
        "unknown scenario",
        "index_flat_pad",
    )


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    out = _run("--debug", "compare", "--suite", str(tmp_path / "nope.toml"))
    assert out.returncode != 0 and "Traceback" in out.stderr
