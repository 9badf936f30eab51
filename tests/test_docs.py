"""The documents say what the code does: stale statements a new user would trip over."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _doc(name: str) -> str:
    path = ROOT / name
    if not path.is_file():
        pytest.skip(f"{name} is not beside the tests (an installed package)")
    return path.read_text()


def test_the_sweep_docs_name_every_calibration_mode_random_toml_draws() -> None:
    from qpfinger.resources import read_toml, resolve_user_path

    spec = read_toml(resolve_user_path("random.toml", "sim", "sweeps"), "sweep")
    modes = spec["axes"]["sensor.calibration"]["choice"]
    text = " ".join(_doc("docs/sweeps.md").split())
    assert "until the schema has" not in text
    for mode in modes:
        assert f"`{mode}`" in text, mode


def test_docs_that_name_a_mujoco_version_name_the_installed_one() -> None:
    from qpfinger.resources import package_version

    installed = package_version("mujoco")
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        if not path.is_file():
            continue
        text = " ".join(path.read_text().split())
        named = set(re.findall(r"mujoco (\d+\.\d+\.\d+)", text))
        if named - {installed}:
            assert installed in text, (path.name, named, installed)


def test_readme_promises_only_what_the_commands_write() -> None:
    readme = _doc("README.md")
    stability = next(line for line in readme.splitlines() if "`qpfinger stability" in line)
    source = (ROOT / "qpfinger" / "experiments" / "stability_cli.py").read_text()
    if ".png" not in source:
        assert "no figures" in stability or "figures" not in stability
    for line in readme.splitlines():
        if "--video" in line and "MP4" in line:
            assert "`video` extra" in line and "GIF" in line, line
