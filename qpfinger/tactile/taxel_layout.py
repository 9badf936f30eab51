"""Taxel layout of a Xela uSkin fingertip: the pose of each of the 30 taxels in the tip frame {E}.

The layout is data (``urdf/xela_fingertip_taxels.csv``, one row per taxel and finger, see the
comment block at the top of that file and ``docs/tactile.md``). The CSV
was written by :func:`generate_layout` from the fingertip capsule of the hand description, and a
test keeps the two equal, so that the derivation is reproducible.

Surface conventions (fingertip capsule, axis z of {E}, centre ``(0, 0, centre_z)``, radius r,
half-length L of its cylinder):

* phi = atan2(y, x) is the angle about the capsule axis; phi = 0 is the palmar side (+x of
  {E}, the side the finger flexes towards).
* s is the arc length along a meridian from the tip pole: 0 at the pole, r pi/2 at the start of
  the cylinder, r pi/2 + 2L at its proximal end.
* A taxel frame {k} has z_k = outward surface normal, x_k = (-sin phi, cos phi, 0) the
  circumferential direction, and y_k = z_k x x_k, along the surface towards the tip pole.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from qpfinger.exceptions import DataFileError, InputError, UnknownNameError, require_finite
from qpfinger.geometry import matrix_to_rpy, rpy_to_matrix
from qpfinger.types import FINGERS, BoolArray, FloatArray

if TYPE_CHECKING:  # pragma: no cover - typing only (qpfinger.hand imports pinocchio)
    from qpfinger.hand.hand_description import HandDescription

CSV_COLUMNS: tuple[str, ...] = ("finger", "index", "x", "y", "z", "roll", "pitch", "yaw")
"""Columns of the taxel layout CSV: position [m] and roll-pitch-yaw [rad] of {k} in {E}."""

N_TAXELS = 30
"""Taxels per uSkin fingertip (paper, "Experimental Evaluation")."""


@dataclass(frozen=True)
class CapsuleSurface:
    """The fingertip surface: a capsule with axis z of {E}.

    Attributes:
        radius: capsule radius r [m].
        half_length: half-length L of the cylinder part [m].
        centre_z: capsule centre along z of {E} [m].
    """

    radius: float
    half_length: float
    centre_z: float

    def __post_init__(self) -> None:
        if not (self.radius > 0 and self.half_length >= 0 and math.isfinite(self.centre_z)):
            raise InputError(
                f"capsule needs radius > 0, half_length >= 0 and a finite centre, got {self}"
            )

    @property
    def s_cylinder(self) -> tuple[float, float]:
        """Meridian arc length s [m] at the two ends of the cylinder (tip side, proximal side)."""
        a = self.radius * math.pi / 2.0
        return a, a + 2.0 * self.half_length

    def closest_point(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Closest surface points and outward unit normals of points in {E}.

        With a = (0, 0, centre_z + clip(z - centre_z, -L, L)) the nearest point of the axis
        segment, the closest surface point is a + r (p - a)/|p - a| and the normal
        (p - a)/|p - a|. A point ON the axis segment gets the palmar normal +x.

        Args:
            points: (3,) or (m, 3) points in {E} [m].

        Returns:
            (surface points, normals), each of the shape of ``points``.
        """
        p = np.asarray(points, dtype=float)
        q = p.reshape(-1, 3)
        a = np.zeros_like(q)
        a[:, 2] = self.centre_z + np.clip(
            q[:, 2] - self.centre_z, -self.half_length, self.half_length
        )
        d = q - a
        nrm = np.sqrt(np.einsum("ij,ij->i", d, d))
        small = nrm < 1e-12
        d[small] = (1.0, 0.0, 0.0)
        nrm[small] = 1.0
        n = d / nrm[:, None]
        return (a + self.radius * n).reshape(p.shape), n.reshape(p.shape)

    def to_chart(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Surface chart (phi [rad], s [m]) of points, after projection onto the surface."""
        surf, n = self.closest_point(np.atleast_2d(points))
        phi = np.arctan2(n[:, 1], n[:, 0])
        z = surf[:, 2] - self.centre_z
        r, L = self.radius, self.half_length
        rho = np.hypot(n[:, 0], n[:, 1])
        s = np.where(
            z > L,
            r * np.arctan2(rho, n[:, 2]),
            np.where(
                z < -L,
                r * (math.pi / 2) + 2 * L + r * np.arctan2(-n[:, 2], rho),
                r * (math.pi / 2) + (L - z),
            ),
        )
        return phi, s

    def from_chart(self, phi: FloatArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Surface points and outward normals at chart coordinates (phi [rad], s [m])."""
        phi_a = np.atleast_1d(np.asarray(phi, dtype=float))
        s_a = np.atleast_1d(np.asarray(s, dtype=float))
        r, L = self.radius, self.half_length
        s0, s1 = self.s_cylinder
        # polar angle of the normal from +z: s/r on the tip dome, pi/2 on the cylinder,
        # pi/2 + (s - s1)/r on the proximal dome
        theta = np.where(
            s_a < s0, s_a / r, np.where(s_a > s1, math.pi / 2 + (s_a - s1) / r, math.pi / 2)
        )
        n = np.stack(
            [np.sin(theta) * np.cos(phi_a), np.sin(theta) * np.sin(phi_a), np.cos(theta)], axis=-1
        )
        zc = np.where(s_a < s0, L, np.where(s_a > s1, -L, L - (s_a - s0)))
        centre = np.zeros_like(n)
        centre[:, 2] = self.centre_z + zc
        return centre + r * n, n

    def surface_distance(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """Distance along the surface, approximated as 2 r asin(|a - b| / 2r) [m].

        Exact on the domes and around the cylinder (great circles), and within 1 % along the
        cylinder for distances up to 7 mm; broadcasts over leading dimensions.
        """
        chord = np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)
        return 2.0 * self.radius * np.arcsin(np.minimum(chord / (2.0 * self.radius), 1.0))


def taxel_frames(normals: FloatArray) -> FloatArray:
    """Taxel rotations R_Ek (columns x_k, y_k, z_k) from outward normals (m, 3).

    x_k is the circumferential direction (-sin phi, cos phi, 0) and y_k = z_k x x_k; at the
    poles (normal along z) phi = 0 is used.
    """
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    phi = np.arctan2(n[:, 1], n[:, 0])
    x = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=-1)
    y = np.cross(n, x)
    return np.stack([x, y, n], axis=-1)


