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

The tick's arithmetic (the finiteness checks of the state and of the contact, the angle and
axis, the two branches of the law) is one compiled call, :func:`_paper_torques`; the
observation's arrays are checked for type and shape in Python first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from qpfinger.control.controller import Controller, safe_torque
from qpfinger.exceptions import ConfigError, InputError, UnknownNameError
from qpfinger.geometry import angle_axis_between
from qpfinger.jit import kernel
from qpfinger.types import FINGERS, Command, FloatArray, Observation

_FLOAT64 = np.dtype(np.float64)
_NO_VECTOR = np.full(3, np.nan)  # an absent contact or target: not finite, so never used


def _f64(name: str, a: object, shape: tuple[int, ...]) -> FloatArray:
    """``a`` as a C-contiguous float64 array of ``shape`` (no copy when it already is one).

    Raises:
        InputError: another shape (the compiled law does not check bounds).
    """
    if not (type(a) is np.ndarray and a.dtype == _FLOAT64 and a.flags.c_contiguous):
        a = np.ascontiguousarray(a, dtype=float)
    if a.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {a.shape}")
    return a


@kernel
def _finite_sum(a: FloatArray) -> bool:
    """True when every entry of ``a`` is finite (a sum of squares: NaN and Inf propagate; an
    absurd entry beyond 1e154 in magnitude counts as non-finite too)."""
    acc = 0.0
    for x in a.flat:
        acc += x * x
    return acc < math.inf


@kernel
def _paper_torques(
    out: FloatArray, stable: bool, q_target: FloatArray, q: FloatArray, v: FloatArray,
    M: FloatArray, g: FloatArray, J_w: FloatArray, J_n: FloatArray, f: FloatArray,
    n_W: FloatArray, f_d: FloatArray, kp: float, kd: float, k_theta: float, k_s: float,
) -> tuple[int, float]:  # fmt: skip
    """The paper's law into ``out`` (the module docstring's formula).

    ``stable`` is the classifier's y == 1 with a valid contact estimate; the direction
    branch also needs a finite measured force ``f`` and normal ``n_W`` and a finite desired
    direction ``f_d`` longer than 1e-9. (theta, r) = :func:`~qpfinger.geometry.
    angle_axis_between` (f, f_d): theta in [0, pi], 0 when f is zero.

    Returns:
        (status, theta): status -1 non-finite state (q, v, M or g; ``out`` untouched), 0 the
        approach branch (theta NaN), 1 the direction branch.
    """
    nv = q.shape[0]
    if not (_finite_sum(q) and _finite_sum(v) and _finite_sum(M) and _finite_sum(g)):
        return -1, math.nan
    direction = stable and _finite_sum(f) and _finite_sum(n_W) and _finite_sum(f_d)
    if direction:
        direction = math.sqrt(f_d[0] * f_d[0] + f_d[1] * f_d[1] + f_d[2] * f_d[2]) > 1e-9
    if not direction:
        # tau = g + M (kp e - kd v), e = q_target - q
        for i in range(nv):
            acc = 0.0
            for j in range(nv):
                acc += M[i, j] * (kp * (q_target[j] - q[j]) - kd * v[j])
            out[i] = g[i] + acc
        return 0, math.nan
    _, theta, _, _, r = angle_axis_between((f[0], f[1], f[2]), (f_d[0], f_d[1], f_d[2]), 1e-9)
    # tau = g + J_w^T (k_theta theta r) + J_n^T (k_s n_W)
    w0, w1, w2 = k_theta * theta * r[0], k_theta * theta * r[1], k_theta * theta * r[2]
    p0, p1, p2 = k_s * n_W[0], k_s * n_W[1], k_s * n_W[2]
    for i in range(nv):
        out[i] = (g[i] + J_w[0, i] * w0 + J_w[1, i] * w1 + J_w[2, i] * w2
                  + J_n[0, i] * p0 + J_n[1, i] * p1 + J_n[2, i] * p2)  # fmt: skip
    return 1, theta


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
        nv = len(kin.q)
        q = _f64("q", kin.q, (nv,))
        contact = obs.contact
        valid = contact is not None and bool(contact.valid)
        force_W = contact.force_W if contact is not None and valid else None
        normal_W = contact.normal_W if contact is not None and valid else None
        f_d = obs.desired_direction_W
        J_w = _f64("J_w", kin.J_w, (3, nv))
        tau = np.empty(nv)
        stable = obs.stability.y == 1 or (self.switching == "latched" and self._engaged)
        status, theta = _paper_torques(
            tau, stable and valid, _f64("q_target", obs.q_target, (nv,)), q,
            _f64("v", kin.v, (nv,)), _f64("M", kin.M, (nv, nv)), _f64("g", kin.g, (nv,)), J_w,
            J_w if self.normal_jacobian == "angular" else _f64("J_v", kin.J_v, (3, nv)),
            _NO_VECTOR if force_W is None else _f64("force_W", force_W, (3,)),
            _NO_VECTOR if normal_W is None else _f64("normal_W", normal_W, (3,)),
            _NO_VECTOR if f_d is None else _f64("desired_direction_W", f_d, (3,)),
            g.kp, g.kd, g.k_theta, g.k_s,
        )  # fmt: skip
        if status < 0:
            tau, _ = safe_torque(np.zeros(nv), obs.limits)
            return Command(tau, {"phase": "fallback", "fallback": "non-finite state"})
        self._engaged = status == 1  # y = 1: the direction branch ran
        info: dict[str, Any] = {"phase": "direction" if status == 1 else "approach",
                                "theta": theta}  # fmt: skip
        safe, clipped = safe_torque(tau, obs.limits)
        info["clipped"] = clipped
        return Command(safe, info)
