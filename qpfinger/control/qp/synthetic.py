"""Synthetic but physically plausible QP ticks, for tests and benchmarks.

The finger's dynamics come from the real hand model (pinocchio on the bundled URDF); the
contact is put on the fingertip capsule, and the measured and desired directions are tilted
from the contact normal by random angles. A tick is loaded into one contact of a formulation
(:func:`apply_tick`) or one tick into each of its contacts (:func:`apply_ticks`: a formulation
of several fingers). Nothing here is used by the controller itself.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from qpfinger.control.qp.contact import TICK_DATA, FingertipContact
from qpfinger.control.qp.formulation import Formulation
from qpfinger.exceptions import InputError
from qpfinger.geometry import axis_angle_to_matrix, frame_from_normal, vec
from qpfinger.types import FINGERS, FingerKinematics, FingerLimits, FloatArray


def tilted(normal: FloatArray, angle: float, azimuth: float) -> FloatArray:
    """Unit vector at ``angle`` [rad] from the unit ``normal``, at ``azimuth`` [rad] around it
    (azimuth 0 along the default tangent of :func:`~qpfinger.geometry.frame_from_normal`)."""
    R = frame_from_normal(normal)
    tangential = math.cos(azimuth) * R[:, 0] + math.sin(azimuth) * R[:, 1]
    return math.cos(angle) * R[:, 2] + math.sin(angle) * tangential


@dataclass(frozen=True)
class SyntheticTick:
    """One synthetic tick: kinematics, limits, contact normal and directions (all in {W})."""

    kinematics: FingerKinematics
    limits: FingerLimits
    normal: FloatArray
    measured: FloatArray
    desired: FloatArray
    friction: float
    normal_force: float


class SyntheticFinger:
    """Random or smoothly varying ticks of one finger of the real hand model.

    Args:
        finger: finger name.
        seed: random seed.
    """

    def __init__(self, finger: str = "index", seed: int = 0) -> None:
        from qpfinger.hand import HandModel

        if finger not in FINGERS:
            raise ValueError(f"unknown finger {finger!r}; valid: {', '.join(FINGERS)}")
        self.finger = finger
        self.rng = np.random.default_rng(seed)
        self.model = HandModel.load()
        self.desc = self.model.description.fingers[finger]
        self.slice = self.model.description.finger_slice(finger)
        self.q_min, self.q_max = self.model.q_min.copy(), self.model.q_max.copy()
        self.limits = self.model.limits(finger)  # one object, as a runner would pass

    def _contact_point_E(self, polar: float, azimuth: float) -> tuple[FloatArray, FloatArray]:
        """Point on the tip capsule's dome and its outward normal, in {E}."""
        d = self.desc
        n_E = np.array(
            [
                math.sin(polar) * math.cos(azimuth),
                math.sin(polar) * math.sin(azimuth),
                math.cos(polar),
            ]
        )
        centre = np.array([0.0, 0.0, d.tip_centre_z + d.tip_half_length])
        return centre + d.tip_radius * n_E, n_E

    def tick(
        self,
        q: FloatArray | None = None,
        v: FloatArray | None = None,
        contact: tuple[float, float] | None = None,
        measured_tilt: float | None = None,
        desired_tilt: float | None = None,
        azimuths: tuple[float, float] | None = None,
        friction: float = 0.8,
        normal_force: float = 0.5,
    ) -> SyntheticTick:
        """One tick; unspecified parts are drawn at random.

        Args:
            q, v: the 16 joint positions [rad] and velocities [rad/s].
            contact: (polar, azimuth) of the contact on the tip dome [rad].
            measured_tilt: angle of the measured direction from the normal [rad].
            desired_tilt: angle of the desired direction from the normal [rad].
            azimuths: azimuths of the measured and desired directions [rad].
            friction: friction estimate [-].
            normal_force: normal force target [N].
        """
        rng = self.rng
        if q is None:
            q = self.model.neutral()
            lo, hi = self.q_min[self.slice], self.q_max[self.slice]
            q[self.slice] = lo + (hi - lo) * rng.uniform(0.15, 0.85, 4)
        if v is None:
            v = np.zeros(16)
            v[self.slice] = rng.normal(0.0, 0.3, 4)
        self.model.update(q, v)
        polar, az = contact if contact is not None else (rng.uniform(0.3, 1.2), rng.uniform(0, 6.3))
        point_E, n_E = self._contact_point_E(polar, az)
        kin = self.model.finger_kinematics(self.finger, point_E)
        normal = kin.R_WE @ n_E
        mt = rng.uniform(0.0, 0.5) if measured_tilt is None else measured_tilt
        dt = rng.uniform(0.0, 0.9) if desired_tilt is None else desired_tilt
        am, ad = azimuths if azimuths is not None else tuple(rng.uniform(0, 2 * math.pi, 2))
        return SyntheticTick(
            kinematics=kin,
            limits=self.limits,
            normal=normal,
            measured=tilted(normal, mt, am),
            desired=tilted(normal, dt, ad),
            friction=friction,
            normal_force=normal_force,
        )

    def trajectory(
        self, n_ticks: int, dt: float = 0.003, azimuth: float | None = None
    ) -> list[SyntheticTick]:
        """``n_ticks`` consecutive ticks of a slow smooth motion (for warm-start studies).

        Args:
            n_ticks: number of ticks.
            dt: time between ticks [s].
            azimuth: azimuth of the contact on the tip dome [rad] (e.g. the taxel pad's, so
                that a simulated sensor sees it); None draws one at random.
        """
        rng = self.rng
        q0 = self.model.neutral()
        lo, hi = self.q_min[self.slice], self.q_max[self.slice]
        base = lo + (hi - lo) * rng.uniform(0.3, 0.7, 4)
        amp = rng.uniform(0.02, 0.08, 4)
        w = rng.uniform(2.0, 6.0, 4)
        polar0, az0 = rng.uniform(0.4, 1.0), rng.uniform(0, 2 * math.pi)
        if azimuth is not None:
            az0 = float(azimuth)
        am, ad = rng.uniform(0, 2 * math.pi, 2)
        ticks = []
        for k in range(n_ticks):
            t = k * dt
            q = q0.copy()
            v = np.zeros(16)
            q[self.slice] = base + amp * np.sin(w * t)
            v[self.slice] = amp * w * np.cos(w * t)
            ticks.append(
                self.tick(
                    q, v, (polar0 + 0.1 * math.sin(t), az0), 0.3 * math.exp(-t), 0.4,
                    (am, ad),
                )
            )  # fmt: skip
        return ticks