def generate_layout(surface: CapsuleSurface) -> tuple[FloatArray, FloatArray]:
    """The 30-taxel layout on the palmar half of a fingertip capsule (the CSV's derivation).

    Rows of taxels on the surface, staggered as a hexagonal pattern with a pitch of
    24 deg x r = 5.03 mm for r = 12 mm:

    * cylinder: 4 rings at the centres of 4 equal bands of the cylinder (pitch 2L/4: 5 mm for
      the fingers, 4 mm for the thumb), alternating 5 taxels at phi = 0, +-24, +-48 deg
      (proximal ring) and 4 taxels at phi = +-12, +-36 deg;
    * tip dome: rings at polar angles 78, 54, 30 and 6 deg from the capsule axis (24 deg, one
      pitch, apart) with 5, 4, 2 and 1 taxels at phi = (0, +-24, +-48), (+-12, +-36), (+-24)
      and (0) deg.

    That is 18 + 12 = 30 taxels covering phi in about +-60 deg, from the tip pole down to the
    proximal end of the cylinder. Taxels are ordered proximal to distal, then by phi.

    Returns:
        (positions (30, 3) [m], rotations (30, 3, 3)) in {E}.
    """
    deg = math.pi / 180.0
    r, L = surface.radius, surface.half_length
    s0, _ = surface.s_cylinder
    five = [-48.0, -24.0, 0.0, 24.0, 48.0]
    four = [-36.0, -12.0, 12.0, 36.0]
    band = 2.0 * L / 4.0
    rows: list[tuple[float, list[float]]] = []
    for i, cols in enumerate([five, four, five, four]):  # proximal to distal
        z_from_tip_end = 2.0 * L - band * (i + 0.5)
        rows.append((s0 + z_from_tip_end, cols))
    for polar, cols in ((78.0, five), (54.0, four), (30.0, [-24.0, 24.0]), (6.0, [0.0])):
        rows.append((r * polar * deg, cols))
    phi = np.array([c * deg for _, cols in rows for c in cols])
    s = np.array([sv for sv, cols in rows for _ in cols])
    pos, n = surface.from_chart(phi, s)
    return pos, taxel_frames(n)


