"""Exceptions of qpfinger.

Every error that a user can cause (a bad file, a bad name, a bad number) raises a subclass of
:class:`QPFingerError` whose message says what was wrong and what is valid. The command-line
tools turn these into one line on stderr and exit code 2.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class QPFingerError(Exception):
    """Base class of every error raised on purpose by qpfinger."""


class ConfigError(QPFingerError, ValueError):
    """A scenario, suite, formulation or settings value is invalid."""


class DataFileError(QPFingerError, FileNotFoundError):
    """A data file (URDF, taxel layout, model, log) is missing, truncated or malformed."""


class ModelError(QPFingerError):
    """The robot description cannot be loaded or disagrees with what the library needs."""


class UnknownNameError(QPFingerError, KeyError):
    """A name (finger, task, solver, scenario, ...) is not one of the valid choices."""

    def __init__(self, kind: str, name: object, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class InputError(QPFingerError, ValueError):
    """An array or number has the wrong shape, is not finite, or is out of range."""


class SolverError(QPFingerError):
    """A QP solver could not be built or used."""


class NoSolutionFound(SolverError):
    """The QP solver found no solution; the problem is attached for inspection.

    Attributes:
        problem: the ``qpsolvers.Problem`` (or compatible) that was solved.
        solver: name of the backend.
        status: the backend's status string.
    """

    def __init__(self, solver: str, status: str, problem: Any | None = None) -> None:
        self.solver = solver
        self.status = status
        self.problem = problem
        super().__init__(f"QP solver {solver!r} found no solution (status: {status})")


class CalibrationError(QPFingerError, ValueError):
    """A tactile calibration cannot be used or made: a calibration file of another format,
    finger or taxel count, or a calibration data set too poor to fit (too few contacts,
    degenerate force directions or magnitudes)."""


class HardwareError(QPFingerError):
    """The hand or a sensor cannot be used: a CAN interface or channel that does not exist, a
    hand that does not answer, a Xela server that does not answer or speaks another version,
    a mapping file that does not fit the server's sensor."""


class EpisodeError(QPFingerError):
    """An episode could not be run (bad scenario/controller pairing, simulator failure)."""


def require_finite(name: str, value: Any, shape: tuple[int, ...] | None = None) -> Any:
    """Check that ``value`` is a finite float array (of ``shape`` if given) and return it.

    Raises:
        InputError: wrong shape, not numeric, NaN or Inf.
    """
    import numpy as np

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be numeric, got {type(value).__name__}") from exc
    if shape is not None and arr.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or Inf: every entry must be finite")
    return arr


class OutputPathError(QPFingerError, OSError):
    """An output path cannot be used: a file where a folder is needed, a folder where a file
    is needed, or a place the user may not write."""
