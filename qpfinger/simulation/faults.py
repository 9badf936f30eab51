"""Fault injection from a scenario's ``[faults]`` table.

Sensor faults act on the stream of tactile frames the controller receives (NaN frames,
dropped frames, a frozen sensor, saturated taxels, extra latency, extra noise); world faults
act on the simulation (a sudden friction drop, a bump on a free object); a solver fault asks
the controller to fail its solver (controllers that support it expose
``inject_solver_failure``). Every fault's time window is recorded, so the log and the report
can tell whether the controller detected it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from qpfinger.scenario import FaultsConfig, MismatchConfig
from qpfinger.simulation.world import World
from qpfinger.types import TactileFrame

SCENARIO_OBJECT = "object"
"""Name of the scenario's object in the world (faults act on it, not on its support)."""

SATURATION_COUNTS = 1.0e6
"""What a saturated taxel reads in the injected fault: far above any sensor range."""


class FaultInjector:
    """Applies the faults of one scenario during an episode."""

    def __init__(
        self,
        faults: FaultsConfig,
        world: World,
        sensor: Any,
        seed: int = 0,
        mismatch: MismatchConfig | None = None,
    ) -> None:
        self.cfg = faults
        self.world = world
        self.sensor = sensor
        self._rng = np.random.default_rng(seed + 7919)
        self._delayed: deque[TactileFrame] = deque()
        self._frozen: TactileFrame | None = None
        self._last_out: TactileFrame | None = None
        self._friction_dropped = False
        self._bumping = False
        self._solver_failing = False
        self.windows: dict[str, tuple[float, float]] = {}
        c = faults
        for name, start, dur in (
            ("nan_frames", c.nan_frames_at, c.nan_frames_duration),
            ("drop_frames", c.drop_frames_at, c.drop_frames_duration),
            ("freeze_sensor", c.freeze_sensor_at, c.freeze_sensor_duration),
            ("saturate", c.saturate_at, c.saturate_duration),
            ("solver_fail", c.solver_fail_at, c.solver_fail_duration),
            ("bump", c.bump_at, c.bump_duration),
        ):
            if start > 0 and dur > 0:
                self.windows[name] = (start, start + dur)
        if c.friction_drop_at > 0:
            self.windows["friction_drop"] = (c.friction_drop_at, float("inf"))
        if c.extra_latency_s > 0:
            self.windows["extra_latency"] = (0.0, float("inf"))
        if c.noise_multiplier > 1.0:
            self.windows["noise"] = (0.0, float("inf"))
        mm = mismatch
        if mm is not None and mm.link_mass_scale != 1.0:
            self.windows["mass_mismatch"] = (0.0, float("inf"))
        if mm is not None and mm.joint_friction > 0.0:
            self.windows["joint_friction"] = (0.0, float("inf"))
        if mm is not None and mm.torque_offset != 0.0:
            self.windows["torque_offset"] = (0.0, float("inf"))
        # which hooks have anything to do (most episodes have no fault: the per-step and
        # per-tick hooks then return at once)
        self._world_faults = "friction_drop" in self.windows or "bump" in self.windows
        self._sensor_faults = (
            c.extra_latency_s > 0
            or c.noise_multiplier > 1.0
            or any(
                k in self.windows
                for k in ("drop_frames", "freeze_sensor", "nan_frames", "saturate")
            )
        )
        self._window_list = list(self.windows.values())

    def _in(self, name: str, t: float) -> bool:
        w = self.windows.get(name)
        return w is not None and w[0] <= t < w[1]

    def active(self, t: float) -> bool:
        """True while any time-limited fault is active (persistent ones count from their start)."""
        return any(w[0] <= t < w[1] for w in self._window_list)

    # -- world -------------------------------------------------------------------------
    def before_step(self, t: float) -> None:
        """Apply world faults due at time ``t``."""
        if not self._world_faults:
            return
        c = self.cfg
        if (
            "friction_drop" in self.windows
            and not self._friction_dropped
            and t >= c.friction_drop_at
        ):
            self.world.set_object_friction(SCENARIO_OBJECT, c.friction_drop_to)
            self._friction_dropped = True
        if "bump" in self.windows:
            on = self._in("bump", t)
            if on != self._bumping:
                force = np.asarray(c.bump_force, dtype=float) if on else np.zeros(3)
                if SCENARIO_OBJECT in self.world.object_body:
                    self.world.push_object(SCENARIO_OBJECT, force)
                self._bumping = on

    # -- sensor ------------------------------------------------------------------------
    def filter_frame(self, frame: TactileFrame | None, t: float) -> TactileFrame | None:
        """The frame the controller receives at ``t`` given the sensor's latest ``frame``."""
        if frame is None:
            return None
        if not self._sensor_faults:
            # what the general path below does when no sensor fault is configured
            self._frozen = None
            self._last_out = frame
            return frame
        c = self.cfg
        out = frame
        if c.extra_latency_s > 0:
            if not self._delayed or self._delayed[-1].timestamp != frame.timestamp:
                self._delayed.append(frame)
            ready = None
            while self._delayed and self._delayed[0].received + c.extra_latency_s <= t:
                ready = self._delayed.popleft()
            if ready is None:
                return self._last_out
            out = ready
        if c.noise_multiplier > 1.0 and out is not self._last_out:
            std = float(self.sensor.settings.noise_std)
            extra = self._rng.normal(
                0.0, std * np.sqrt(c.noise_multiplier**2 - 1.0), out.counts.shape
            )
            out = replace(out, counts=out.counts + extra)
        if self._in("drop_frames", t):
            return self._last_out
        if self._in("freeze_sensor", t):
            # a stuck driver: new frames keep coming, with the same counts
            if self._frozen is None:
                self._frozen = self._last_out or out
            if out.timestamp != self._frozen.timestamp and (
                self._last_out is None or out.timestamp != self._last_out.timestamp
            ):
                self._last_out = replace(
                    self._frozen, timestamp=out.timestamp, received=out.received
                )
            return self._last_out
        self._frozen = None
        if self._in("nan_frames", t):
            out = replace(out, counts=np.full_like(out.counts, np.nan))
        elif self._in("saturate", t):
            out = replace(out, counts=np.full_like(out.counts, SATURATION_COUNTS))
        self._last_out = out
        return out

    # -- controller --------------------------------------------------------------------
    def before_compute(self, controller: Any, t: float) -> None:
        """Ask a controller that supports it to fail its solver during the window."""
        if "solver_fail" in self.windows and hasattr(controller, "inject_solver_failure"):
            controller.inject_solver_failure = self._in("solver_fail", t)

    def after_compute(self, controller: Any, t: float) -> None:
        """Clear the solver fault after the window."""
        del t
        if "solver_fail" in self.windows and hasattr(controller, "inject_solver_failure"):
            controller.inject_solver_failure = False

    def summary(self) -> dict[str, list[float]]:
        """Fault windows [s], for the episode metadata."""
        return {k: [v[0], v[1] if np.isfinite(v[1]) else -1.0] for k, v in self.windows.items()}
