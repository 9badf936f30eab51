"""Joint friction of one finger identified from its free motion, through the momentum observer.

In free motion the external torque the :class:`~qpfinger.perception.MomentumObserver` sees is
what the model misses. Per joint i, with s = sign(v_i):

    tau_ext,i = -F_c,i s - F_v,i v_i + b_i,

F_c the Coulomb friction [N m], F_v the viscous friction beyond the model's damping
[N m s/rad] and b a constant the model misses (a torque offset; a gravity error, constant
near the approach's configurations). The regressors are taken per control interval from the
observer's unfiltered impulse rate w/dt (the interval's mean external torque: no lag, so a
reversal of the motion is not smeared) and the interval's mean velocity; intervals slower than
``v_min`` [rad/s] (sticking, where Coulomb friction takes any value in [-F_c, F_c]) or whose
velocity changes sign are skipped. As for the model monitor, an interval enters the fit only
``guard`` seconds later, and only if no contact was seen meanwhile (a contact the sensor has
not reported yet would read as friction). The fit is the least-squares solution of the accumulated
normal equations (3 x 3 per joint, O(1) per tick).

What can be told apart depends on the motion:

- the joint moved both ways (``min_samples`` intervals each way): F_c, F_v and b are
  separated (``converged``);
- it moved one way only: the sign and the constant are the same regressor, so only their sum
  in that direction, b - F_c s, is known (reported as ``one_way``, F_c not identified; the
  controller may still subtract it while the joint keeps moving that way);
- a fit whose friction would push the motion (F_c or F_v v below zero beyond three times the
  fit's residual) is confounded (a mass error's M qdd grows with v in an approach): it is
  not ``converged``;
- too little motion: nothing is identified (``samples`` says how little).

In contact the joints stick (v ~ 0): Coulomb friction is then a torque of unknown sign
bounded by F_c, not a term to subtract; the identification keeps the free motion's result.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def _accumulate(
    A: FloatArray, b: FloatArray, yy: FloatArray, pos: FloatArray, neg: FloatArray,
    v_prev: FloatArray, v: FloatArray, y: FloatArray, v_min: float,
) -> bool:  # fmt: skip
    """Add one interval's regressors x = [sign(v_mid), v_mid, 1] and target y to the normal
    equations of the joints it qualifies for (|v_mid| > v_min, no sign change, y finite and
    non-zero); True when any joint took it."""
    took = False
    for i in range(v.shape[0]):
        vm = 0.5 * (v[i] + v_prev[i])
        # NaN fails every comparison (a non-finite velocity or torque is skipped)
        if not (abs(vm) > v_min and v[i] * v_prev[i] > 0.0 and y[i] != 0.0 and abs(y[i]) < 1e30):
            continue
        took = True
        s = 1.0 if vm > 0.0 else -1.0
        x0, x1, x2 = s, vm, 1.0
        A[i, 0, 0] += x0 * x0
        A[i, 0, 1] += x0 * x1
        A[i, 0, 2] += x0 * x2
        A[i, 1, 0] += x1 * x0
        A[i, 1, 1] += x1 * x1
        A[i, 1, 2] += x1 * x2
        A[i, 2, 0] += x2 * x0
        A[i, 2, 1] += x2 * x1
        A[i, 2, 2] += x2 * x2
        b[i, 0] += x0 * y[i]
        b[i, 1] += x1 * y[i]
        b[i, 2] += x2 * y[i]
        yy[i] += y[i] * y[i]
        if s > 0.0:
            pos[i] += 1.0
        else:
            neg[i] += 1.0
    return took


@dataclass(frozen=True)
class FrictionEstimate:
    """The identified friction of a finger's joints.

    Attributes:
        coulomb: (n,) F_c [N m] (NaN where not identified).
        viscous: (n,) F_v beyond the model's damping [N m s/rad] (NaN where not identified).
        offset: (n,) b [N m] (NaN where not identified; with a one-way motion, b - F_c s).
        converged: (n,) the joint moved both ways enough for F_c, F_v and b.
        one_way: (n,) only the sum b - F_c s of the direction moved is known.
        samples: (n,) intervals that entered the fit.
        positive: (n,) of them with v > 0.
        residual_std: (n,) RMS of the fit's residual [N m] (the joints' torque uncertainty
            the friction model leaves; NaN without a fit).
    """

    coulomb: FloatArray
    viscous: FloatArray
    offset: FloatArray
    converged: FloatArray
    one_way: FloatArray
    samples: FloatArray
    positive: FloatArray
    residual_std: FloatArray

    def as_dict(self) -> dict[str, list[float] | list[bool] | list[int]]:
        """JSON-ready (NaN as None is left to the writer)."""
        return {
            "coulomb": [float(x) for x in self.coulomb],
            "viscous": [float(x) for x in self.viscous],
            "offset": [float(x) for x in self.offset],
            "converged": [bool(x) for x in self.converged],
            "one_way": [bool(x) for x in self.one_way],
            "samples": [int(x) for x in self.samples],
            "residual_std": [float(x) for x in self.residual_std],
        }

    def torque_uncertainty(self, default: float) -> FloatArray:
        """Per joint, the torque [N m] the friction leaves unknown while the joint sticks:
        F_c plus the fit's residual where identified; with a one-way fit, the whole constant
        it saw (b - F_c s: either part may be friction); ``default`` elsewhere."""
        out = np.full(self.coulomb.shape, float(default))
        ok = np.asarray(self.converged, dtype=bool)
        out[ok] = np.abs(self.coulomb[ok]) + np.nan_to_num(self.residual_std[ok])
        one = np.asarray(self.one_way, dtype=bool)
        out[one] = np.abs(self.offset[one]) + np.nan_to_num(self.residual_std[one])
        return out

    def known_offset(self) -> FloatArray:
        """Per joint, the constant b [N m] where it is separated from the friction (converged),
        zero elsewhere: the torque to take out of the observer's residual in contact."""
        return np.where(np.asarray(self.converged, dtype=bool), np.nan_to_num(self.offset), 0.0)


