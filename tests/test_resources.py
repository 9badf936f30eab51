"""Tests of qpfinger.resources' writing side: atomic writes with the usual file mode, and the
output-path checks that turn a bad path into one OutputPathError."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from qpfinger.exceptions import OutputPathError, QPFingerError
from qpfinger.resources import output_dir, output_file, write_atomic

UNWRITABLE = Path("/proc/qpfinger-cannot-be-here")
"""A place no process may create anything in, root included (procfs)."""


@pytest.fixture
def umask() -> Iterator[None]:
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077, 0o002])
def test_write_atomic_gives_the_usual_mode(tmp_path: Path, mask: int, umask: None) -> None:
    os.umask(mask)
    a = write_atomic(tmp_path / "a.txt", "text")
    b = write_atomic(tmp_path / "sub" / "b.bin", b"\x00\x01")
    c = write_atomic(tmp_path / "c.npz", lambda tmp: np.savez(tmp, x=np.arange(3)))
    for p in (a, b, c):
        assert mode(p) == 0o666 & ~mask, (p, oct(mode(p)))
    assert a.read_text() == "text" and b.read_bytes() == b"\x00\x01"
    with np.load(c) as z:
        np.testing.assert_array_equal(z["x"], np.arange(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "c.npz", "sub"]  # no temps


def test_write_atomic_replaces_and_leaves_no_temporary_on_failure(tmp_path: Path) -> None:
    p = write_atomic(tmp_path / "x.json", "old")

    def broken(tmp: Path) -> None:
        tmp.write_text("half")
        raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError, match="writer failed"):
        write_atomic(p, broken)
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["x.json"]
    write_atomic(p, "new")
    assert p.read_text() == "new"


def test_a_folder_where_a_file_is_needed(tmp_path: Path) -> None:
    with pytest.raises(OutputPathError, match="is a folder, not a file"):
        write_atomic(tmp_path, "x")
    with pytest.raises(OutputPathError, match="is a folder, not a file"):
        output_file(tmp_path, "--json")


def test_a_file_where_a_folder_is_needed(tmp_path: Path) -> None:
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(OutputPathError, match="is a file, not a folder"):
        output_dir(f, "--out")
    with pytest.raises(OutputPathError, match="is a file, not a folder"):
        output_dir(f / "deeper", "--out")
    with pytest.raises(OutputPathError, match="is a file, not a folder"):
        write_atomic(f / "x.json", "x")


def test_a_place_that_cannot_be_written() -> None:
    """procfs refuses new files even to root: the probe catches what os.access cannot."""
    with pytest.raises(OutputPathError, match="cannot be created"):
        output_dir(UNWRITABLE, "--out")
    with pytest.raises(OutputPathError, match="not writable"):
        output_file(UNWRITABLE, "--json")
    with pytest.raises(OutputPathError) as info:
        write_atomic(UNWRITABLE, "x")
    assert isinstance(info.value, QPFingerError)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputPathError, match="not writable"):
            output_dir(ro, "--out")
        with pytest.raises(OutputPathError, match="not writable"):
            write_atomic(ro / "x.json", "x")
    finally:
        ro.chmod(0o755)
