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
meantime: a contact discards the residuals of the last ``guard`` seconds. A run of
consecutive judged residuals above ``threshold`` on any joint that spans ``persistence``
seconds (the sum of the control intervals it covers) flags ``model_mismatch``. In
contact the residual also holds J^T f_ext, which the uncalibrated sensor cannot give in
Newtons, so the monitor judges free motion only (the approach).

The judged residuals also give an estimate of the torque the model misses,
``torque_bias`` = the mean of the judged residuals (an exponential average over
``bias_time`` seconds): a torque offset exactly, a wrong gravity (link masses) near the
configurations of the approach, joint friction in the direction the joints moved; it is
given once the judged residuals span ``bias_warmup`` seconds. A
controller that subtracts it from its model's h (tau = M qdd + h - bias) drives the hand it
has instead of the one it models; in contact the last free-motion estimate is held.

Every setting is a duration in seconds on the controller's clock, never a count of samples,
so that a loop at another rate judges the same spans of time (a span is reached to within
:data:`TIME_TOLERANCE`, the round-off of summed time differences).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FingerKinematics, FloatArray

TIME_TOLERANCE = 1e-9
"""[s] a span of summed control intervals within this of a duration has reached it."""


class ModelResidualMonitor:
    """Free-motion torque residual of one finger (see the module docstring).

    Args:
        damping: (nv,) joint damping of the model [N m s/rad]; its length is the finger's
            joint count (the model's, never a constant).
        threshold: residual that counts as a mismatch [N m] (0.004: 5 times the residual of a
            matching model; 1-2 % of the torque caps).
        persistence: span [s] of consecutive judged residuals above the threshold before
            flagging (0.009: 3 control intervals at 333 Hz).
        guard: age [s] a residual must reach, with no contact seen, before it is judged
            (0.05: the sensor's latency and sampling, with margin for 20 ms of extra latency).
        bias_time: time constant of the average behind ``torque_bias`` [s].
        bias_warmup: span [s] of judged residuals before ``torque_bias`` is given (0.03: 10
            control intervals at 333 Hz).

    Raises:
        InputError: a setting that is not a finite number in its range (the message names
            it), or damping that is not a finite vector.
    """

    def __init__(
        self,
        damping: FloatArray,
        threshold: float = 0.004,
        persistence: float = 0.009,
        guard: float = 0.05,
        bias_time: float = 0.05,
        bias_warmup: float = 0.03,
    ) -> None:
        settings = {
            "threshold": (threshold, "> 0 [N m]", False),
            "persistence": (persistence, "> 0 [s]", False),
            "guard": (guard, ">= 0 [s]", True),
            "bias_time": (bias_time, "> 0 [s]", False),
            "bias_warmup": (bias_warmup, "> 0 [s]", False),
        }
        for key, (value, valid, zero_ok) in settings.items():
            ok = (
                isinstance(value, int | float) and not isinstance(value, bool)
                and math.isfinite(value) and (value >= 0.0 if zero_ok else value > 0.0)
            )  # fmt: skip
            if not ok:
                raise InputError(
                    f"ModelResidualMonitor {key} must be a finite number {valid}, got {value!r}"
                )
        self.damping = np.asarray(damping, dtype=float)
        if self.damping.ndim != 1 or not np.all(np.isfinite(self.damping)):
            raise InputError(
                f"ModelResidualMonitor needs damping as a finite vector of the finger's joints "
                f"[N m s/rad], got shape {self.damping.shape}"
            )
        self.threshold = float(threshold)
        self.persistence = float(persistence)
        self.guard = float(guard)
        self.bias_time = float(bias_time)
        self.bias_warmup = float(bias_warmup)
        self.reset()

    def reset(self) -> None:
        """Forget the episode."""
        self._v_prev: FloatArray | None = None
        nv = self.damping.shape[0]
        self._M_prev = np.zeros((nv, nv))
        self._h_prev = np.zeros(nv)
        self._t_prev = 0.0
        self._pending: deque[tuple[float, bool, FloatArray, float]] = deque()
        self._run = 0.0  # [s] the span of the current run above the threshold
        self.flagged = False
        self.last_residual = np.zeros(nv)
        self._bias = np.zeros(nv)
        self._bias_n = 0
        self._bias_span = 0.0  # [s] the span of the judged residuals in the average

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
            self._run = 0.0
        elif self._v_prev is not None and tau_held is not None and t > self._t_prev:
            qdd = (v - self._v_prev) / (t - self._t_prev)
            M = 0.5 * (kin.M + self._M_prev)
            h = 0.5 * (kin.h + self._h_prev)
            tau = np.asarray(tau_held, dtype=float)
            r = M @ qdd + h + self.damping * 0.5 * (v + self._v_prev) - tau
            self.last_residual = r
            finite = bool(np.all(np.isfinite(r)))
            above = finite and float(np.max(np.abs(r))) > self.threshold
            self._pending.append((t, above, r if finite else np.zeros(0), t - self._t_prev))
        while self._pending and self._pending[0][0] <= t - self.guard:
            _, above, r_old, dt = self._pending.popleft()
            self._run = self._run + dt if above else 0.0
            if self._run >= self.persistence - TIME_TOLERANCE:
                self.flagged = True
            if r_old.shape == self._bias.shape:
                # exponential average over bias_time (the first samples: their mean)
                self._bias_n += 1
                self._bias_span += dt
                a = max(dt / self.bias_time, 1.0 / self._bias_n)
                self._bias += min(a, 1.0) * (r_old - self._bias)
        self._v_prev = np.array(v, dtype=float)
        self._M_prev = np.array(kin.M, dtype=float)
        self._h_prev = np.array(kin.h, dtype=float)
        self._t_prev = t
        return self.flagged

    @property
    def torque_bias(self) -> FloatArray | None:
        """The torque the model misses in free motion [N m] (see the module docstring), None
        before the judged residuals span ``bias_warmup`` seconds."""
        ready = self._bias_span >= self.bias_warmup - TIME_TOLERANCE
        return self._bias.copy() if ready else None
