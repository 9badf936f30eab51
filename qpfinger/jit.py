"""Compiled kernels: the one place that configures numba for the project.

The control tick is a chain of small computations on arrays of 3 to 120 numbers (30 taxels,
a 4-joint finger, an 11-variable QP). Written with numpy, each is dominated by the fixed cost
of the Python-level calls (0.3-1.5 us per numpy call, whatever it computes); the per-tick
numerical kernels are therefore compiled with numba (``@kernel``), once per machine: the
compiled code is cached next to the module (or in numba's user-wide cache when the package
folder is read-only), so only the first run of a new install pays the compilation.

Cache freshness. Numba stamps a cached kernel with the source of *its own* file only, so a
kernel that calls a kernel of another module (``contact_geometry`` calls ``closest_in_cone``)
would keep the old callee's machine code after the callee's file changes. Our kernels are
therefore stamped with the digest of every file of their top-level package that defines
kernels (:func:`kernel_sources_digest`): editing any of them recompiles all of them, which
is the only way to be sure a cached caller is never older than what it calls.

Kernels take and return plain floats and float64 arrays; the classes around them keep the
validation, the error messages and the objects of the public API.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
from numba.core import caching

F = TypeVar("F", bound=Callable[..., Any])

KERNEL_MARKER = b"@kernel"


def kernel_sources_digest(root: Path) -> bytes:
    """SHA-256 over the relative path and content of every ``*.py`` file under ``root`` that
    defines a kernel (contains ``@kernel``), in sorted order."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        source = path.read_bytes()
        if KERNEL_MARKER in source:
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(b"\0")
            digest.update(source)
            digest.update(b"\0")
    return digest.digest()


def top_level_package(py_file: Path) -> Path:
    """The outermost folder holding ``py_file`` through a chain of ``__init__.py`` files (the
    file's own folder when it is not in a package)."""
    folder = py_file.resolve().parent
    while (folder.parent / "__init__.py").is_file():
        folder = folder.parent
    return folder


@functools.cache
def _package_stamp(root: Path) -> bytes:
    return kernel_sources_digest(root)


class _PackageStampMixin:
    """Stamps a cached kernel with its package's kernel sources instead of its own file."""

    _py_file: str

    def get_source_stamp(self) -> bytes:
        return _package_stamp(top_level_package(Path(self._py_file)))


class _UserProvidedLocator(_PackageStampMixin, caching.UserProvidedCacheLocator):
    """``NUMBA_CACHE_DIR`` when set."""


class _InTreeLocator(_PackageStampMixin, caching.InTreeCacheLocator):
    """The module's ``__pycache__`` when writable."""


class _UserWideLocator(_PackageStampMixin, caching.UserWideCacheLocator):
    """Numba's user-wide cache folder (a read-only install)."""


class _KernelCacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [  # noqa: RUF012 (numba reads this class attribute)
        _UserProvidedLocator,
        _InTreeLocator,
        _UserWideLocator,
    ]


class _KernelCache(caching.FunctionCache):
    _impl_class = _KernelCacheImpl


def kernel(func: F) -> F:
    """Compile ``func`` with numba in nopython mode (cached on disk, no fast-math: IEEE
    semantics, so NaN and Inf propagate as they do in numpy; ``error_model="numpy"``: a
    division by zero gives Inf or NaN instead of raising)."""
    compiled = numba.njit(cache=False, nogil=True, fastmath=False, error_model="numpy")(func)
    # numba's own ``cache=True`` installs a FunctionCache stamped by this file alone; ours
    # is the same cache with the package-wide stamp (see the module docstring).
    compiled._cache = _KernelCache(compiled.py_func)  # type: ignore[attr-defined]
    return cast(F, compiled)
