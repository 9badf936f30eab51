"""Offscreen video of an episode (EGL on a machine without a display)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from PIL import Image

from qpfinger.control import build_controller
from qpfinger.exceptions import OutputPathError
from qpfinger.scenario import parse_suite
from qpfinger.simulation.runner import run_episode
from qpfinger.simulation.video import render_episode


def test_an_episode_renders_to_a_video(tmp_path: Path) -> None:
    sc = parse_suite(
        {
            "scenario": [
                {
                    "name": "v",
                    "finger": "index",
                    "duration": 0.5,
                    "approach": {"q_contact": [0.0, 0.6, 0.6, 0.5]},
                }
            ]
        }
    ).scenarios[0]
    log = run_episode(sc, build_controller("paper_proportional.toml"))
    old = os.umask(0o022)
    try:
        out = render_episode(sc, log, tmp_path / "ep.mp4", fps=10, width=160, height=120)
    finally:
        os.umask(old)
    assert out.is_file() and out.stat().st_size > 1000
    assert stat.S_IMODE(out.stat().st_mode) == 0o644
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary left
    with pytest.raises(OutputPathError, match="is a folder"):
        render_episode(sc, log, tmp_path, fps=10, width=160, height=120)
    if out.suffix == ".gif":
        with Image.open(out) as im:
            assert im.n_frames >= 4
            assert im.size == (160, 120)
