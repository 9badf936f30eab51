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


def test_the_legend_names_every_arrow_and_gif_is_said_up_front(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Every frame carries the arrows' legend (their colours, top left), and without the
    video extra the commands say before they run that the video is a GIF."""
    import numpy as np

    from qpfinger.simulation import video

    frame = video.draw_legend(np.zeros((240, 320, 3), dtype=np.uint8))
    for _, rgb in video.ARROWS:
        assert np.any(np.all(frame[:60, :60] == rgb, axis=-1)), rgb
    assert [label for label, _ in video.ARROWS] == [
        "measured direction",
        "desired direction",
        "true force (2 cm/N)",
    ]
    from qpfinger.experiments import cli

    cli._video_note()
    note = capsys.readouterr().err
    if video.video_suffix() == ".gif":
        assert "pip install 'qpfinger[video]'" in note and "GIF" in note
    else:
        assert note == ""


def test_the_camera_looks_at_the_contact_from_the_side() -> None:
    """Perpendicular to the first true contact normal's horizontal part (thumb_sphere_side:
    the arrows were behind the sphere from the fixed 60 deg view)."""
    import numpy as np

    from qpfinger.simulation.video import side_view_azimuth

    normals = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert side_view_azimuth(normals, np.array([0, 1, 1])) == pytest.approx(90.0)
    assert side_view_azimuth(normals, np.array([0, 0, 1])) == pytest.approx(180.0)
    assert side_view_azimuth(normals, np.array([1, 1, 1])) == 60.0  # vertical: the default
    assert side_view_azimuth(normals, np.zeros(3)) == 60.0  # no contact


def test_a_grasp_episode_renders_with_three_arrows_per_contact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import numpy as np

    from qpfinger.control.factory import build_grasp_controller
    from qpfinger.scenario import load_grasp_suite
    from qpfinger.simulation import video
    from qpfinger.simulation.grasp_runner import run_grasp_episode

    sc = load_grasp_suite("grasp.toml").get("pinch_thumb_index_sphere")
    sc = sc.model_copy(update={"duration": 0.5})
    log = run_grasp_episode(sc, build_grasp_controller("qp_grasp.toml", sc.fingers))
    assert log.series["q"].shape == (len(log.series["t"]), 16)
    drawn: list[np.ndarray] = []
    original = video._arrow

    def counted(scene, start, vec, rgba):  # type: ignore[no-untyped-def]
        drawn.append(np.asarray(start, dtype=float).copy())
        original(scene, start, vec, rgba)

    monkeypatch.setattr(video, "_arrow", counted)
    out = video.render_grasp_episode(sc, log, tmp_path / "grasp.mp4", fps=10, width=160, height=120)
    assert out.is_file() and out.stat().st_size > 1000
    t = log.series["t"]
    step = max(1, round(1.0 / (10 * float(np.median(np.diff(t))))))  # 10 frames per second
    frames = len(range(0, len(t), step))
    assert frames >= 4
    # measured, desired and true arrow of both contacts in every frame but the first (at
    # t = 0 no direction is measured nor a target fixed yet)
    assert 3 * 2 * (frames - 1) <= len(drawn) <= 3 * 2 * frames
    # the last frame's six arrows sit at the contacts: within a few mm of the contact points
    p_end = [log.series[f"p_contact:{f}"][-1] for f in sc.fingers]
    for start in drawn[-6:]:
        assert min(np.linalg.norm(start - p) for p in p_end) < 0.005
