"""The external joint torque of one finger from its joints alone: a generalized-momentum
observer (De Luca and Mattone, ICRA 2003; Haddadin, De Luca and Albu-Schaeffer, "Robot
Collisions: A Survey on Detection, Isolation, and Identification", IEEE T-RO 2017).

With the model's dynamics M(q) qdd + C(q, v) v + g(q) + D v = tau + tau_ext (D the joint
damping, armature in M) and the generalized momentum p = M v, the property
dM/dt = C + C^T gives dp/dt = tau + tau_ext + C^T v - g - D v. The residual

    r(t) = K_O (p(t) - p(0) - int_0^t (tau + C^T v - g - D v + r) ds)

then obeys dr/dt = K_O (tau_ext - r): a first-order low-pass of the external torque with the
time constant 1/K_O [s], with no joint acceleration. A step of tau_ext is followed as
1 - exp(-K_O t) (63 % after 1/K_O, 2 % left after 4/K_O); at rest r equals tau_ext.

Discretely, over each control interval [t_{k-1}, t_k] of length dt, the torque held over it
(tau) and the trapezoid of the model's terms give the external impulse of the interval

    w_k = p_k - p_{k-1} - tau dt - (M_k - M_{k-1}) v_mid + (h_mid + D v_mid) dt,

since C^T v - g = dM/dt v - h (h = C v + g, the model's ``FingerKinematics.h``): the observer
needs only the M and h the controller already has, no Coriolis matrix. The filter is advanced
exactly for a tau_ext constant over the interval,

    r_k = r_{k-1} + (1 - exp(-K_O dt)) (w_k / dt - r_{k-1}),

which is the continuous observer for dt -> 0 and stable for any K_O dt.

What r holds is everything the model does not explain: the contact's J^T f_ext (f_ext the
force of the world ON the finger), and the joint friction, torque offsets and mass errors of
the hand (which :class:`~qpfinger.perception.FrictionIdentifier` fits in free motion). A real
hand gives the observer the same inputs: joint positions, velocities and the torques sent.
A residual that grows beyond ``divergence`` [N m] (a model far from the hand, a hand that
does not apply the torques sent) marks the observer ``diverged``; it restarts from the state
of that tick and says so (``diverged`` stays True for the episode).
"""

from __future__ import annotations

import math

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.jit import kernel
from qpfinger.types import FingerKinematics, FloatArray


@kernel
def _observer_step(
    out: FloatArray, r: FloatArray, M: FloatArray, v: FloatArray, h: FloatArray,
    M_prev: FloatArray, v_prev: FloatArray, h_prev: FloatArray, tau: FloatArray,
    damping: FloatArray, dt: float, a: float,
) -> float:  # fmt: skip
    """One interval of the observer (module docstring): ``out[:n]`` the new residual
    r_k = r_{k-1} + a (w_k / dt - r_{k-1}), ``out[n:]`` the impulse rate w_k / dt, with
    w_k = p_k - p_{k-1} - tau dt - (M_k - M_{k-1}) v_mid + (h_mid + D v_mid) dt. Returns
    max |r_k| (NaN when any entry is not finite)."""
    n = v.shape[0]
    peak = 0.0
    bad = False
    for i in range(n):
        w = 0.0
        for j in range(n):
            vm = 0.5 * (v[j] + v_prev[j])
            w += M[i, j] * v[j] - M_prev[i, j] * v_prev[j] - (M[i, j] - M_prev[i, j]) * vm
        vmi = 0.5 * (v[i] + v_prev[i])
        w += (0.5 * (h[i] + h_prev[i]) + damping[i] * vmi - tau[i]) * dt
        rate = w / dt
        out[n + i] = rate
        ri = r[i] + a * (rate - r[i])
        out[i] = ri
        if ri != ri:  # NaN
            bad = True
        elif abs(ri) > peak:
            peak = abs(ri)
    return math.nan if bad else peak


class MomentumObserver:
    """Generalized-momentum observer of one finger's external joint torque [N m].

    Args:
        damping: the model's joint damping D [N m s/rad], shape (n,).
        gain: K_O [1/s] (50: a 20 ms time constant, 6 ticks at 333 Hz; the tactile stream
            at 150 Hz with its low-pass lags 30-40 ms).
        divergence: |r| [N m] beyond which the observer is judged diverged (default: 2 N m,
            several times any finger's torque cap).
    """

    def __init__(self, damping: FloatArray, gain: float = 50.0, divergence: float = 2.0) -> None:
        d = np.asarray(damping, dtype=float)
        if d.ndim != 1 or not np.all(np.isfinite(d)) or np.any(d < 0):
            raise InputError(f"observer damping must be a finite vector >= 0, got {damping!r}")
        if not (math.isfinite(gain) and gain > 0 and math.isfinite(divergence) and divergence > 0):
            raise InputError(
                f"observer needs gain > 0 [1/s] and divergence > 0 [N m], got {gain!r}, "
                f"{divergence!r}"
            )
        self.damping = d
        self.gain = float(gain)
        self.divergence = float(divergence)
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next update only takes the state."""
        n = self.damping.shape[0]
        self._t: float | None = None
        self._out = np.zeros(2 * n)
        self._M = np.zeros((n, n))
        self._v = np.zeros(n)
        self._h = np.zeros(n)
        self.residual = np.zeros(n)
        self.impulse_rate = np.zeros(n)  # w_k / dt of the last interval [N m]
        self.diverged = False
        self.ready = False

    def update(self, t: float, kin: FingerKinematics, tau_held: FloatArray | None) -> FloatArray:
        """Advance the observer to ``t`` [s] and return r, the external torque [N m] (a new
        array each interval; the caller may keep it). The kinematics' M, v, h are kept, not
        copied: a :class:`~qpfinger.types.FingerKinematics` is not changed after it is made.

        Args:
            t: time now [s].
            kin: the finger's model at the state now (M, h, v).
            tau_held: the torque [N m] applied over the interval that ends now (None at the
                first tick: the observer only takes the state).
        """
        M, v, h = kin.M, kin.v, kin.h
        last = self._t
        if last is not None and tau_held is not None and t > last:
            dt = t - last
            tau = np.asarray(tau_held, dtype=float)
            out = self._out
            peak = _observer_step(out, self.residual, M, v, h, self._M, self._v, self._h, tau,
                                  self.damping, dt, 1.0 - math.exp(-self.gain * dt))  # fmt: skip
            n = self.damping.shape[0]
            r = out[:n]
            if not peak <= self.divergence:  # NaN fails the comparison
                self.diverged = True
                self.residual = np.zeros(n)
                self.impulse_rate = np.zeros(n)
                self.ready = False
            else:
                self.residual = r.copy()
                self.impulse_rate = out[n:].copy()
                self.ready = True
        self._t = t
        self._M = M
        self._v = v
        self._h = h
        return self.residual
