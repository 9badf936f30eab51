"""The MuJoCo world and the closed-loop runner (the only package that imports mujoco)."""

from qpfinger.simulation.world import SHAPES, ObjectSpec, World, WorldMismatch, WorldSettings

__all__ = ["SHAPES", "ObjectSpec", "World", "WorldMismatch", "WorldSettings"]
