"""The largest normal force a finger can press in its current pose.

At rest the finger that presses the force f on the world (f = -f_ext, f_ext the world's force
on it) needs the joint torques

    tau(f) = g(q) - b + J_v(q)^T f,

with g the model's gravity torques, b the torque the model misses (``torque_bias``, zero
without one) and J_v the contact point's linear Jacobian. A force target is a direction
d (the desired direction, or the closest direction on the friction cone about the contact
normal n when the desired one leaves it: the force the controller is asked for) and a normal
force f_n, so f = s d with s = f_n / (d . n). Each joint's torque box

    -(T_i - u_i) <= tau_i(s d) <= T_i - u_i,

T_i the torque cap times the share the controller may use and u_i the friction the joint
must still overcome (the identified Coulomb friction; zero without one), is an interval of s:
with a = J_v^T d and c = g - b, joint i bounds s by (T_i - u_i - c_i) / a_i when a_i > 0 and
by (-(T_i - u_i) - c_i) / a_i when a_i < 0. The largest normal force along d is

    f_n,max = (d . n) min_i (bound_i),

zero when the pose cannot even hold itself (c already outside a box). The joint that gives
the minimum is the one that saturates first (``binding_joint``). It is a closed form: no LP,
a few microseconds; the quasi-static assumption holds in the force phases, where the finger
barely moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.geometry import closest_direction_in_cone
from qpfinger.types import FloatArray


@dataclass(frozen=True)
class ForceBound:
    """The normal-force bound of a pose and a direction.

    Attributes:
        max_normal_force: f_n,max [N] (inf when no joint bounds it).
        direction_W: the unit direction d the bound is along (on or inside the cone).
        binding_joint: index of the joint that saturates first (-1: none).
    """

    max_normal_force: float
    direction_W: FloatArray
    binding_joint: int


class ForceFeasibility:
    """Normal-force bound through the torque box and the contact Jacobian (module docstring).

    Args:
        torque_share: the share of the torque caps the bound may use [-] (0.9: the force
            loops keep a tenth of the caps to correct with).
    """

    def __init__(self, torque_share: float = 0.9) -> None:
        if not (math.isfinite(torque_share) and 0.0 < torque_share <= 1.0):
            raise InputError(f"torque_share must be in (0, 1], got {torque_share!r}")
        self.torque_share = float(torque_share)

    def bound(
        self,
        J_v: FloatArray,
        g: FloatArray,
        tau_max: FloatArray,
        normal_W: FloatArray,
        direction_W: FloatArray,
        mu: float,
        torque_bias: FloatArray | None = None,
        friction: FloatArray | None = None,
    ) -> ForceBound:
        """f_n,max along the direction target (clamped to the cone of ``mu`` about
        ``normal_W``, both in {W}).

        Args:
            J_v: (3, n) contact point Jacobian.
            g: (n,) gravity torques [N m].
            tau_max: (n,) torque caps [N m].
            normal_W: contact normal n (pointing along the pressing force).
            direction_W: desired force direction.
            mu: friction coefficient of the cone [-].
            torque_bias: (n,) torques the model misses [N m] (None: zero).
            friction: (n,) friction the joints must overcome [N m] (None: zero).

        Raises:
            InputError: non-finite inputs, a zero direction or normal, a negative ``mu``.
        """
        J = np.asarray(J_v, dtype=float)
        n_j = J.shape[1] if J.ndim == 2 else -1
        arrays = [J, np.asarray(g, dtype=float), np.asarray(tau_max, dtype=float)]
        if J.shape != (3, n_j) or arrays[1].shape != (n_j,) or arrays[2].shape != (n_j,):
            raise InputError("force bound needs J_v (3, n), g (n,), tau_max (n,)")
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise InputError("force bound needs finite J_v, g and tau_max")
        d, _ = closest_direction_in_cone(direction_W, normal_W, mu)
        n = np.asarray(normal_W, dtype=float) / float(np.linalg.norm(normal_W))
        c = arrays[1] - (0.0 if torque_bias is None else np.asarray(torque_bias, dtype=float))
        u = np.zeros(n_j) if friction is None else np.nan_to_num(np.asarray(friction, float))
        T = np.maximum(self.torque_share * arrays[2] - np.abs(u), 0.0)
        a = J.T @ d
        best, joint = math.inf, -1
        for i in range(n_j):
            if abs(c[i]) > T[i]:
                return ForceBound(0.0, d, i)
            if a[i] > 1e-12:
                s = (T[i] - c[i]) / a[i]
            elif a[i] < -1e-12:
                s = (-T[i] - c[i]) / a[i]
            else:
                continue
            if s < best:
                best, joint = s, i
        dn = float(d @ n)
        return ForceBound(best * dn if math.isfinite(best) else math.inf, d, joint)