@dataclass(frozen=True)
class TaxelLayout:
    """Poses of the taxels of one fingertip in its tip frame {E}.

    Attributes:
        finger: one of :data:`qpfinger.types.FINGERS`.
        positions: (n, 3) taxel origins p_k in {E} [m].
        rotations: (n, 3, 3) taxel rotations R_Ek (columns x_k, y_k, z_k; z_k the outward
            normal).
        surface: the fingertip capsule, when known (used to check the layout, to spread
            contact forces over the surface and to project estimates onto it).

    Raises:
        InputError: shapes, non-finite values, rotations that are not rotations, or taxels
            that are not on ``surface`` with z along its outward normal.
    """

    finger: str
    positions: FloatArray
    rotations: FloatArray
    surface: CapsuleSurface | None = None

    def __post_init__(self) -> None:
        if self.finger not in FINGERS:
            raise UnknownNameError("finger", self.finger, FINGERS)
        p = require_finite("taxel positions", self.positions)
        R = require_finite("taxel rotations", self.rotations)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3:
            raise InputError(f"taxel positions must have shape (n, 3) with n >= 3, got {p.shape}")
        if R.shape != (p.shape[0], 3, 3):
            raise InputError(f"taxel rotations must have shape ({p.shape[0]}, 3, 3), got {R.shape}")
        err = np.abs(np.einsum("kji,kjl->kil", R, R) - np.eye(3)).max()
        if err > 1e-6 or np.any(np.linalg.det(R) < 0):
            raise InputError(
                f"taxel rotations must be rotation matrices (orthonormality error "
                f"{err:.2e}, or a negative determinant)"
            )
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "rotations", R)
        if self.surface is not None:
            surf, n = self.surface.closest_point(p)
            off = np.linalg.norm(surf - p, axis=1)
            tilt = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n, R[:, :, 2]), -1, 1)))
            bad = np.flatnonzero((off > 1e-4) | (tilt > 1.0))
            if bad.size:
                raise InputError(
                    f"taxels {bad.tolist()} of {self.finger} are not on the fingertip capsule "
                    f"with z along its outward normal (max offset {off.max() * 1e3:.2f} mm, "
                    f"max tilt {tilt.max():.1f} deg)"
                )

    # -- derived -----------------------------------------------------------------------
    @property
    def n_taxels(self) -> int:
        """Number of taxels n."""
        return int(self.positions.shape[0])

    @property
    def normals(self) -> FloatArray:
        """(n, 3) outward unit normals z_k in {E}."""
        return self.rotations[:, :, 2]

    @property
    def rpy(self) -> FloatArray:
        """(n, 3) roll-pitch-yaw [rad] of each taxel frame in {E} (the paper's u_k angles)."""
        return np.array([matrix_to_rpy(R) for R in self.rotations])

    def nearest_neighbour_distances(self, along_surface: bool = False) -> FloatArray:
        """(n,) distance [m] from each taxel to its nearest neighbour (3-D or along the skin)."""
        d = np.linalg.norm(self.positions[:, None, :] - self.positions[None, :, :], axis=-1)
        if along_surface and self.surface is not None:
            d = self.surface.surface_distance(
                self.positions[:, None, :], self.positions[None, :, :]
            )
        np.fill_diagonal(d, np.inf)
        return np.asarray(d.min(axis=1))

    def boundary(self, max_gap: float = 2.0 * math.pi / 3.0) -> BoolArray:
        """(n,) True for the taxels on the boundary of the array: seen from taxel k, the
        directions to its neighbours (the taxels within 1.6x the median nearest-neighbour
        distance, projected onto its tangent plane (x_k, y_k)) leave an angular gap wider than
        ``max_gap`` [rad] (default 120 deg: inside a hexagonal array the gaps are 60 deg, inside
        a square one 90 deg, at a straight edge 180 deg). Beyond a boundary taxel the skin is
        not sensed: a load there is read only through the tail of its spread."""
        p, R = self.positions, self.rotations
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
        np.fill_diagonal(d, np.inf)
        reach = 1.6 * float(np.median(d.min(axis=1)))
        out = np.zeros(self.n_taxels, dtype=bool)
        for k in range(self.n_taxels):
            v = p[d[k] < reach] - p[k]
            if v.shape[0] < 2:
                out[k] = True
                continue
            angles = np.sort(np.arctan2(v @ R[k][:, 1], v @ R[k][:, 0]))
            gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * math.pi]))
            out[k] = bool(gaps.max() > max_gap + 1e-9)
        return out

    def pad_centre(self) -> tuple[FloatArray, FloatArray]:
        """Centre of the taxel pad and its normal in {E}: the mean taxel position (projected
        onto the surface when known) and the normalised mean normal."""
        n = self.normals.mean(axis=0)
        n = n / np.linalg.norm(n)
        c = self.positions.mean(axis=0)
        if self.surface is not None:
            c, n = self.surface.closest_point(c)
        return c, n

    # -- construction ------------------------------------------------------------------
    @classmethod
    def generate(cls, finger: str, description: HandDescription | None = None) -> TaxelLayout:
        """The layout of :func:`generate_layout` on one finger's capsule."""
        surface = _finger_surface(finger, description)
        pos, rot = generate_layout(surface)
        return cls(finger, pos, rot, surface)

    @classmethod
    def load(
        cls,
        finger: str,
        path: str | Path | None = None,
        description: HandDescription | None = None,
    ) -> TaxelLayout:
        """Read one finger's layout from the taxel CSV.

        Args:
            finger: one of :data:`qpfinger.types.FINGERS`.
            path: the CSV (default: the hand description's ``taxel_layout``).
            description: the hand description that gives the fingertip capsule (default: the
                bundled hand).

        Raises:
            UnknownNameError: unknown finger.
            DataFileError: missing file, missing columns, bad numbers, no rows for the finger,
                or taxel indices that are not 0..n-1.
            InputError: the rows do not form a valid layout on the finger's capsule.
        """
        if finger not in FINGERS:
            raise UnknownNameError("finger", finger, FINGERS)
        if description is None:
            from qpfinger.hand.hand_description import HandDescription

            description = HandDescription.load()
        csv_path = Path(path) if path is not None else Path(description.taxel_layout_path)
        rows = read_layout_csv(csv_path)
        if finger not in rows:
            raise DataFileError(
                f"taxel layout {csv_path} has no rows for finger {finger!r}; it has "
                f"{', '.join(sorted(rows)) or 'none'}"
            )
        data = rows[finger]
        R = np.array([rpy_to_matrix(*row[3:6]) for row in data])
        return cls(finger, data[:, :3].copy(), R, _finger_surface(finger, description))

    def csv_rows(self, digits: int = 9) -> list[list[str]]:
        """This layout as CSV rows (``finger, index, x, y, z, roll, pitch, yaw``)."""
        out = []
        for k, (p, a) in enumerate(zip(self.positions, self.rpy, strict=True)):
            vals = [f"{round(float(v), digits) + 0.0:.{digits}f}" for v in (*p, *a)]
            out.append([self.finger, str(k), *vals])
        return out