def joint_torque_uncertainty(
    fric: FrictionEstimate | None, n: int, model_sigma: float, default: float
) -> tuple[FloatArray, FloatArray]:
    """(sigma_tau, offset) of the joints' torque in contact [N m]: sigma_tau =
    sqrt(model_sigma^2 + u^2), u the friction's :meth:`FrictionEstimate.torque_uncertainty`
    (``default`` without an estimate), and the offset to take out of the observer's residual
    (:meth:`FrictionEstimate.known_offset`; zero without an estimate)."""
    if fric is None:
        u = np.full(n, float(default))
        offset = np.zeros(n)
    else:
        u = fric.torque_uncertainty(default)
        offset = fric.known_offset()
    return np.sqrt(model_sigma * model_sigma + u * u), offset


class FrictionIdentifier:
    """Least-squares Coulomb + viscous + constant fit per joint (see the module docstring).

    Args:
        n: number of joints.
        v_min: slowest |v| [rad/s] of an interval that enters the fit (0.05: below it the
            joint may stick between ticks).
        min_samples: intervals needed in each direction for a separated fit (and in one
            direction for a one-way one).
        guard: age [s] an interval must reach with no contact seen before it enters the fit.
    """

    def __init__(
        self, n: int = 4, v_min: float = 0.05, min_samples: int = 8, guard: float = 0.05
    ) -> None:
        if not (n >= 1 and math.isfinite(v_min) and v_min > 0 and min_samples >= 2
                and math.isfinite(guard) and guard >= 0):  # fmt: skip
            raise InputError(
                f"FrictionIdentifier needs n >= 1, v_min > 0 [rad/s], min_samples >= 2, "
                f"guard >= 0 [s]; got {n!r}, {v_min!r}, {min_samples!r}, {guard!r}"
            )
        self.n = int(n)
        self.v_min = float(v_min)
        self.min_samples = int(min_samples)
        self.guard = float(guard)
        self.reset()

    def reset(self) -> None:
        """Forget the episode."""
        n = self.n
        self._A = np.zeros((n, 3, 3))  # normal equations of [s, v, 1]
        self._b = np.zeros((n, 3))
        self._yy = np.zeros(n)
        self._pos = np.zeros(n)  # intervals with v > 0, per joint
        self._neg = np.zeros(n)
        self._v_last: FloatArray | None = None
        self._pending: deque[tuple[float, FloatArray, FloatArray, FloatArray]] = deque()
        self._estimate: FrictionEstimate | None = None

    def update(self, t: float, v: FloatArray, external_rate: FloatArray, free_motion: bool) -> None:
        """Add the control interval that ends now (it enters the fit ``guard`` s later).

        Args:
            t: time now [s].
            v: joint velocities now [rad/s].
            external_rate: the observer's external torque over the interval (its
                ``impulse_rate``) [N m].
            free_motion: no contact seen (the loop's judgement); in contact nothing is added,
                and the intervals not yet in the fit are dropped.
        """
        last, self._v_last = self._v_last, v
        if not free_motion:
            self._pending.clear()
            return
        if last is not None:
            self._pending.append((t, last, v, external_rate))
        while self._pending and self._pending[0][0] <= t - self.guard:
            _, v0, v1, y = self._pending.popleft()
            if _accumulate(self._A, self._b, self._yy, self._pos, self._neg, v0, v1, y,
                           self.v_min):  # fmt: skip
                self._estimate = None

    def _v_rms(self, i: int) -> float:
        """RMS velocity of joint i's fitted intervals [rad/s] (the scale of F_v v)."""
        cnt = self._pos[i] + self._neg[i]
        return math.sqrt(self._A[i, 1, 1] / cnt) if cnt else 0.0

    def estimate(self) -> FrictionEstimate:
        """The fit so far (see :class:`FrictionEstimate`; computed again only after new
        intervals entered the fit)."""
        if self._estimate is None:
            self._estimate = self._fit()
        return self._estimate

    def _fit(self) -> FrictionEstimate:
        n = self.n
        nan = np.full(n, np.nan)
        fc, fv, b, rs = nan.copy(), nan.copy(), nan.copy(), nan.copy()
        conv = np.zeros(n, dtype=bool)
        one = np.zeros(n, dtype=bool)
        m = self.min_samples
        for i in range(n):
            A, rhs, cnt = self._A[i], self._b[i], self._pos[i] + self._neg[i]
            if self._pos[i] >= m and self._neg[i] >= m:
                cols = [0, 1, 2]
            elif cnt >= m:
                cols = [1, 2]  # s is +-1 throughout: collinear with the constant
            else:
                continue
            Ai = A[np.ix_(cols, cols)]
            if np.linalg.cond(Ai) > 1e10:
                continue
            theta = np.linalg.solve(Ai, rhs[cols])
            sse = self._yy[i] - 2.0 * theta @ rhs[cols] + theta @ Ai @ theta
            rs[i] = math.sqrt(max(sse, 0.0) / cnt)
            # a friction that pushes the motion (F_c or F_v below zero by more than the
            # fit's noise) is not friction: the regressors are confounded (a mass error's
            # M qdd grows with v in an approach), and the fit is not reported as converged
            tol = 3.0 * rs[i]
            if len(cols) == 3:
                fc[i], fv[i], b[i] = -theta[0], -theta[1], theta[2]
                conv[i] = fc[i] >= -tol and fv[i] * self._v_rms(i) >= -tol
            else:
                fv[i], b[i] = -theta[0], theta[1]
                one[i] = True
        return FrictionEstimate(fc, fv, b, conv, one, self._pos + self._neg, self._pos.copy(),
                                rs)  # fmt: skip
