"""Everything the loop observed at one tick, every finger keyed by its name."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from qpfinger.types import FloatArray, JointState, Observation


@dataclass(slots=True)
class HandObservation:
    """One tick of the whole hand (read-only by convention: a slotted dataclass, cheap to
    build at every tick).

    Attributes:
        t: the controller's clock [s] (the time the world passed to
            :meth:`~qpfinger.loop.ControlLoop.tick`; every duration of the loop is in seconds
            of this clock).
        joint_state: the 16 joints' state the world measured.
        fingers: each CONTROLLED finger's observation (its state, kinematics, limits, latest
            frame, contact estimate, stability, target), keyed by finger name, in the loop's
            order. One controlled finger is a mapping of one.
        held: the fingers the hold controller keeps at their hold configuration.
        gravity: (16,) the model's gravity torques g(q) [N m] at this tick.
        q_hold: (16,) the hold configuration [rad] (only the held fingers' entries act).
    """

    t: float
    joint_state: JointState
    fingers: Mapping[str, Observation]
    held: tuple[str, ...]
    gravity: FloatArray
    q_hold: FloatArray

    def __getitem__(self, finger: str) -> Observation:
        return self.fingers[finger]

    @property
    def controlled(self) -> tuple[str, ...]:
        """The controlled fingers, in the loop's order."""
        return tuple(self.fingers)
