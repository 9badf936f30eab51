"""Tests of qpfinger.tactile.plot: the PNG of one fingertip's taxel readings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qpfinger.exceptions import InputError
from qpfinger.hand import HandDescription
from qpfinger.tactile import ContactEstimator, TaxelLayout, XelaSensor
from qpfinger.tactile.plot import plot_taxel_frame
from qpfinger.types import ContactPoint, TactileFrame

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def layout(hand_description: HandDescription) -> TaxelLayout:
    return TaxelLayout.load("thumb", description=hand_description)


def _pressed_frame(layout: TaxelLayout) -> tuple[TactileFrame, np.ndarray]:
    assert layout.surface is not None
    p, n = layout.surface.from_chart(np.array([0.25]), np.array([0.02]))
    force = 1.2 * n[0] + np.array([0.0, 0.2, 0.4])
    sensor = XelaSensor(layout)
    frame = sensor.measure(0.5, [ContactPoint(p[0], n[0], force, 0.0)], np.zeros(3), np.eye(3))
    return frame, p[0]


def test_png_with_estimate_and_truth(layout: TaxelLayout, tmp_path: Path) -> None:
    frame, truth = _pressed_frame(layout)
    est = ContactEstimator(layout).estimate(frame, np.eye(3))
    assert est.valid
    out = tmp_path / "sub" / "thumb.png"
    fig = plot_taxel_frame(frame, layout, out, estimate=est, true_position_E=truth)
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 20_000  # a real picture, not an empty canvas
    ax3, ax2 = fig.axes[:2]
    assert ax3.name == "3d"
    # the unrolled view shows every taxel, a shear arrow per taxel and both markers
    labels = [t.get_text() for t in ax2.texts]
    assert labels == [str(k) for k in range(30)]
    legend = ax2.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == ["estimate", "truth"]
    assert "contact valid" in fig.get_suptitle()


def test_png_without_contact(layout: TaxelLayout, tmp_path: Path) -> None:
    frame = TactileFrame(0.0, "thumb", np.zeros((30, 3)))
    est = ContactEstimator(layout).estimate(frame, np.eye(3))
    out = tmp_path / "empty.png"
    fig = plot_taxel_frame(frame, layout, out, estimate=est)
    assert "no valid contact" in fig.get_suptitle()
    assert out.read_bytes().startswith(PNG_MAGIC)


def test_bad_frames_are_rejected(layout: TaxelLayout) -> None:
    with pytest.raises(InputError, match="layout of 'thumb'"):
        plot_taxel_frame(TactileFrame(0.0, "index", np.zeros((30, 3))), layout)
    with pytest.raises(InputError, match="shape"):
        plot_taxel_frame(TactileFrame(0.0, "thumb", np.zeros((29, 3))), layout)
    bad = np.zeros((30, 3))
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        plot_taxel_frame(TactileFrame(0.0, "thumb", bad), layout)
