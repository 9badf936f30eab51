"""Offscreen video of an episode, with the measured and desired force drawn at the contact.

The episode is replayed from its log (the controlled finger's joint angles; the other fingers
at their hold positions) and rendered with ``mujoco.Renderer``; set ``MUJOCO_GL=egl`` on a
machine without a display. Arrows: measured force direction (orange), desired direction
(green), true contact force (blue, scaled 2 cm/N); each arrow ends at the contact, as a
force of the fingertip pushing on the object. The camera looks at the contact from the
side (:func:`side_view_azimuth`), the hand and the objects are drawn translucent, so that an
arrow behind an object (a sphere) stays in view, and every frame carries the arrows' legend.
MP4 needs the extra ``video`` (``pip install "qpfinger[video]"``: imageio and its ffmpeg);
without it the video is a GIF
(:func:`video_suffix` says which; the commands say so before they run).
A grasp episode (:func:`render_grasp_episode`) replays the whole hand and the held object's
pose, with the same three arrows at every contact.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from qpfinger.exceptions import EpisodeError
from qpfinger.hand.hand_model import HandModel
from qpfinger.resources import output_file, write_atomic
from qpfinger.scenario import GraspScenario, Scenario
from qpfinger.simulation.episode_log import EpisodeLog
from qpfinger.simulation.grasp_runner import GraspEpisodeLog
from qpfinger.simulation.scenario_world import build_episode

ARROW_LENGTH = 0.03  # [m] length of the direction arrows
TRUE_FORCE_SCALE = 0.02  # [m/N]
ARROW_WIDTH = 0.002  # [m]


ARROWS = (
    ("measured direction", (255, 128, 0)),
    ("desired direction", (26, 204, 26)),
    ("true force (2 cm/N)", (51, 77, 255)),
)
"""The arrows' legend: label and colour (RGB 0-255) of each, as drawn."""
VIDEO_EXTRA_NOTE = (
    "MP4 needs the video extra (pip install 'qpfinger[video]': imageio-ffmpeg); without it "
    "the videos are GIF files"
)


def video_suffix() -> str:
    """``".mp4"`` when imageio with its ffmpeg plugin is installed, else ``".gif"``."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return ".gif"
    return ".mp4"


def side_view_azimuth(normals: np.ndarray, in_contact: np.ndarray, default: float = 60.0) -> float:
    """The camera's azimuth [deg] that looks at the contact from the side: perpendicular to
    the horizontal part of the first true contact normal, so that the arrows along the
    normal lie across the view instead of behind the object or the fingertip (``default``
    without a contact or for a vertical normal)."""
    idx = np.flatnonzero(np.asarray(in_contact) > 0.5)
    if idx.size == 0:
        return default
    n = np.asarray(normals)[idx[0]]
    if not np.all(np.isfinite(n)) or math.hypot(n[0], n[1]) < 0.2 * np.linalg.norm(n):
        return default
    return math.degrees(math.atan2(n[1], n[0])) + 90.0


def draw_legend(frame: np.ndarray) -> np.ndarray:
    """The frame (H, W, 3 uint8) with the arrows' legend in its top-left corner."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    size = max(8, frame.shape[0] // 30)
    for k, (label, rgb) in enumerate(ARROWS):
        y = 4 + k * (size + 4)
        draw.rectangle((4, y, 4 + 2 * size, y + size), fill=rgb)
        draw.text((8 + 2 * size, y - 1), label, fill=(255, 255, 255))
    return np.asarray(img)


def _rgba(rgb: tuple[int, int, int]) -> list[float]:
    return [c / 255.0 for c in rgb] + [1.0]


def _arrow(scene: mujoco.MjvScene, start: np.ndarray, vec: np.ndarray, rgba: list[float]) -> None:
    if scene.ngeom >= scene.maxgeom or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) < 1e-6:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        g,
        mujoco.mjtGeom.mjGEOM_ARROW,
        np.zeros(3),
        np.zeros(3),
        np.zeros(9),
        np.asarray(rgba, dtype=np.float32),
    )
    # the arrow ends AT the contact: a force of the fingertip pushing on the object
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, ARROW_WIDTH, start - vec, start)
    scene.ngeom += 1


def _write_video(frames: list[Any], path: Path, fps: int) -> Path:
    """The frames as MP4 (with the ``video`` extra) or GIF at ``path`` (its suffix set)."""
    if video_suffix() == ".mp4":
        import imageio.v2 as imageio

        return write_atomic(
            path.with_suffix(".mp4"),
            lambda tmp: imageio.mimwrite(tmp, frames, fps=fps),
        )
    from PIL import Image  # no imageio / no ffmpeg: GIF through Pillow

    imgs = [Image.fromarray(f) for f in frames]
    return write_atomic(
        path.with_suffix(".gif"),
        lambda tmp: imgs[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=imgs[1:],
            duration=int(1000 / fps),
            loop=0,
        ),
    )


