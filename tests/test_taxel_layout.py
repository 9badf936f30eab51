"""Tests of qpfinger.tactile.taxel_layout: the CSV layout, its geometry and its loader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from qpfinger.exceptions import DataFileError, InputError, UnknownNameError
from qpfinger.geometry import rpy_to_matrix
from qpfinger.hand import HandDescription
from qpfinger.tactile import (
    CSV_COLUMNS,
    N_TAXELS,
    CapsuleSurface,
    TaxelLayout,
    read_layout_csv,
    render_layout_csv,
)
from qpfinger.types import FINGERS


@pytest.fixture(scope="module")
def layouts(hand_description: HandDescription) -> dict[str, TaxelLayout]:
    return {f: TaxelLayout.load(f, description=hand_description) for f in FINGERS}


def test_csv_is_the_documented_derivation(hand_description: HandDescription) -> None:
    """The shipped CSV is exactly what generate_layout writes from the hand's capsules."""
    text = Path(hand_description.taxel_layout_path).read_text()
    assert text == render_layout_csv(hand_description)
    assert ",".join(CSV_COLUMNS) in text.splitlines()


@pytest.mark.parametrize("finger", FINGERS)
def test_thirty_taxels_4_to_6_mm_apart(layouts: dict[str, TaxelLayout], finger: str) -> None:
    lay = layouts[finger]
    assert lay.n_taxels == N_TAXELS == 30
    for along in (False, True):
        nn = lay.nearest_neighbour_distances(along_surface=along)
        assert nn.min() >= 4.0e-3, (finger, along, nn.min())
        assert nn.max() <= 6.0e-3, (finger, along, nn.max())


@pytest.mark.parametrize("finger", FINGERS)
def test_taxels_on_the_palmar_cylinder_and_tip_dome(
    layouts: dict[str, TaxelLayout], finger: str, hand_description: HandDescription
) -> None:
    lay = layouts[finger]
    fd = hand_description.finger(finger)
    surf = lay.surface
    assert surf == CapsuleSurface(fd.tip_radius, fd.tip_half_length, fd.tip_centre_z)
    closest, normal = surf.closest_point(lay.positions)
    np.testing.assert_allclose(closest, lay.positions, atol=1e-8)  # on the skin
    np.testing.assert_allclose(lay.normals, normal, atol=1e-6)  # z_k = outward normal (1e-6 rad)
    assert np.all(lay.positions[:, 0] > 0.0)  # palmar half: +x of {E}
    assert np.all(lay.positions[:, 2] >= fd.tip_centre_z - fd.tip_half_length)  # no bottom dome
    on_dome = lay.positions[:, 2] > fd.tip_centre_z + fd.tip_half_length
    assert 8 <= on_dome.sum() <= 16  # the tip dome is taxelised, not only the pad
    # frames: right-handed, x_k circumferential, y_k towards the tip pole
    R = lay.rotations
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(R[:, 2, 0], 0.0, atol=1e-9)  # x_k has no axial part
    assert np.all(R[:, 2, 1] > 0.0)  # y_k points up the fingertip
    # rows of the CSV give back the rotations through rpy
    for k in range(lay.n_taxels):
        np.testing.assert_allclose(rpy_to_matrix(*lay.rpy[k]), R[k], atol=1e-9)


def test_fingers_share_a_layout_and_the_thumb_has_its_own(
    layouts: dict[str, TaxelLayout],
) -> None:
    np.testing.assert_array_equal(layouts["index"].positions, layouts["middle"].positions)
    np.testing.assert_array_equal(layouts["index"].positions, layouts["ring"].positions)
    assert not np.allclose(layouts["index"].positions, layouts["thumb"].positions)


@pytest.mark.parametrize("finger", ["index", "thumb"])
def test_taxelised_surface_is_covered(layouts: dict[str, TaxelLayout], finger: str) -> None:
    """Every skin point inside the taxels' hull is within 3.5 mm of a taxel (no holes)."""
    from scipy.spatial import Delaunay

    lay = layouts[finger]
    surf = lay.surface
    assert surf is not None
    phi, s = surf.to_chart(lay.positions)
    chart = np.column_stack([phi * surf.radius, s])
    hull = Delaunay(chart)
    rng = np.random.default_rng(3)
    pts = rng.uniform(chart.min(0), chart.max(0), (4000, 2))
    pts = pts[hull.find_simplex(pts) >= 0]
    p, _ = surf.from_chart(pts[:, 0] / surf.radius, pts[:, 1])
    d = np.linalg.norm(p[:, None, :] - lay.positions[None], axis=-1).min(axis=1)
    assert len(pts) > 1000
    assert d.max() < 3.5e-3


surfaces = st.builds(
    CapsuleSurface,
    st.floats(0.005, 0.02),
    st.floats(0.0, 0.02),
    st.floats(-0.02, 0.02),
)


@given(surfaces, st.floats(-math.pi + 1e-6, math.pi), st.floats(0.0, 1.0))
def test_chart_round_trip(surf: CapsuleSurface, phi: float, frac: float) -> None:
    s_max = surf.radius * math.pi + 2 * surf.half_length
    s = frac * s_max
    p, n = surf.from_chart(np.array([phi]), np.array([s]))
    q, m = surf.closest_point(p)
    np.testing.assert_allclose(q, p, atol=1e-12)
    np.testing.assert_allclose(m, n, atol=1e-9)
    assert np.linalg.norm(n) == pytest.approx(1.0)
    phi2, s2 = surf.to_chart(p)
    assert s2[0] == pytest.approx(s, abs=1e-9)
    if 1e-6 < s < s_max - 1e-6:  # phi is undefined at the poles
        assert math.cos(phi2[0] - phi) == pytest.approx(1.0, abs=1e-9)


