"""The paper's proportional law (Kitouni et al.), the baseline.

    tau = (1 - y) M(q) [Kp e + Kd de] + g(q)
          + y [ J_w^T K_theta theta r + J_n^T K_s n_W ]

with e = q_target - q, de = -qdot (the set point is constant), y the contact-stability output,
(theta, r) the angle and unit axis of the rotation taking the MEASURED force direction f_W onto
the desired one f_d (Rodrigues, :func:`qpfinger.geometry.rotation_between`), and
n_W = R_WE R_EC n_C the contact normal in {W}.

The J question (DESIGN.md): the paper writes ``J_w^T K_s n`` for the normal-force term; a
force maps to torques through the LINEAR Jacobian of the contact point, so the default
(``normal_jacobian = "linear"``) uses J_n = J_v at the estimated contact; ``"angular"`` keeps
the paper's literal J_w (then K_s acts as a moment about n, which presses only by accident).

The law uses y only when the contact estimate is valid (no measured direction otherwise).
Torques are clipped to the limits as the last step.

Switching (``switching``): ``"classifier"`` (the paper's, the default) takes y from the
stability classifier at every tick; ``"latched"``, a diagnostic that is not the paper's law,
keeps y = 1 from the first stable contact for as long as the contact estimate stays valid,
whatever the classifier says (docs/controllers.md measures what the switching costs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from qpfinger.control.controller import Controller, safe_torque
from qpfinger.exceptions import ConfigError, UnknownNameError
from qpfinger.geometry import rotation_between
from qpfinger.types import FINGERS, Command, Observation


@dataclass(frozen=True)
class PaperGains:
    """Gains of one finger.

    Attributes:
        kp: joint PD stiffness, scaled by M [1/s^2].
        kd: joint PD damping, scaled by M [1/s].
        k_theta: rotation gain [N m / rad].
        k_s: normal push [N].
    """

    kp: float
    kd: float
    k_theta: float
    k_s: float


SWITCHING = ("classifier", "latched")
"""How y is taken (see the module docstring)."""


class PaperController(Controller):
    """The baseline: the paper's law with per-finger gains (see the module docstring)."""

    def __init__(
        self,
        gains: dict[str, PaperGains],
        normal_jacobian: Literal["linear", "angular"] = "linear",
        name: str = "paper_proportional",
        switching: Literal["classifier", "latched"] = "classifier",
    ) -> None:
        if normal_jacobian not in ("linear", "angular"):
            raise UnknownNameError("normal_jacobian", normal_jacobian, ("linear", "angular"))
        if switching not in SWITCHING:
            raise UnknownNameError("switching", switching, SWITCHING)
        self.switching = switching
        self._engaged = False
        missing = [f for f in FINGERS if f not in gains]
        if missing:
            raise ConfigError(f"paper controller needs gains for every finger; missing {missing}")
        self.gains = gains
        self.normal_jacobian = normal_jacobian
        self.name = name

    @classmethod
    def from_recipe(cls, recipe: dict[str, Any]) -> PaperController:
        """Build from a formulation recipe (``formulations/paper_proportional.toml``)."""
        allowed = {"controller", "name", "description", "normal_jacobian", "gains", "switching"}
        unknown = set(recipe) - allowed
        if unknown:
            raise ConfigError(
                f"unknown keys {sorted(unknown)} in paper_proportional recipe; valid: "
                f"{', '.join(sorted(allowed))}"
            )
        raw = recipe.get("gains", {})
        if not isinstance(raw, dict) or not all(isinstance(v, dict) for v in raw.values()):
            raise ConfigError(
                "gains of the paper_proportional recipe must be tables [gains.default] and "
                f"[gains.<finger>]; got {raw!r}"
            )
        bad_tables = set(raw) - {"default", *FINGERS}
        if bad_tables:
            raise ConfigError(
                f"unknown gain tables {sorted(bad_tables)} in paper_proportional recipe; "
                f"valid: default, {', '.join(FINGERS)}"
            )
        default = raw.get("default", {})
        gains = {}
        for f in FINGERS:
            g = {**default, **raw.get(f, {})}
            bad = set(g) - {"kp", "kd", "k_theta", "k_s"}
            if bad:
                raise ConfigError(
                    f"unknown gains {sorted(bad)} for {f}; valid: kp, kd, k_theta, k_s"
                )
            try:
                pg = PaperGains(
                    float(g["kp"]), float(g["kd"]), float(g["k_theta"]), float(g["k_s"])
                )
            except KeyError as exc:
                raise ConfigError(f"gains of finger {f} lack {exc}") from None
            if min(pg.kp, pg.kd, pg.k_theta, pg.k_s) < 0 or not np.all(
                np.isfinite([pg.kp, pg.kd, pg.k_theta, pg.k_s])
            ):
                raise ConfigError(f"gains of finger {f} must be finite and >= 0, got {pg}")
            gains[f] = pg
        return cls(
            gains,
            recipe.get("normal_jacobian", "linear"),
            str(recipe.get("name", "paper_proportional")),
            recipe.get("switching", "classifier"),
        )

    def reset(self) -> None:
        self._engaged = False

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "controller": "paper_proportional",
            "normal_jacobian": self.normal_jacobian,
            "switching": self.switching,
            "gains": {f: vars(g) for f, g in self.gains.items()},
        }

    def compute(self, obs: Observation) -> Command:
        try:
            return self._compute(obs)
        except Exception as exc:  # garbage in: a safe command out, and the reason
            nv = np.asarray(obs.limits.tau_max).reshape(-1).shape[0]  # the finger's joints
            g = np.asarray(getattr(obs.kinematics, "g", np.zeros(nv)), dtype=float)
            tau, _ = safe_torque(g if g.shape == (nv,) else np.zeros(nv), obs.limits)
            return Command(
                tau,
                {
                    "phase": "fallback",
                    "fallback": f"invalid observation: {type(exc).__name__}: {exc}",
                },
            )

    def _compute(self, obs: Observation) -> Command:
        if obs.finger not in self.gains:
            raise UnknownNameError("finger", obs.finger, self.gains)
        g = self.gains[obs.finger]
        kin = obs.kinematics
        info: dict[str, Any] = {}
        finite_state = bool(
            np.all(np.isfinite(kin.q))
            and np.all(np.isfinite(kin.v))
            and np.all(np.isfinite(kin.M))
            and np.all(np.isfinite(kin.g))
        )
        if not finite_state:
            tau, _ = safe_torque(np.zeros(kin.q.shape[0]), obs.limits)
            return Command(tau, {"phase": "fallback", "fallback": "non-finite state"})
        contact = obs.contact
        valid = (
            contact is not None
            and contact.valid
            and bool(np.all(np.isfinite(contact.force_W)))
            and bool(np.all(np.isfinite(contact.normal_W)))
        )
        f_d = obs.desired_direction_W
        f_d_ok = (
            f_d is not None and bool(np.all(np.isfinite(f_d))) and float(np.linalg.norm(f_d)) > 1e-9
        )
        stable = obs.stability.y == 1 or (self.switching == "latched" and self._engaged)
        y = 1 if (stable and valid and f_d_ok) else 0
        self._engaged = y == 1
        tau = kin.g.copy()
        if y == 0:
            e = np.asarray(obs.q_target) - kin.q
            tau += kin.M @ (g.kp * e - g.kd * kin.v)
            info["phase"] = "approach"
            info["theta"] = float("nan")
        else:
            assert contact is not None and f_d is not None
            _, theta, r = rotation_between(contact.force_W, f_d)
            n_W = contact.normal_W
            tau += kin.J_w.T @ (g.k_theta * theta * r)
            J_n = kin.J_v if self.normal_jacobian == "linear" else kin.J_w
            tau += J_n.T @ (g.k_s * n_W)
            info["phase"] = "direction"
            info["theta"] = float(theta)
        safe, clipped = safe_torque(tau, obs.limits)
        info["clipped"] = clipped
        return Command(safe, info)
