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
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import InputError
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
        self._repeats = 0
        self._diffs: deque[float] = deque(maxlen=8)
        self._fault = ""

    def check(self, frame: TactileFrame | None, t: float) -> SensorHealth:
        """Health of the latest delivered ``frame`` at controller time ``t`` [s]."""
        if frame is None:
            return _HEALTH[("", False)]
        new = self._last is None or frame is not self._last
        if new:
            prev = self._last
            prev_finite = self._last_finite
            self._last = frame
            self._last_finite = False
            self._last_new_t = t
            c = frame.counts
            if type(c) is not np.ndarray:
                c = np.asarray(c)
            # one reduction decides finiteness when the sum is finite (NaN and Inf
            # propagate); the full test only when it is not (NaN/Inf, or a finite overflow)
            if not math.isfinite(float(c.sum())) and not np.isfinite(c).all():
                self._fault = "non_finite"
                return _HEALTH[(self._fault, True)]
            self._last_finite = True
            # |c| >= full_scale somewhere  <=>  max(c) >= full_scale or -min(c) >= full_scale
            if c.size and max(float(c.max()), -float(c.min())) >= self.full_scale:
                self._fault = "saturated"
                return _HEALTH[(self._fault, True)]
            if prev is not None and prev_finite:
                pc = prev.counts
                if type(pc) is not np.ndarray:
                    pc = np.asarray(pc)
                if np.array_equal(c, pc):
                    self._repeats += 1
                else:
                    self._repeats = 0
                # = np.linalg.norm(c, axis=1), which is sqrt(add.reduce(c * c, axis=1))
                quiet = np.sqrt((c * c).sum(axis=1)) < self.quiet_counts
                if np.count_nonzero(quiet) >= 5:
                    self._diffs.append(_median(np.abs(c[quiet] - pc[quiet])))
            if self._repeats + 1 >= self.frozen_frames:
                self._fault = "frozen"
            elif t - frame.timestamp > self.max_age_s:
                self._fault = "late"
            elif len(self._diffs) >= 4 and _median_of(self._diffs) > self.noise_limit:
                self._fault = "noisy"
            else:
                self._fault = ""
            return _HEALTH[(self._fault, True)]
        if t - self._last_new_t > self.stale_s:
            return _HEALTH[("stale", False)]
        return _HEALTH[(self._fault, False)]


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


def _median_of(values: deque[float]) -> float:
    """``statistics.median`` of a few floats (the same sort and the same middle)."""
    data = sorted(values)
    h = len(data) // 2
    if len(data) % 2:
        return data[h]
    return (data[h - 1] + data[h]) / 2
