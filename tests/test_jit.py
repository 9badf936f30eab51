"""Compiled kernels' disk cache: a cached caller never runs an older callee."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from qpfinger.jit import kernel_sources_digest, top_level_package

CALLEE = """
from qpfinger.jit import kernel


@kernel
def gain() -> float:
    return {value}
"""

CALLER = """
from qpfinger.jit import kernel
from kernelpkg.callee import gain


@kernel
def doubled(x: float) -> float:
    return 2.0 * x * gain()
"""


def _write_package(root: Path, value: float) -> None:
    package = root / "kernelpkg"
    package.mkdir(exist_ok=True)
    (package / "__init__.py").write_text("")
    (package / "callee.py").write_text(CALLEE.format(value=value))
    (package / "caller.py").write_text(CALLER)


def _run_caller(root: Path) -> float:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), *sys.path])}
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_DISABLE_JIT", None)
    output = subprocess.run(
        [sys.executable, "-c", "from kernelpkg.caller import doubled; print(doubled(1.0))"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return float(output)


def test_cached_caller_recompiles_when_a_callee_in_another_file_changes(tmp_path: Path) -> None:
    _write_package(tmp_path, 1.0)
    assert _run_caller(tmp_path) == 2.0
    assert list((tmp_path / "kernelpkg" / "__pycache__").glob("caller.doubled-*.nbi"))
    assert _run_caller(tmp_path) == 2.0  # from the cache
    _write_package(tmp_path, 3.0)  # only the callee's file changes
    assert _run_caller(tmp_path) == 6.0


def test_digest_covers_every_kernel_file_and_only_those(tmp_path: Path) -> None:
    _write_package(tmp_path, 1.0)
    package = tmp_path / "kernelpkg"
    before = kernel_sources_digest(package)
    (package / "plain.py").write_text("VALUE = 1\n")  # defines no kernel
    assert kernel_sources_digest(package) == before
    (package / "callee.py").write_text(CALLEE.format(value=5.0))
    assert kernel_sources_digest(package) != before


def test_top_level_package_walks_up_the_init_files(tmp_path: Path) -> None:
    nested = tmp_path / "outer" / "inner"
    nested.mkdir(parents=True)
    (tmp_path / "outer" / "__init__.py").write_text("")
    (nested / "__init__.py").write_text("")
    (nested / "module.py").write_text("")
    assert top_level_package(nested / "module.py") == (tmp_path / "outer").resolve()
    (tmp_path / "loose.py").write_text("")
    assert top_level_package(tmp_path / "loose.py") == tmp_path.resolve()
