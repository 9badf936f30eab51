"""The decision vector of the per-tick QP, owned by a :class:`~qpfinger.control.qp.Formulation`.

For chains (fingers) c_1..c_m with n_1..n_m controlled joints and contacts k_1..k_p:

    x = [ qdd (n) | f_k1 (3) | ... | f_kp (3) | tau (n) | a_o1 (6) | ... ],
    n = n_1 + ... + n_m,

with qdd and tau ordered chain by chain, and, for a grasp, each held object's acceleration
last. One finger with one contact is the 11 variables x = [qdd (4), f (3), tau (4)].

* ``qdd``: joint accelerations [rad/s^2].
* ``f_k``: force of contact k's fingertip ON THE OBJECT, in {W} [N] (pressing gives
  n^T f > 0, n the outward normal of the fingertip); the object pushes the finger with -f.
* ``tau``: joint torques [N m], the command.
* ``accel:<object>``: a held object's acceleration a_o = [a_c; alpha] in {W}: the linear
  acceleration of its centre of mass [m/s^2], then its angular acceleration [rad/s^2].

Every block names the variables its rows touch (``"qdd:<chain>"``, ``"tau:<chain>"``,
``"force:<contact>"``, ``"accel:<object>"``, or the whole ``"qdd"`` and ``"tau"``); the
formulation places its rows into those columns.
"""

from __future__ import annotations

from collections.abc import Sequence

from qpfinger.exceptions import ConfigError, UnknownNameError


class Variables:
    """Named slices of the decision vector x.

    Args:
        chains: (name, number of joints) of every controlled chain, in order.
        contacts: the contacts' names, in order (one force of 3 entries each).
        objects: the held objects' names, in order (one 6-D acceleration each).

    Attributes:
        size: number of variables.
        chains: the chains' names; contacts: the contacts' names; objects: the objects'.
    """

    def __init__(
        self,
        chains: Sequence[tuple[str, int]],
        contacts: Sequence[str] = (),
        objects: Sequence[str] = (),
    ) -> None:
        if not chains:
            raise ConfigError("a formulation needs at least one chain of joints")
        names = [c for c, _ in chains]
        if (
            len(set(names)) != len(names)
            or len(set(contacts)) != len(contacts)
            or len(set(objects)) != len(objects)
        ):
            raise ConfigError(
                f"chain, contact and object names must be unique, got {names}, "
                f"{list(contacts)}, {list(objects)}"
            )
        n = 0
        slices: dict[str, slice] = {}
        for name, nv in chains:
            if int(nv) != nv or nv < 1:
                raise ConfigError(f"chain {name!r} needs at least one joint, got {nv!r}")
            slices[f"qdd:{name}"] = slice(n, n + int(nv))
            n += int(nv)
        slices["qdd"] = slice(0, n)
        k = n
        for name in contacts:
            slices[f"force:{name}"] = slice(k, k + 3)
            k += 3
        for name, nv in chains:
            start = k + slices[f"qdd:{name}"].start
            slices[f"tau:{name}"] = slice(start, start + int(nv))
        slices["tau"] = slice(k, k + n)
        k += n
        for name in objects:
            slices[f"accel:{name}"] = slice(k, k + 6)
            k += 6
        self.chains = tuple(names)
        self.contacts = tuple(contacts)
        self.objects = tuple(objects)
        self.n_joints = n
        self.size = k
        self._slices = slices

    def slice(self, name: str) -> slice:
        """The slice of x of a variable (``"qdd"``, ``"qdd:<chain>"``, ``"force:<contact>"``,
        ``"tau"``, ``"tau:<chain>"``, ``"accel:<object>"``).

        Raises:
            UnknownNameError: no such variable (the valid names are listed).
        """
        s = self._slices.get(name)
        if s is None:
            raise UnknownNameError("QP variable", name, self._slices)
        return s

    def width(self, name: str) -> int:
        """Number of entries of a variable."""
        s = self.slice(name)
        return int(s.stop - s.start)

    def names(self) -> list[str]:
        """Human-readable name of every entry of x, in order (logs and error messages)."""
        out = [""] * self.size
        for name, s in self._slices.items():
            if name in ("qdd", "tau"):
                continue
            for i in range(s.start, s.stop):
                out[i] = f"{name}[{i - s.start}]"
        return out

    def __repr__(self) -> str:
        return (
            f"Variables(size={self.size}, chains={self.chains}, contacts={self.contacts}, "
            f"objects={self.objects})"
        )
