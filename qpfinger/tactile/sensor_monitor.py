"""Health of the tactile stream, checked on every control tick before the frame is used.

A controller must not act on a frame that is garbage or out of date. The monitor flags:

* ``non_finite``: NaN or Inf counts;
* ``saturated``: taxels at or beyond full scale (the reading no longer grows with force);
* ``stale``: no new frame for more than ``stale_periods`` sampling periods (dropped frames,
  a dead bus);
* ``frozen``: the same counts, bit for bit, on ``frozen_frames`` consecutive NEW frames (a
  real uSkin always has noise, so an exact repeat means a stuck driver);
* ``late``: a new frame older than ``max_age_s`` when it arrives (extra latency);
* ``noisy``: the frame-to-frame change of the quiet taxels (median over taxels of
  |Delta counts|) above ``noise_factor`` times what the sensor's noise explains.

``non_finite``, ``saturated``, ``stale`` and ``frozen`` are BLOCKING: the frame is not given
to the estimator and the classifier; the runner forces y = 0 (the controllers then fall back
to their approach behaviour) and records the fault. ``late`` and ``noisy`` are WARNINGS: the
data is degraded but still the best there is, so it is used, and the fault is recorded.

The arithmetic of a new frame (finiteness, saturation, the exact-repeat test, the quiet taxels
and the two medians) is one compiled kernel (:func:`_frame_kernel`) for the usual float64
(n, 3) counts; the decisions, their order and the returned objects stay in Python. Other
inputs (lists, other dtypes or shapes) take the equivalent numpy path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray, TactileFrame

BLOCKING_FAULTS = frozenset({"non_finite", "saturated", "stale", "frozen"})
WARNING_FAULTS = frozenset({"late", "noisy"})


@dataclass(frozen=True)
class SensorHealth:
    """Result of a check: ``fault`` is "" when the frame can be used."""

    fault: str = ""
    new_frame: bool = False

    @property
    def ok(self) -> bool:
        """True when the frame can be used (no fault, or only a warning)."""
        return self.fault not in BLOCKING_FAULTS


class SensorMonitor:
    """Checks the stream of frames of one fingertip (see the module docstring).

    Args:
        rate_hz: nominal sampling rate [Hz].
        full_scale: saturation level [counts].
        noise_std: the sensor's noise standard deviation [counts].
        stale_periods: periods without a new frame before ``stale``.
        frozen_frames: identical new frames before ``frozen``.
        max_age_s: age of a new frame at arrival before ``late`` [s].
        noise_factor: factor on the expected frame-to-frame noise before ``noisy``.
        quiet_counts: taxels below this magnitude are the quiet ones used for the noise [counts].
    """

    def __init__(
        self,
        rate_hz: float = 150.0,
        full_scale: float = 5000.0,
        noise_std: float = 2.0,
        stale_periods: float = 4.0,
        frozen_frames: int = 4,
        max_age_s: float = 0.015,
        noise_factor: float = 3.0,
        quiet_counts: float = 60.0,
    ) -> None:
        if not (
            rate_hz > 0
            and full_scale > 0
            and noise_std >= 0
            and stale_periods > 1
            and frozen_frames >= 2
            and max_age_s > 0
            and noise_factor > 1
        ):
            raise InputError(
                "SensorMonitor needs rate_hz > 0, full_scale > 0, noise_std >= 0, "
                "stale_periods > 1, frozen_frames >= 2, max_age_s > 0, noise_factor > 1"
            )
        self.rate_hz = rate_hz
        self.full_scale = full_scale
        self.noise_std = noise_std
        self.stale_s = stale_periods / rate_hz
        self.frozen_frames = frozen_frames
        self.max_age_s = max_age_s
        # |x1 - x2| of two N(0, s^2) readings has median 0.954 s; quantisation adds a little
        self.noise_limit = noise_factor * max(0.954 * noise_std * math.sqrt(2.0), 1.0)
        self.quiet_counts = quiet_counts
        self.reset()

    def reset(self) -> None:
        """Forget the stream (new episode)."""
        self._last: TactileFrame | None = None
        self._last_finite = False  # whether the counts of ``_last`` are all finite
        self._last_new_t = -math.inf
        self._last_fast = False  # whether the counts of ``_last`` suit the kernel
        self._repeats = 0
        # the last (up to) _N_DIFFS noise measures: [count, next slot, ring of _N_DIFFS]
        self._ring = np.zeros(2 + _N_DIFFS)
        self._fault = ""

    def _recent_diffs(self) -> list[float]:
        """The noise measures the ``noisy`` decision uses, oldest first."""
        r = self._ring
        n, head = int(r[0]), int(r[1])
        return [float(r[2 + (head - n + i) % _N_DIFFS]) for i in range(n)]

    def check(self, frame: TactileFrame | None, t: float) -> SensorHealth:
        """Health of the latest delivered ``frame`` at controller time ``t`` [s]."""
        if frame is None:
            return _HEALTH[("", False)]
        new = self._last is None or frame is not self._last
        if new:
            prev = self._last
            prev_finite = self._last_finite
            prev_fast = self._last_fast
            self._last = frame
            self._last_finite = False
            self._last_new_t = t
            c = frame.counts
            # the kernel's inputs: C-contiguous float64 (n, 3) counts (it does not check)
            fast = (
                type(c) is np.ndarray
                and c.dtype is _F64
                and c.ndim == 2
                and c.shape[1] == 3
                and c.flags.c_contiguous
            )
            self._last_fast = fast
            pc = prev.counts if prev is not None and prev_finite else None
            if fast and (pc is None or (prev_fast and pc.shape == c.shape)):
                code = _frame_kernel(
                    c,
                    c if pc is None else pc,
                    pc is not None,
                    float(self.full_scale),
                    float(self.quiet_counts),
                    float(self.noise_limit),
                    self._ring,
                )
            else:
                code = self._frame_numpy(c, pc)
            if code == _NON_FINITE:
                self._fault = "non_finite"
                return _HEALTH[(self._fault, True)]
            self._last_finite = True
            if code == _SATURATED:
                self._fault = "saturated"
                return _HEALTH[(self._fault, True)]
            if pc is not None:
                if code & _EQUAL:
                    self._repeats += 1
                else:
                    self._repeats = 0
            if self._repeats + 1 >= self.frozen_frames:
                self._fault = "frozen"
            elif t - frame.timestamp > self.max_age_s:
                self._fault = "late"
            elif code & _NOISY:
                self._fault = "noisy"
            else:
                self._fault = ""
            return _HEALTH[(self._fault, True)]
        if t - self._last_new_t > self.stale_s:
            return _HEALTH[("stale", False)]
        return _HEALTH[(self._fault, False)]

    def _frame_numpy(self, counts: FloatArray, prev_counts: FloatArray | None) -> int:
        """What :func:`_frame_kernel` computes, with numpy, for the counts it does not take
        (lists, other dtypes, shapes or layouts); ``prev_counts`` None: nothing to compare."""
        c = counts if type(counts) is np.ndarray else np.asarray(counts)
        # one reduction decides finiteness when the sum is finite (NaN and Inf propagate);
        # the full test only when it is not (NaN/Inf, or a finite overflow)
        if not math.isfinite(float(c.sum())) and not np.isfinite(c).all():
            return _NON_FINITE
        self._last_finite = True  # (already, should a malformed comparison below raise)
        # |c| >= full_scale somewhere  <=>  max(c) >= full_scale or -min(c) >= full_scale
        if c.size and max(float(c.max()), -float(c.min())) >= self.full_scale:
            return _SATURATED
        code = 0
        if prev_counts is not None:
            pc = prev_counts if type(prev_counts) is np.ndarray else np.asarray(prev_counts)
            if np.array_equal(c, pc):
                code |= _EQUAL
            # = np.linalg.norm(c, axis=1), which is sqrt(add.reduce(c * c, axis=1))
            quiet = np.sqrt((c * c).sum(axis=1)) < self.quiet_counts
            if np.count_nonzero(quiet) >= _MIN_QUIET:
                _ring_push(self._ring, _median(np.abs(c[quiet] - pc[quiet])))
        diffs = self._recent_diffs()
        if len(diffs) >= _MIN_DIFFS and _median_of(diffs) > self.noise_limit:
            code |= _NOISY
        return code


_HEALTH = {
    (f, new): SensorHealth(f, new)
    for f in ("", *sorted(BLOCKING_FAULTS), *sorted(WARNING_FAULTS))
    for new in (False, True)
}
"""The few possible results of a check, built once (they are frozen)."""


def _median(a: FloatArray) -> float:
    """``np.median`` of the finite entries of ``a`` (all of them), by one in-place sort: the
    middle entry, or the mean (a + b) / 2 of the two middle ones, as ``np.median`` takes it."""
    v = a.ravel()
    v.sort()
    n = v.size
    h = n // 2
    if n % 2:
        return float(v[h])
    return float((v[h - 1] + v[h]) / 2.0)


def _median_of(values: list[float]) -> float:
    """``statistics.median`` of a few floats (the same sort and the same middle)."""
    data = sorted(values)
    h = len(data) // 2
    if len(data) % 2:
        return data[h]
    return (data[h - 1] + data[h]) / 2


_F64 = np.dtype(np.float64)
_N_DIFFS = 8
"""Noise measures kept: the ``noisy`` decision takes the median of the last ones."""
_MIN_DIFFS = 4
"""Noise measures needed before a ``noisy`` decision."""
_MIN_QUIET = 5
"""Quiet taxels needed for a frame's noise measure."""
# results of the kernel: one of the two blocking codes, or a combination of the two flags
_NON_FINITE = -1
_SATURATED = -2
_EQUAL = 1  # the counts equal the previous frame's, bit for bit
_NOISY = 2  # the median of the recent noise measures is above the limit


