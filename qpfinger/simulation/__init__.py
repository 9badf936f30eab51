"""The MuJoCo world and the closed-loop runner (the only package that imports mujoco)."""

import os as _os
import sys as _sys

# Offscreen rendering (videos) on a Linux machine without a display needs EGL, and MuJoCo
# reads MUJOCO_GL when it is first imported: choose it here unless the user did.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from qpfinger.simulation.world import SHAPES, ObjectSpec, World, WorldMismatch, WorldSettings

__all__ = ["SHAPES", "ObjectSpec", "World", "WorldMismatch", "WorldSettings"]
