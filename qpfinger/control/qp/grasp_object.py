"""A free object held by several contacts: its estimated inertia and its state at this tick.

A :class:`GraspObject` is to a grasp what a :class:`~qpfinger.control.qp.Chain` is to a
finger: the formulation's variable ``accel:<name>`` is its 6-D acceleration
a_o = [a_c; alpha] in {W} (a_c the acceleration of its centre of mass c [m/s^2], alpha its
angular acceleration [rad/s^2]), and at every tick :meth:`GraspObject.update` gives it its
pose and twist (c, R_WO, v_c, omega), which its blocks read:
:class:`~qpfinger.control.qp.ObjectDynamics` (its Newton-Euler equation over the contact
forces), :class:`~qpfinger.control.qp.ContactHold` (each contact point held to it) and
:class:`~qpfinger.control.qp.ObjectPoseTask` (its pose held or tracked).

The mass and inertia are the controller's ESTIMATE (a scenario field, like the friction
estimate): the world's object may differ from it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from qpfinger.control.qp.chain import ContactLike
from qpfinger.exceptions import ConfigError, InputError
from qpfinger.types import FloatArray

STANDARD_GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity in {W} [m/s^2] (MuJoCo's default)."""


class GraspObject:
    """A held object of a formulation (see the module docstring).

    Args:
        name: the object's name (its acceleration variable is ``accel:<name>``).
        contacts: the contacts that hold it (each on its own chain), in the order of their
            rows in the object's blocks.
        mass: estimated mass m [kg].
        inertia: estimated (3, 3) inertia about the centre of mass, in the object's frame {O}
            [kg m^2] (symmetric positive definite); default that of a solid sphere of the
            mass and 2 cm radius.
        gravity: (3,) gravity in {W} [m/s^2].

    Attributes:
        position: (3,) centre of mass c in {W} [m].
        rotation: (3, 3) orientation R_WO of {O} in {W}.
        velocity: (3,) velocity of the centre of mass v_c in {W} [m/s].
        angular_velocity: (3,) angular velocity omega in {W} [rad/s].
        inertia_W: (3, 3) the inertia about c in {W}, R_WO I_O R_WO^T [kg m^2].
        reference_position, reference_rotation: the pose the pose task holds (set by
            :meth:`start`, or by a tracking caller).
    """

    def __init__(
        self,
        name: str,
        contacts: Sequence[ContactLike],
        mass: float = 0.1,
        inertia: FloatArray | None = None,
        gravity: FloatArray | None = None,
    ) -> None:
        self.name = str(name)
        self.contacts = tuple(contacts)
        if not self.contacts:
            raise ConfigError(f"object {self.name!r} needs at least one contact")
        chains = [c.chain for c in self.contacts]
        if len({id(c) for c in chains}) != len(chains):
            raise ConfigError(f"object {self.name!r}: two of its contacts are on the same chain")
        self.gravity = np.array(STANDARD_GRAVITY if gravity is None else gravity, dtype=float)
        if self.gravity.shape != (3,) or not np.isfinite(self.gravity).all():
            raise ConfigError(f"object {self.name!r}: gravity must be 3 finite numbers")
        self.mass = 0.1
        self.inertia_O = np.eye(3)
        self.set_inertia(mass, inertia)
        self.position = np.zeros(3)
        self.rotation = np.eye(3)
        self.velocity = np.zeros(3)
        self.angular_velocity = np.zeros(3)
        self.inertia_W = self.inertia_O.copy()
        self.reference_position = np.zeros(3)
        self.reference_rotation = np.eye(3)

    @property
    def accel(self) -> str:
        """Name of its acceleration variable."""
        return f"accel:{self.name}"

    def set_inertia(self, mass: float, inertia: FloatArray | None = None) -> None:
        """Set the estimated mass [kg] and inertia about the centre of mass in {O} [kg m^2]
        (None: a solid sphere of 2 cm radius, 2/5 m r^2).

        Raises:
            ConfigError: mass not finite and > 0, inertia not symmetric positive definite.
        """
        if not (math.isfinite(mass) and mass > 0.0):
            raise ConfigError(f"object {self.name!r}: mass must be finite and > 0, got {mass!r}")
        I_O = (
            np.eye(3) * 0.4 * mass * 0.02**2
            if inertia is None
            else np.array(inertia, dtype=float).reshape(3, 3)
        )
        if (
            not np.isfinite(I_O).all()
            or not np.allclose(I_O, I_O.T, rtol=0.0, atol=1e-12 * float(np.abs(I_O).max()))
            or np.linalg.eigvalsh(0.5 * (I_O + I_O.T)).min() <= 0.0
        ):
            raise ConfigError(
                f"object {self.name!r}: inertia must be a symmetric positive definite 3x3 "
                f"matrix [kg m^2], got {I_O.tolist()}"
            )
        self.mass = float(mass)
        self.inertia_O = 0.5 * (I_O + I_O.T)

    def update(
        self,
        position: FloatArray,
        rotation: FloatArray,
        velocity: FloatArray,
        angular_velocity: FloatArray,
    ) -> None:
        """This tick's pose and twist of the object (see the attributes; {W}, SI units).

        Raises:
            InputError: an array of the wrong shape or not finite (nothing is kept then).
        """
        p = np.asarray(position, dtype=float)
        R = np.asarray(rotation, dtype=float)
        v = np.asarray(velocity, dtype=float)
        w = np.asarray(angular_velocity, dtype=float)
        if (
            p.shape != (3,) or R.shape != (3, 3) or v.shape != (3,) or w.shape != (3,)
            or not (np.isfinite(p).all() and np.isfinite(R).all() and np.isfinite(v).all()
                    and np.isfinite(w).all())
        ):  # fmt: skip
            raise InputError(
                f"object {self.name!r}: the pose and twist must be finite arrays: position "
                "(3,), rotation (3, 3), velocity (3,), angular_velocity (3,)"
            )
        self.position[:] = p
        self.rotation[:] = R
        self.velocity[:] = v
        self.angular_velocity[:] = w
        self.inertia_W[:] = R @ self.inertia_O @ R.T

    def start(self) -> None:
        """Hold the pose it has now (the pose task's reference)."""
        self.reference_position[:] = self.position
        self.reference_rotation[:] = self.rotation

    def point_velocity(self, point: FloatArray) -> FloatArray:
        """Velocity of the object's material point at ``point`` in {W}: v_c + omega x (p - c)
        [m/s]."""
        return self.velocity + np.cross(self.angular_velocity, np.asarray(point) - self.position)

    def gravity_wrench(self) -> FloatArray:
        """(6,) the wrench gravity exerts about c, [m g; 0] [N, N m]."""
        return np.concatenate([self.mass * self.gravity, np.zeros(3)])
