"""Low-pass filter of the contact force estimate across tactile frames.

One tactile frame's force estimate carries the sensor's white noise: at the default noise
(2 counts per taxel and axis, about 2 mN once calibrated) a 0.3 N contact read by five taxels
points 0.03-0.05 rad off in the median, three times that at three times the noise. A
controller closed on it turns that noise into force: the true force of the direction phase
jitters by a few hundredths of a radian, which is the size of the task's tolerance. Between
frames the force changes at the speed of the control (tenths of a second), so a first-order
low-pass of the force with a time constant of a few frame periods removes most of the noise
for a small lag:

    f_k = f_{k-1} + a (y_k - f_{k-1}),     a = 1 - exp(-dt_k / tau),

with y_k the estimate of frame k, dt_k the time since the previous frame's sample (so that
the filter means the same at 100 Hz and at 1 kHz) and tau = ``time_constant`` [s]. At 150 Hz
and tau = 0.03 s, a = 0.2: the noise drops by 2.2 (sqrt((2 - a) / a)), at 1 kHz by 5.5, and
the estimate lags by about tau. ``force_W`` and ``force_C`` are filtered alike; the contact
frame (position, normal) is the frame's own. An invalid estimate (no contact) restarts the
filter, so a new contact is not mixed with the last one.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.types import ContactEstimate, FloatArray


class ForceFilter:
    """First-order low-pass of ``force_W`` and ``force_C`` over valid estimates.

    Args:
        time_constant: tau [s]; 0 passes every estimate through unchanged.
    """

    def __init__(self, time_constant: float = 0.03) -> None:
        if not (math.isfinite(time_constant) and time_constant >= 0.0):
            raise InputError(
                f"force filter time_constant must be finite and >= 0 [s], got {time_constant!r}"
            )
        self.time_constant = float(time_constant)
        self.reset()

    def reset(self) -> None:
        """Forget the filtered force (new episode or contact lost)."""
        self._t: float | None = None
        self._force_W: FloatArray = np.zeros(3)
        self._force_C: FloatArray = np.zeros(3)

    def update(self, estimate: ContactEstimate | None, t: float) -> ContactEstimate | None:
        """The estimate of the frame sampled at ``t`` [s], with its force filtered."""
        if estimate is None or not estimate.valid:
            self.reset()
            return estimate
        last = self._t
        if self.time_constant == 0.0 or last is None or not math.isfinite(t) or t <= last:
            a = 1.0 if last is None or self.time_constant == 0.0 else 0.0
        else:
            a = 1.0 - math.exp(-(t - last) / self.time_constant)
        if last is None or (math.isfinite(t) and t > last):
            self._t = t
        self._force_W = self._force_W + a * (estimate.force_W - self._force_W)
        self._force_C = self._force_C + a * (estimate.force_C - self._force_C)
        return replace(estimate, force_W=self._force_W.copy(), force_C=self._force_C.copy())