CSV_HEADER = """\
# Xela uSkin fingertip taxel layout of the Allegro right hand + Xela (qpfinger).
# 30 tri-axial taxels per fingertip, on the palmar half (+x of the tip frame {E}) of the
# fingertip capsule: 18 on its cylinder, 12 on its tip dome, nearest neighbours 4.0-5.2 mm apart.
# One row per taxel:
#   finger        index, middle, ring or thumb
#   index         taxel number 0..29 (proximal to distal, then by angle about the tip axis);
#                 it is the row k of TactileFrame.counts
#   x, y, z       origin of the taxel frame {k} in {E} [m], on the capsule surface
#   roll, pitch,  orientation of {k} in {E} [rad], URDF convention R = Rz(yaw) Ry(pitch) Rx(roll)
#   yaw
# Taxel frame {k}: z_k = outward surface normal; x_k = circumferential direction
# (-sin phi, cos phi, 0) with phi = atan2(y, x); y_k = z_k x x_k, along the surface towards the
# fingertip pole. The reading of taxel k is (shear x_k, shear y_k, normal z_k).
# Index, middle and ring share one layout; the thumb's shorter capsule (half-length 8 mm
# instead of 10 mm) puts its four cylinder rings 4 mm apart instead of 5 mm.
# Written by qpfinger.tactile.taxel_layout.generate_layout from the capsules in
# allegro_right_xela.toml; the derivation is in docs/tactile.md.
"""
"""The comment block at the top of the taxel layout CSV (it documents the format)."""