def apply_tick(
    formulation: Formulation,
    tick: SyntheticTick,
    contact: str | None = None,
    anchor_offset: float = 0.001,
    rng: np.random.Generator | None = None,
    orientation_offset: float = 0.05,
    update_chain: bool = True,
) -> FingertipContact:
    """Load a synthetic tick into a formulation's contact and its chain, as the controller
    would; return the contact.

    The contact's own update (:meth:`~qpfinger.control.qp.FingertipContact.update`, the one
    the controller calls: target clamped into the cone, tangent basis, rotation error, every
    stateful block advanced) with no new tactile sample (the integrals hold) at t = 0; then
    the anchor is the contact point moved by up to ``anchor_offset`` [m] and the orientation
    reference (the fingertip's orientation at the start of the direction phase) is the tip's
    orientation turned by ``orientation_offset`` [rad] about a random axis.

    Args:
        formulation: the formulation.
        tick: the synthetic tick.
        contact: the contact's name (None: the formulation's only contact; a formulation of
            several contacts needs the name, or :func:`apply_ticks`).
        update_chain: also give the contact's chain the tick's kinematics and limits
            (:meth:`~qpfinger.control.qp.Chain.update`); False leaves that to the caller (the
            chain must have them before the formulation is assembled, and before this call
            when a block reads them in its update, e.g. a pivot with a position gain).

    Raises:
        InputError: no name given for a formulation of several contacts, or a contact that is
            not a :class:`~qpfinger.control.qp.FingertipContact` (whose update this calls).
        UnknownNameError: an unknown contact name (lists the valid ones).
    """
    rng = rng or np.random.default_rng(0)
    if contact is None:
        if len(formulation.contacts) != 1:
            names = ", ".join(c.name for c in formulation.contacts)
            raise InputError(
                f"apply_tick: the formulation has {len(formulation.contacts)} contacts "
                f"({names}): name one (contact=...) or give one tick each (apply_ticks)"
            )
        found = formulation.contacts[0]
    else:
        found = formulation.contact(contact)
    if not isinstance(found, FingertipContact):
        raise InputError(
            f"apply_tick loads a FingertipContact; contact {found.name!r} is a "
            f"{type(found).__name__}"
        )
    c = found
    kin = tick.kinematics
    if update_chain:
        c.chain.update(kin, tick.limits)
    c.update(vec(tick.normal), vec(tick.measured), vec(tick.desired), float(tick.friction),
             float(tick.normal_force), 0.0, 0.0)  # fmt: skip
    c.anchor[:] = kin.p_point + rng.uniform(-anchor_offset, anchor_offset, 3)
    axis = rng.normal(size=3)
    c.orientation[:] = (
        axis_angle_to_matrix(axis / np.linalg.norm(axis), orientation_offset) @ kin.R_WE
    )
    return c


