"""The shared decision-variable layout of the per-tick QP: x = [qdd, lam, tau].

For a finger with ``nv`` joints (4 on the Allegro hand) the QP has ``2 nv + 3`` variables:

    x = [ qdd (nv) | lam (3) | tau (nv) ]

* ``qdd``: joint accelerations [rad/s^2].
* ``lam``: force of the fingertip ON THE OBJECT at the contact point, in {W} [N]. This is the
  project's sign convention for contact forces (pressing gives n^T lam > 0, n the outward
  normal of the fingertip); the force of the object on the finger is ``-lam``.
* ``tau``: joint torques [N m], the command.

Every task and constraint writes its block against this layout, so formulations compose.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class VariableLayout:
    """Slices of the QP variable x = [qdd, lam, tau] for a finger with ``nv`` joints.

    Attributes:
        nv: number of joints of the finger (4 on the Allegro hand).
        qdd: slice of the joint accelerations [rad/s^2].
        lam: slice of the contact force on the object, in {W} [N].
        tau: slice of the joint torques [N m].
        size: total number of variables, ``2 nv + 3``.
    """

    nv: int = 4
    qdd: slice = field(init=False)
    lam: slice = field(init=False)
    tau: slice = field(init=False)
    size: int = field(init=False)

    def __post_init__(self) -> None:
        if self.nv < 1:
            raise ValueError(f"a finger needs at least one joint, got nv={self.nv}")
        object.__setattr__(self, "qdd", slice(0, self.nv))
        object.__setattr__(self, "lam", slice(self.nv, self.nv + 3))
        object.__setattr__(self, "tau", slice(self.nv + 3, 2 * self.nv + 3))
        object.__setattr__(self, "size", 2 * self.nv + 3)

    def names(self) -> list[str]:
        """Human-readable name of every variable, in order (for logs and error messages)."""
        return (
            [f"qdd[{i}]" for i in range(self.nv)]
            + ["lam_x", "lam_y", "lam_z"]
            + [f"tau[{i}]" for i in range(self.nv)]
        )


FINGER_LAYOUT = VariableLayout(4)
"""The layout of one Allegro finger: 4 + 3 + 4 = 11 variables."""
