"""The taxelised part of a fingertip: where on the skin a contact is sensed.

The region is the convex hull of the taxel centres in the surface chart (r phi, s) of the
fingertip capsule (:meth:`CapsuleSurface.to_chart`: phi the angle about the axis, s the arc
length from the tip pole; r phi turns the angle into a length, so that the chart is close to
isometric on the cylinder). Contacts are drawn in it uniformly by AREA (the circumferential
length element is r sin(theta) dphi on the tip dome, theta = s / r), or on a grid.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull

from qpfinger.exceptions import InputError
from qpfinger.tactile.taxel_layout import CapsuleSurface, TaxelLayout
from qpfinger.types import FloatArray


class TaxelRegion:
    """The convex hull of a layout's taxels in the chart (r phi [m], s [m]).

    Args:
        layout: a layout with its fingertip ``surface``.

    Raises:
        InputError: the layout has no surface.
    """

    def __init__(self, layout: TaxelLayout) -> None:
        if layout.surface is None:
            raise InputError("a taxel region needs a layout with its fingertip surface")
        self.surface: CapsuleSurface = layout.surface
        phi, s = self.surface.to_chart(layout.positions)
        pts = np.column_stack([phi * self.surface.radius, s])
        self._eq = ConvexHull(pts).equations
        self.lo: FloatArray = pts.min(axis=0)
        self.hi: FloatArray = pts.max(axis=0)

    def contains(self, chart_pt: FloatArray, margin: float = 0.0) -> bool:
        """Whether a chart point (r phi, s) [m] lies in the hull, at least ``margin`` [m]
        inside its edges."""
        return bool(np.all(self._eq[:, :2] @ chart_pt + self._eq[:, 2] <= 1e-12 - margin))

    def contains_point(self, p_E: FloatArray) -> bool:
        """Whether a point in {E} [m] (projected onto the skin) lies in the region."""
        phi, s = self.surface.to_chart(p_E)
        return self.contains(np.array([phi[0] * self.surface.radius, s[0]]))

    def draw(self, rng: np.random.Generator, margin: float = 0.0) -> tuple[float, float]:
        """(phi [rad], s [m]) uniform by AREA on the surface inside the hull (``margin`` [m]
        inside its edges)."""
        r = self.surface.radius
        s0, _ = self.surface.s_cylinder
        while True:
            c = rng.uniform(self.lo, self.hi)
            if not self.contains(c, margin):
                continue
            density = math.sin(c[1] / r) if c[1] < s0 else 1.0
            if rng.uniform() <= density:
                return float(c[0] / r), float(c[1])

    def grid(self, pitch: float, margin: float = 0.0) -> list[tuple[float, float]]:
        """(phi [rad], s [m]) of a square grid of the chart with spacing ``pitch`` [m] (its
        arc length), the points inside the hull (``margin`` inside its edges); on the tip
        dome the circumferential spacing widens as 1/sin(theta), so that the points stay
        about ``pitch`` apart on the skin.

        Raises:
            InputError: ``pitch`` not > 0.
        """
        if not pitch > 0:
            raise InputError(f"grid pitch must be > 0 [m], got {pitch}")
        r = self.surface.radius
        s0, _ = self.surface.s_cylinder
        out: list[tuple[float, float]] = []
        n_s = math.floor((self.hi[1] - self.lo[1]) / pitch) + 1
        s_first = 0.5 * (self.lo[1] + self.hi[1] - (n_s - 1) * pitch)
        for i in range(n_s):
            s = s_first + i * pitch
            stretch = 1.0 / max(math.sin(s / r), 0.2) if s < s0 else 1.0
            step = pitch * stretch
            n_u = math.floor((self.hi[0] - self.lo[0]) / step) + 1
            u_first = 0.5 * (self.lo[0] + self.hi[0] - (n_u - 1) * step)
            for j in range(n_u):
                u = u_first + j * step
                if self.contains(np.array([u, s]), margin):
                    out.append((u / r, s))
        return out