@given(surfaces, st.tuples(*[st.floats(-0.05, 0.05)] * 3))
def test_closest_point_is_on_the_surface_along_the_normal(
    surf: CapsuleSurface, point: tuple[float, float, float]
) -> None:
    p = np.array(point)
    q, n = surf.closest_point(p)
    t = np.clip(q[2] - surf.centre_z, -surf.half_length, surf.half_length)
    axis_pt = np.array([0.0, 0.0, surf.centre_z + t])
    assert np.linalg.norm(q - axis_pt) == pytest.approx(surf.radius, rel=1e-9)
    # p lies on the normal line through q
    assert np.linalg.norm(np.cross(p - q, n)) < 1e-9


def test_surface_distance_is_arc_length() -> None:
    surf = CapsuleSurface(0.012, 0.01, 0.0)
    a, _ = surf.from_chart(np.array([0.0]), np.array([0.0]))
    b, _ = surf.from_chart(np.array([0.0]), np.array([0.012 * 0.5]))
    assert surf.surface_distance(a[0], b[0]) == pytest.approx(0.006, rel=1e-9)


def test_unknown_finger(hand_description: HandDescription) -> None:
    with pytest.raises(UnknownNameError, match="index, middle, ring, thumb"):
        TaxelLayout.load("pinky", description=hand_description)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "taxels.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "body, message",
    [
        ("finger,index,x,y,z\nindex,0,0,0,0\n", "lacks the columns"),
        ("finger,index,x,y,z,roll,pitch,yaw\nindex,0,a,0,0,0,0,0\n", "bad value"),
        ("finger,index,x,y,z,roll,pitch,yaw\nindex,0,nan,0,0,0,0,0\n", "non-finite"),
        ("finger,index,x,y,z,roll,pitch,yaw\npinky,0,0,0,0,0,0,0\n", "unknown finger"),
        ("finger,index,x,y,z,roll,pitch,yaw\nindex,0,0,0,0,0,0,0\nindex,0,0,0,0,0,0,0\n", "twice"),
        ("finger,index,x,y,z,roll,pitch,yaw\nindex,1,0,0,0,0,0,0\n", "0..0"),
        ("finger,index,x,y,z,roll,pitch,yaw\nthumb,0,0,0,0,0,0,0\n", "no rows for finger"),
    ],
)
def test_malformed_csv(
    tmp_path: Path, hand_description: HandDescription, body: str, message: str
) -> None:
    path = _write(tmp_path, "# comment\n" + body)
    with pytest.raises(DataFileError, match=message):
        TaxelLayout.load("index", path, hand_description)


def test_missing_csv(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match="does not exist"):
        read_layout_csv(tmp_path / "nope.csv")


def test_taxel_off_the_skin_is_rejected(tmp_path: Path, hand_description: HandDescription) -> None:
    lines = Path(hand_description.taxel_layout_path).read_text().splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("index,3,"))
    parts = lines[i].split(",")
    parts[2] = f"{float(parts[2]) + 0.001:.9f}"  # 1 mm off the capsule
    lines[i] = ",".join(parts)
    path = _write(tmp_path, "\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"taxels \[3\] of index are not on the fingertip"):
        TaxelLayout.load("index", path, hand_description)


def test_layout_validation() -> None:
    with pytest.raises(InputError, match="shape"):
        TaxelLayout("index", np.zeros((4, 2)), np.tile(np.eye(3), (4, 1, 1)))
    with pytest.raises(InputError, match="rotation"):
        TaxelLayout("index", np.zeros((4, 3)), np.tile(2 * np.eye(3), (4, 1, 1)))
    with pytest.raises(InputError, match="NaN"):
        TaxelLayout("index", np.full((4, 3), np.nan), np.tile(np.eye(3), (4, 1, 1)))
    with pytest.raises(UnknownNameError):
        TaxelLayout("pinky", np.zeros((4, 3)), np.tile(np.eye(3), (4, 1, 1)))


@pytest.mark.parametrize("finger", FINGERS)
def test_boundary_taxels_ring_the_array(layouts: dict[str, TaxelLayout], finger: str) -> None:
    """The boundary taxels are the array's outer ring: the proximal row, the outer columns and
    the tip; every interior taxel is surrounded (its largest angular gap is below 120 deg)."""
    layout = layouts[finger]
    boundary = layout.boundary()
    p = layout.positions
    assert boundary.dtype == bool and boundary.shape == (layout.n_taxels,)
    assert 10 <= boundary.sum() <= 20 and (~boundary).sum() >= 10
    assert boundary[np.argmin(p[:, 2])]  # the proximal row
    assert boundary[np.argmax(p[:, 2])]  # the tip
    assert boundary[np.argmax(np.abs(p[:, 1]))]  # an outer column
    # the taxel nearest the pad centre is inside
    centre, _ = layout.pad_centre()
    assert not boundary[np.argmin(np.linalg.norm(p - centre, axis=1))]
    # a narrower gap criterion never marks fewer taxels
    assert np.all(layout.boundary(max_gap=np.radians(100.0)) >= boundary)
