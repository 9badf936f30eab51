"""Compiled kernels: the one place that configures numba for the project.

The control tick is a chain of small computations on arrays of 3 to 120 numbers (30 taxels,
a 4-joint finger, an 11-variable QP). Written with numpy, each is dominated by the fixed cost
of the Python-level calls (0.3-1.5 us per numpy call, whatever it computes); the per-tick
numerical kernels are therefore compiled with numba (``@kernel``), once per machine: the
compiled code is cached next to the module (or in numba's user-wide cache when the package
folder is read-only), so only the first run of a new install pays the compilation.

Kernels take and return plain floats and float64 arrays; the classes around them keep the
validation, the error messages and the objects of the public API.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(func: F) -> F:
    """Compile ``func`` with numba in nopython mode (cached on disk, no fast-math: IEEE
    semantics, so NaN and Inf propagate as they do in numpy; ``error_model="numpy"``: a
    division by zero gives Inf or NaN instead of raising)."""
    compiled = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")(func)
    return cast(F, compiled)
