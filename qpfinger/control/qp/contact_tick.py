"""What a contact's stateful blocks are told at each tick (:meth:`Block.advance`)."""

from __future__ import annotations

from typing import NamedTuple

from qpfinger.geometry import Vec3


class ContactTick(NamedTuple):
    """The measurement and the clock of one tick, as the contact hands them to its blocks.

    The tick's geometry (normal, tangents, feasible target, rotation error) is already on the
    contact when its blocks advance (:meth:`~qpfinger.control.qp.FingertipContact.update`).

    Attributes:
        measured: unit measured force direction in {W} (None without a measurement).
        measured_normal_force: the normal force the sensor measures [N], None when the
            sensor does not measure newtons (untrusted as it is: a block applies its own
            trust rule).
        edge_share: share of the signal on the taxel array's boundary [-] (0 without one).
        sample_dt: time since the previous NEW tactile sample [s], 0 when none arrived.
        tick_dt: time since the previous tick of the contact [s], capped (0 at the first).
        t: the controller's clock [s].
    """

    measured: Vec3 | None
    measured_normal_force: float | None
    edge_share: float
    sample_dt: float
    tick_dt: float
    t: float