def _ring_push(ring: FloatArray, value: float) -> None:
    """Append ``value`` to the ring of noise measures, dropping the oldest when it is full."""
    head = int(ring[1])
    ring[2 + head] = value
    ring[1] = (head + 1) % _N_DIFFS
    ring[0] = min(ring[0] + 1.0, float(_N_DIFFS))


@kernel
def _middle_of_sorted(v: FloatArray) -> float:
    """The median of the sorted ``v``: its middle entry, or the mean of the two middle ones."""
    n = v.size
    h = n // 2
    if n % 2:
        return float(v[h])
    return (v[h - 1] + v[h]) / 2.0


@kernel
def _frame_kernel(
    c: FloatArray,
    pc: FloatArray,
    compare: bool,
    full_scale: float,
    quiet_counts: float,
    noise_limit: float,
    ring: FloatArray,
) -> int:
    """The arithmetic of a new frame, on C-contiguous float64 (n, 3) counts ``c`` (and the
    previous frame's ``pc``, same shape, used when ``compare``).

    Returns ``_NON_FINITE`` (a NaN or Inf count), ``_SATURATED`` (some |count| >= full_scale)
    or the flags ``_EQUAL`` (c == pc entry by entry) and ``_NOISY`` (at least ``_MIN_DIFFS``
    noise measures, median above ``noise_limit``). When ``compare`` and at least
    ``_MIN_QUIET`` taxels have ||c_k|| < ``quiet_counts``, the median of |c - pc| over those
    taxels' entries is pushed onto ``ring`` (layout of :attr:`SensorMonitor._ring`) first.
    The medians are numpy's and statistics': the same sorted numbers, the same middle.
    """
    n = c.shape[0]
    for i in range(n):
        for j in range(3):
            if not math.isfinite(c[i, j]):
                return _NON_FINITE
    for i in range(n):
        for j in range(3):
            if abs(c[i, j]) >= full_scale:
                return _SATURATED
    code = 0
    if compare:
        equal = True
        m = 0
        v = np.empty(3 * n)
        for i in range(n):
            c0, c1, c2 = c[i, 0], c[i, 1], c[i, 2]
            p0, p1, p2 = pc[i, 0], pc[i, 1], pc[i, 2]
            if c0 != p0 or c1 != p1 or c2 != p2:
                equal = False
            # the taxel's norm as np.linalg.norm takes it: sqrt((c0^2 + c1^2) + c2^2)
            if math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) < quiet_counts:
                v[m] = abs(c0 - p0)
                v[m + 1] = abs(c1 - p1)
                v[m + 2] = abs(c2 - p2)
                m += 3
        if equal:
            code |= _EQUAL
        if m >= 3 * _MIN_QUIET:
            w = v[:m]
            w.sort()
            head = int(ring[1])
            ring[2 + head] = _middle_of_sorted(w)
            ring[1] = (head + 1) % _N_DIFFS
            ring[0] = min(ring[0] + 1.0, float(_N_DIFFS))
    k = int(ring[0])
    if k >= _MIN_DIFFS:
        d = ring[2 : 2 + k].copy()
        d.sort()
        if _middle_of_sorted(d) > noise_limit:
            code |= _NOISY
    return code