def render_layout_csv(description: HandDescription | None = None) -> str:
    """The full text of ``urdf/xela_fingertip_taxels.csv``: :data:`CSV_HEADER`, the column row
    and the generated layout of every finger (see :func:`generate_layout`)."""
    if description is None:
        from qpfinger.hand.hand_description import HandDescription

        description = HandDescription.load()
    lines = [CSV_HEADER.rstrip("\n"), ",".join(CSV_COLUMNS)]
    for f in FINGERS:
        lines.extend(",".join(row) for row in TaxelLayout.generate(f, description).csv_rows())
    return "\n".join(lines) + "\n"


def _finger_surface(finger: str, description: HandDescription | None) -> CapsuleSurface:
    if description is None:
        from qpfinger.hand.hand_description import HandDescription

        description = HandDescription.load()
    fd = description.finger(finger)
    return CapsuleSurface(fd.tip_radius, fd.tip_half_length, fd.tip_centre_z)


def read_layout_csv(path: str | Path) -> dict[str, FloatArray]:
    """Parse a taxel layout CSV: ``{finger: (n, 6) array of x, y, z, roll, pitch, yaw}``.

    Lines starting with ``#`` are comments; the first other line is the header and must hold
    :data:`CSV_COLUMNS` (in any order; extra columns are ignored).

    Raises:
        DataFileError: the file is missing or malformed (the message names the line).
    """
    p = Path(path)
    if not p.is_file():
        raise DataFileError(f"taxel layout {p} does not exist")
    text = "\n".join(ln for ln in p.read_text().splitlines() if not ln.lstrip().startswith("#"))
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise DataFileError(
            f"taxel layout {p} lacks the columns {missing}; it needs {', '.join(CSV_COLUMNS)}"
        )
    per_finger: dict[str, dict[int, list[float]]] = {}
    for line_no, row in enumerate(reader, start=2):
        try:
            finger = row["finger"].strip()
            index = int(row["index"])
            vals = [float(row[c]) for c in CSV_COLUMNS[2:]]
        except (TypeError, ValueError, AttributeError) as exc:
            raise DataFileError(
                f"taxel layout {p}: bad value in data row {line_no}: {exc}"
            ) from exc
        if not all(math.isfinite(v) for v in vals):
            raise DataFileError(f"taxel layout {p}: non-finite value in data row {line_no}")
        if finger not in FINGERS:
            raise DataFileError(
                f"taxel layout {p}: unknown finger {finger!r} in data row {line_no}; "
                f"valid: {', '.join(FINGERS)}"
            )
        taxels = per_finger.setdefault(finger, {})
        if index in taxels:
            raise DataFileError(f"taxel layout {p}: taxel {finger}/{index} appears twice")
        taxels[index] = vals
    out: dict[str, FloatArray] = {}
    for finger, taxels in per_finger.items():
        if sorted(taxels) != list(range(len(taxels))):
            raise DataFileError(
                f"taxel layout {p}: the taxel indices of {finger} must be 0..{len(taxels) - 1}"
            )
        out[finger] = np.array([taxels[k] for k in range(len(taxels))])
    return out
