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
velocity changes sign are skipped. The fit is the least-squares solution of the accumulated
normal equations (3 x 3 per joint, O(1) per tick).

What can be told apart depends on the motion:

- the joint moved both ways (``min_samples`` intervals each way): F_c, F_v and b are
  separated (``converged``);
- it moved one way only: the sign and the constant are the same regressor, so only their sum
  in that direction, b - F_c s, is known (reported as ``one_way``, F_c not identified; the
  controller may still subtract it while the joint keeps moving that way);
- too little motion: nothing is identified (``samples`` says how little).

In contact the joints stick (v ~ 0): Coulomb friction is then a torque of unknown sign
bounded by F_c, not a term to subtract; the identification keeps the free motion's result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import FloatArray


@dataclass(frozen=True)
class FrictionEstimate:
    """The identified friction of a finger's joints.

    Attributes:
        coulomb: (n,) F_c [N m] (NaN where not identified).
        viscous: (n,) F_v beyond the model's damping [N m s/rad] (NaN where not identified).
        offset: (n,) b [N m] (NaN where not identified; with a one-way motion, b - F_c s).
        converged: (n,) the joint moved both ways enough for F_c, F_v and b.
        one_way: (n,) only the sum b - F_c s of the direction moved is known.
        samples: (n,) intervals that entered the fit, (n,) of them with v > 0.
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
        F_c plus the fit's residual where identified, ``default`` elsewhere."""
        out = np.full(self.coulomb.shape, float(default))
        ok = np.asarray(self.converged, dtype=bool)
        out[ok] = np.abs(self.coulomb[ok]) + np.nan_to_num(self.residual_std[ok])
        return out


class FrictionIdentifier:
    """Least-squares Coulomb + viscous + constant fit per joint (see the module docstring).

    Args:
        n: number of joints.
        v_min: slowest |v| [rad/s] of an interval that enters the fit (0.05: below it the
            joint may stick between ticks).
        min_samples: intervals needed in each direction for a separated fit (and in one
            direction for a one-way one).
    """

    def __init__(self, n: int = 4, v_min: float = 0.05, min_samples: int = 8) -> None:
        if not (n >= 1 and math.isfinite(v_min) and v_min > 0 and min_samples >= 2):
            raise InputError(
                f"FrictionIdentifier needs n >= 1, v_min > 0 [rad/s], min_samples >= 2; got "
                f"{n!r}, {v_min!r}, {min_samples!r}"
            )
        self.n = int(n)
        self.v_min = float(v_min)
        self.min_samples = int(min_samples)
        self.reset()

    def reset(self) -> None:
        """Forget the episode."""
        n = self.n
        self._A = np.zeros((n, 3, 3))  # normal equations of [s, v, 1]
        self._b = np.zeros((n, 3))
        self._yy = np.zeros(n)
        self._pos = np.zeros(n, dtype=np.int64)
        self._neg = np.zeros(n, dtype=np.int64)
        self._v_last: FloatArray | None = None

    def update(self, v: FloatArray, external_rate: FloatArray, free_motion: bool) -> None:
        """Add the control interval that ends now.

        Args:
            v: joint velocities now [rad/s].
            external_rate: the observer's external torque over the interval (its
                ``impulse_rate``) [N m].
            free_motion: no contact seen (the loop's judgement); in contact nothing is added.
        """
        v = np.asarray(v, dtype=float)
        last, self._v_last = self._v_last, v.copy()
        if not free_motion or last is None:
            return
        y = np.asarray(external_rate, dtype=float)
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(v))):
            return
        v_mid = 0.5 * (v + last)
        use = (np.abs(v_mid) > self.v_min) & (np.sign(v) == np.sign(last)) & (y != 0.0)
        if not np.any(use):
            return
        s = np.sign(v_mid)
        for i in np.flatnonzero(use):
            x = np.array([s[i], v_mid[i], 1.0])
            self._A[i] += np.outer(x, x)
            self._b[i] += x * y[i]
            self._yy[i] += y[i] * y[i]
            if s[i] > 0:
                self._pos[i] += 1
            else:
                self._neg[i] += 1

    def estimate(self) -> FrictionEstimate:
        """The fit so far (see :class:`FrictionEstimate`)."""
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
            if len(cols) == 3:
                fc[i], fv[i], b[i] = -theta[0], -theta[1], theta[2]
                conv[i] = True
            else:
                fv[i], b[i] = -theta[0], theta[1]
                one[i] = True
        return FrictionEstimate(fc, fv, b, conv, one, (self._pos + self._neg).astype(float),
                                self._pos.astype(float), rs)  # fmt: skip
