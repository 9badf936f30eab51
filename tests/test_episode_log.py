"""EpisodeLog: save/load round trip, atomic writes, clear errors on damaged files."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest

from qpfinger.exceptions import DataFileError, OutputPathError
from qpfinger.simulation.episode_log import SERIES_SHAPES, EpisodeLog, LogBuilder


def _log(n: int = 5) -> EpisodeLog:
    b = LogBuilder(2)  # grows past its capacity
    for i in range(n):
        b.append(**{k: np.full(shape, float(i)) for k, shape in SERIES_SHAPES.items()})
    return b.build({"scenario": {"name": "x"}, "value": 1.5})


def test_round_trip(tmp_path: Path) -> None:
    log = _log()
    old = os.umask(0o022)
    try:
        p = log.save(tmp_path / "a" / "ep.npz")
    finally:
        os.umask(old)
    back = EpisodeLog.load(p)
    assert back.n == 5 and back.meta == log.meta
    for k in SERIES_SHAPES:
        np.testing.assert_array_equal(back[k], log[k])
    assert [q.name for q in (tmp_path / "a").iterdir()] == ["ep.npz"]  # no temporary left
    assert stat.S_IMODE(p.stat().st_mode) == 0o644  # the usual mode, not mkstemp's 0600


def test_a_bad_path_is_an_output_path_error(tmp_path: Path) -> None:
    with pytest.raises(OutputPathError, match="is a folder, not a file"):
        _log().save(tmp_path)


def test_damaged_files_name_the_file(tmp_path: Path) -> None:
    p = _log().save(tmp_path / "ep.npz")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFileError, match=r"ep\.npz.*truncated or corrupted"):
        EpisodeLog.load(p)
    p.write_bytes(b"garbage")
    with pytest.raises(DataFileError, match=r"ep\.npz"):
        EpisodeLog.load(p)
    with pytest.raises(DataFileError, match="does not exist"):
        EpisodeLog.load(tmp_path / "missing.npz")
