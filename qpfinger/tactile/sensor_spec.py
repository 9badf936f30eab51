"""What a controller knows of a tactile sensor: the data both worlds provide.

A :class:`SensorSpec` describes a fingertip's tactile stream as the controller expects it:
nominal rate, taxel count, saturation and expected noise. The simulated uSkin gives it
(:meth:`~qpfinger.tactile.TactileSensorSettings.spec`), a real Xela stream gives it from its
configuration; the stream monitor (:class:`~qpfinger.tactile.SensorMonitor`) is configured
from it (:meth:`SensorSpec.monitor`), never from a simulated sensor's settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from qpfinger.exceptions import InputError
from qpfinger.tactile.sensor_monitor import SensorMonitor


@dataclass(frozen=True)
class SensorSpec:
    """One fingertip's tactile stream as a controller expects it.

    Attributes:
        rate_hz: nominal sampling rate [Hz].
        n_taxels: taxels per frame (each frame's counts are (n_taxels, 3)).
        full_scale: saturation of a reading [counts].
        noise_std: expected white noise per axis and sample [counts].
        latency_s: expected delay between a sample and its arrival [s] (0: unknown).
    """

    rate_hz: float = 150.0
    n_taxels: int = 30
    full_scale: float = 5000.0
    noise_std: float = 2.0
    latency_s: float = 0.0

    def __post_init__(self) -> None:
        ok = (
            math.isfinite(self.rate_hz) and self.rate_hz > 0.0
            and isinstance(self.n_taxels, int) and self.n_taxels >= 1
            and math.isfinite(self.full_scale) and self.full_scale > 0.0
            and math.isfinite(self.noise_std) and self.noise_std >= 0.0
            and math.isfinite(self.latency_s) and self.latency_s >= 0.0
        )  # fmt: skip
        if not ok:
            raise InputError(
                "SensorSpec needs rate_hz > 0 [Hz], n_taxels >= 1 (int), full_scale > 0 "
                "[counts], noise_std >= 0 [counts], latency_s >= 0 [s]; got "
                f"rate_hz={self.rate_hz!r}, n_taxels={self.n_taxels!r}, "
                f"full_scale={self.full_scale!r}, noise_std={self.noise_std!r}, "
                f"latency_s={self.latency_s!r}"
            )

    @property
    def period(self) -> float:
        """Nominal sampling period [s]."""
        return 1.0 / self.rate_hz

    def monitor(self, **options: Any) -> SensorMonitor:
        """The stream monitor of this sensor (``options``: the monitor's other arguments,
        e.g. ``stale_periods``)."""
        return SensorMonitor(self.rate_hz, self.full_scale, self.noise_std, **options)