def apply_ticks(
    formulation: Formulation,
    ticks: Mapping[str, SyntheticTick],
    anchor_offset: float = 0.001,
    rng: np.random.Generator | None = None,
    orientation_offset: float = 0.05,
    update_chain: bool = True,
) -> dict[str, FingertipContact]:
    """Load one synthetic tick into EVERY contact of a formulation (:func:`apply_tick` per
    contact, in the formulation's order of contacts, drawing from one ``rng``); return the
    contacts by name.

    Args:
        ticks: contact name -> its tick (a tick for each contact, no other names).

    Raises:
        InputError: a contact without a tick, or a tick for a contact the formulation does
            not have (both name the contacts).
    """
    names = [c.name for c in formulation.contacts]
    missing = [n for n in names if n not in ticks]
    unknown = sorted(set(ticks) - set(names))
    if missing or unknown:
        raise InputError(
            f"apply_ticks needs one tick for each contact ({', '.join(names)}); "
            f"missing: {missing}, unknown: {unknown}"
        )
    rng = rng or np.random.default_rng(0)
    return {
        n: apply_tick(formulation, ticks[n], n, anchor_offset, rng, orientation_offset,
                      update_chain)
        for n in names
    }  # fmt: skip


@dataclass(frozen=True, eq=False)
class ContactData:
    """A copy of a contact's tick data (every field of
    :data:`~qpfinger.control.qp.contact.TICK_DATA`), to set it again later
    (:meth:`restore`)."""

    values: dict[str, FloatArray | float]

    def __getattr__(self, name: str) -> FloatArray | float:
        try:
            return self.__dict__["values"][name]
        except KeyError:
            raise AttributeError(name) from None

    @classmethod
    def capture(cls, c: FingertipContact) -> ContactData:
        """The contact's data now (copies)."""
        out: dict[str, FloatArray | float] = {}
        for name in TICK_DATA:
            v = getattr(c, name)
            out[name] = v.copy() if isinstance(v, np.ndarray) else float(v)
        return cls(out)

    def restore(self, c: FingertipContact) -> None:
        """Set the contact's data to this copy (in place: the blocks' views stay valid)."""
        for name, v in self.values.items():
            if isinstance(v, np.ndarray):
                getattr(c, name)[:] = v
            else:
                setattr(c, name, v)
