"""A simulated 6-axis force/torque sensor: the reference of a calibration rig.

The true wrench is MuJoCo's (``force`` and ``torque`` sensors on the mount of a fixed object,
:meth:`World.mount_wrench`); the sensor adds white noise and quantises to its resolution, per
axis:

    reading = res round((true + sigma z) / res),   z ~ N(0, 1)

Defaults are those of an ATI Nano17 (SI-12-0.12 calibration, the reference sensor of tactile
calibration labs, FACTS.md): resolution 1/320 N on the force axes and 1/64 N mm on the torque
axes; the noise is taken as half a resolution step (ATI states resolution as the smallest
change it resolves, of the order of the noise; modelling choice). All randomness comes from
one ``numpy.random.Generator`` seeded by ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpfinger.exceptions import ConfigError, require_finite
from qpfinger.types import FloatArray


@dataclass(frozen=True)
class ForceTorqueSettings:
    """Noise and resolution of the reference sensor.

    Attributes:
        force_resolution: quantisation step of the force axes [N]. 1/320 (Nano17).
        torque_resolution: quantisation step of the torque axes [N m]. 1/64000 (Nano17).
        force_noise: white noise per force axis and reading [N]. Half a step.
        torque_noise: white noise per torque axis and reading [N m]. Half a step.
        seed: seed of the noise [-].
    """

    force_resolution: float = 1.0 / 320.0
    torque_resolution: float = 1.0 / 64000.0
    force_noise: float = 0.5 / 320.0
    torque_noise: float = 0.5 / 64000.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("force_resolution", "torque_resolution", "force_noise", "torque_noise"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"force/torque sensor setting {name} must be >= 0, got {v!r}")


class ForceTorqueSensor:
    """Noisy, quantised readings of a true wrench (see the module docstring).

    Args:
        settings: noise and resolution (default: an ATI Nano17).
    """

    def __init__(self, settings: ForceTorqueSettings | None = None) -> None:
        self.settings = settings or ForceTorqueSettings()
        self._rng = np.random.default_rng(self.settings.seed)

    @staticmethod
    def _quantise(x: FloatArray, step: float) -> FloatArray:
        return x if step == 0.0 else step * np.rint(x / step)

    def read(self, force: FloatArray, torque: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One reading of the true ``force`` [N] and ``torque`` [N m] (3-vectors).

        Raises:
            InputError: not finite 3-vectors.
        """
        s = self.settings
        f = require_finite("force", force, (3,))
        t = require_finite("torque", torque, (3,))
        z = self._rng.standard_normal(6)
        f_read = self._quantise(f + s.force_noise * z[:3], s.force_resolution)
        t_read = self._quantise(t + s.torque_noise * z[3:], s.torque_resolution)
        return f_read, t_read
