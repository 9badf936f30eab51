"""Detects a mismatch between the controller's model of the hand and the hand it drives.

In free motion (no contact), the model predicts the joint torques that produce the measured
motion: tau_model = M(q) qdd + h(q, v) + D v (D the joint damping). The residual

    r = tau_model - tau_commanded

is zero for a perfect model (about 1e-3 N m here, the error of the trapezoid below) and grows
with wrong masses (r ~ Delta M qdd + Delta g), joint friction (r ~ tau_f sign(v)) and torque
offsets (r ~ -offset). Over each control interval, qdd is the finite difference of the joint
velocities, M, h and v are averaged over its two ends (trapezoid), and tau_commanded is the
torque held over it.

A contact that the tactile sensor has not reported yet (latency, sampling) also makes r large,
so residuals are judged only ``guard`` seconds later, and only if no contact was seen in the
meantime: a contact discards the residuals of the last ``guard`` seconds. ``persistence``
consecutive judged residuals above ``threshold`` on any joint flag ``model_mismatch``. In
contact the residual also holds J^T f_ext, which the uncalibrated sensor cannot give in
Newtons, so the monitor judges free motion only (the approach).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FingerKinematics, FloatArray


class ModelResidualMonitor:
    """Free-motion torque residual of one finger (see the module docstring).

    Args:
        damping: (4,) joint damping of the model [N m s/rad].
        threshold: residual that counts as a mismatch [N m] (0.004: 5 times the residual of a
            matching model; 1-2 % of the torque caps).
        persistence: consecutive judged residuals above the threshold before flagging.
        guard: age [s] a residual must reach, with no contact seen, before it is judged
            (0.05: the sensor's latency and sampling, with margin for 20 ms of extra latency).
    """

    def __init__(
        self,
        damping: FloatArray,
        threshold: float = 0.004,
        persistence: int = 3,
        guard: float = 0.05,
    ) -> None:
        if not (threshold > 0 and persistence >= 1 and guard >= 0):
            raise InputError(
                "ModelResidualMonitor needs threshold > 0 [N m], persistence >= 1, guard >= 0 [s]"
            )
        self.damping = np.asarray(damping, dtype=float)
        self.threshold = float(threshold)
        self.persistence = int(persistence)
        self.guard = float(guard)
        self.reset()

    def reset(self) -> None:
        """Forget the episode."""
        self._v_prev: FloatArray | None = None
        self._M_prev = np.zeros((4, 4))
        self._h_prev = np.zeros(4)
        self._t_prev = 0.0
        self._pending: deque[tuple[float, bool]] = deque()
        self._run = 0
        self.flagged = False
        self.last_residual = np.zeros(4)

    def update(
        self, t: float, kin: FingerKinematics, tau_held: FloatArray | None, free_motion: bool
    ) -> bool:
        """Judge the control interval that ends at ``t`` [s].

        Args:
            t: time now [s].
            kin: the finger's model at the state now.
            tau_held: the torque [N m] applied over the interval that ends now (None at the
                first tick).
            free_motion: False when the loop sees a contact (or cannot trust its sensor).

        Returns:
            True once the residual has shown a mismatch (sticky for the episode).
        """
        v = kin.v
        if not free_motion:
            self._pending.clear()
            self._run = 0
        elif self._v_prev is not None and tau_held is not None and t > self._t_prev:
            qdd = (v - self._v_prev) / (t - self._t_prev)
            M = 0.5 * (kin.M + self._M_prev)
            h = 0.5 * (kin.h + self._h_prev)
            tau = np.asarray(tau_held, dtype=float)
            r = M @ qdd + h + self.damping * 0.5 * (v + self._v_prev) - tau
            self.last_residual = r
            above = bool(np.all(np.isfinite(r)) and float(np.max(np.abs(r))) > self.threshold)
            self._pending.append((t, above))
        while self._pending and self._pending[0][0] <= t - self.guard:
            _, above = self._pending.popleft()
            self._run = self._run + 1 if above else 0
            if self._run >= self.persistence:
                self.flagged = True
        self._v_prev = np.array(v, dtype=float)
        self._M_prev = np.array(kin.M, dtype=float)
        self._h_prev = np.array(kin.h, dtype=float)
        self._t_prev = t
        return self.flagged