def _renderer(m: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(m, height=height, width=width)
    except Exception as exc:  # no OpenGL platform: say how to get one
        raise EpisodeError(
            f"offscreen rendering is not available ({exc}); on a machine without a display "
            "set MUJOCO_GL=egl (or osmesa) before starting Python"
        ) from None


def render_grasp_episode(
    scenario: GraspScenario,
    log: GraspEpisodeLog,
    path: str | Path,
    fps: int = 30,
    width: int = 640,
    height: int = 480,
) -> Path:
    """Render a grasp episode's log to ``path`` (MP4, or GIF without the ``video`` extra):
    the hand at its logged joint angles, the object at its logged pose, and at each contact
    (its true contact points' mean; the estimated contact point without a true contact) the
    arrows of :data:`ARROWS`: the measured force direction, the contact's feasible target
    direction (the desired one) and the true force at :data:`TRUE_FORCE_SCALE`.

    Raises:
        OutputPathError: ``path`` is a folder or cannot be written (checked before rendering).
        EpisodeError: no offscreen rendering on this machine; a log without joint angles.
    """
    from qpfinger.simulation.grasp_world import build_grasp_episode

    path = output_file(path, "video file")
    s = log.series
    if "q" not in s:
        raise EpisodeError("the grasp log has no joint angles (series 'q'): run it again")
    hand = HandModel()
    setup = build_grasp_episode(scenario, hand)
    world = setup.world
    m, d = world.model, world.data
    body = world.object_body["object"]
    free = m.joint("object_free").qposadr[0]
    hand_geoms = np.flatnonzero(np.isin(m.geom_bodyid, world.hand_bodies))
    m.geom_rgba[hand_geoms, 3] = 0.35  # see the arrows through the fingers
    m.geom_rgba[list(world.object_geom.values()), 3] = 0.45  # ... and through the object
    renderer = _renderer(m, width, height)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = s["object_position"][0]
    cam.distance = 0.2
    cam.azimuth = 150.0
    cam.elevation = -20.0
    t = s["t"]
    fingers = [str(f) for f in scenario.fingers]
    frames: list[Any] = []
    quat = np.zeros(4)
    try:
        step = max(1, round(1.0 / (fps * max(np.median(np.diff(t)), 1e-6)))) if len(t) > 1 else 1
        for i in range(0, len(t), step):
            d.qpos[world.qpos_adr] = s["q"][i]
            R = np.asarray(s["object_rotation"][i], dtype=float)
            mujoco.mju_mat2Quat(quat, R.reshape(9))
            # the log holds the centre of mass; the free joint sets the body's frame
            d.qpos[free : free + 3] = s["object_position"][i] - R @ m.body_ipos[body]
            d.qpos[free + 3 : free + 7] = quat
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, camera=cam)
            for f in fingers:
                cs = world.contacts(f)
                origin = np.mean([c.position for c in cs], axis=0) if cs else s[f"p_contact:{f}"][i]
                if not np.all(np.isfinite(origin)):
                    continue
                for k, vec in enumerate(
                    (s[f"f_meas:{f}"][i], s[f"reference:{f}"][i], s[f"f_true:{f}"][i])
                ):
                    n = float(np.linalg.norm(vec)) if np.all(np.isfinite(vec)) else 0.0
                    if n > 0:
                        v = TRUE_FORCE_SCALE * vec if k == 2 else ARROW_LENGTH * vec / n
                        _arrow(renderer.scene, origin, v, _rgba(ARROWS[k][1]))
            frames.append(draw_legend(renderer.render()))
    finally:
        renderer.close()
    return _write_video(frames, path, fps)


def render_episode(
    scenario: Scenario,
    log: EpisodeLog,
    path: str | Path,
    fps: int = 30,
    width: int = 640,
    height: int = 480,
) -> Path:
    """Render ``log`` of ``scenario`` to ``path`` with the suffix :func:`video_suffix` gives
    (MP4, or GIF without the ``video`` extra); return the path written.

    Raises:
        OutputPathError: ``path`` is a folder or cannot be written (checked before rendering).
        EpisodeError: no offscreen rendering on this machine.
    """
    path = output_file(path, "video file")
    hand = HandModel()
    setup = build_episode(scenario, hand)
    world = setup.world
    m, d = world.model, world.data
    s = log.series
    fs = hand.description.finger_slice(scenario.finger)
    f_d = log.meta.get("desired_direction_W")
    t = s["t"]
    frames: list[Any] = []
    hand_geoms = np.flatnonzero(np.isin(m.geom_bodyid, world.hand_bodies))
    m.geom_rgba[hand_geoms, 3] = 0.35  # see the arrows through the fingers
    m.geom_rgba[list(world.object_geom.values()), 3] = 0.45  # ... and through the object
    renderer = _renderer(m, width, height)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = setup.obj.position
    cam.distance = 0.18
    cam.azimuth = side_view_azimuth(s["normal_true_W"], s["in_contact"])
    cam.elevation = -20.0
    try:
        step = max(1, round(1.0 / (fps * max(np.median(np.diff(t)), 1e-6)))) if len(t) > 1 else 1
        for i in range(0, len(t), step):
            q = setup.q_hold.copy()
            q[fs] = s["q"][i]
            d.qpos[world.qpos_adr] = q
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, camera=cam)
            cs = world.contacts(scenario.finger)
            p_tip, R = world.tip_pose(scenario.finger)
            origin = (
                np.mean([c.position for c in cs], axis=0)
                if cs
                else p_tip + R @ setup.contact_point_E
            )
            fm = s["f_meas_W"][i]
            if np.linalg.norm(fm) > 0:
                vec = ARROW_LENGTH * fm / np.linalg.norm(fm)
                _arrow(renderer.scene, origin, vec, _rgba(ARROWS[0][1]))
            if f_d is not None and s["phase"][i] >= 1:
                vec = ARROW_LENGTH * np.asarray(f_d)
                _arrow(renderer.scene, origin, vec, _rgba(ARROWS[1][1]))
            vec = TRUE_FORCE_SCALE * s["f_true_W"][i]
            _arrow(renderer.scene, origin, vec, _rgba(ARROWS[2][1]))
            frames.append(draw_legend(renderer.render()))
    finally:
        renderer.close()
    return _write_video(frames, path, fps)
