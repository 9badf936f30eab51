"""Where the project's data folders are: ``urdf/``, ``sim/`` and ``formulations/``.

In a built wheel they are copied into ``qpfinger/data/<folder>``; in a source checkout or an
editable install they are read in place at the top of the repository.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, DataFileError

_PACKAGE_DIR = Path(__file__).resolve().parent
DATA_FOLDERS = ("formulations", "sim", "urdf")


def data_dir(folder: str) -> Path:
    """Return the directory of one data folder.

    Args:
        folder: one of ``"formulations"``, ``"sim"``, ``"urdf"``.

    Raises:
        DataFileError: unknown folder name, or the folder is missing from the installation.
    """
    if folder not in DATA_FOLDERS:
        raise DataFileError(f"unknown data folder {folder!r}; valid: {', '.join(DATA_FOLDERS)}")
    for candidate in (_PACKAGE_DIR / "data" / folder, _PACKAGE_DIR.parent / folder):
        if candidate.is_dir():
            return candidate
    raise DataFileError(
        f"data folder {folder!r} not found next to the qpfinger package ({_PACKAGE_DIR}); "
        "reinstall qpfinger"
    )


def data_path(folder: str, *parts: str) -> Path:
    """Return the path of a file inside a data folder, checking that it exists."""
    path = data_dir(folder).joinpath(*parts)
    if not path.exists():
        raise DataFileError(f"data file {path} does not exist")
    return path


def resolve_user_path(path: str | Path, folder: str) -> Path:
    """Resolve a user-given path: as given if it exists, else relative to a data folder.

    This lets a user write ``--suite default.toml`` or ``--suite sim/suites/default.toml``
    as well as a path of their own.
    """
    p = Path(path).expanduser()
    if p.exists():
        return p.resolve()
    base = data_dir(folder)
    subdirs = [d for d in base.iterdir() if d.is_dir()]
    names = [p] if p.suffix else [p, p.with_name(p.name + ".toml")]  # "default" = "default.toml"
    for q in names:
        for candidate in (base / q, base.parent / q, base / q.name, *(d / q.name for d in subdirs)):
            if candidate.exists():
                return candidate.resolve()
    shipped = sorted({f.stem for d in (base, *subdirs) for f in d.glob("*.toml")})
    raise DataFileError(
        f"file {str(path)!r} not found (also looked in {base}); "
        f"the shipped ones are: {', '.join(shipped) or 'none'}"
    )


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; ``what`` names it in errors (``"suite"``, ``"formulation"``).

    Raises:
        DataFileError: the path is a folder or cannot be read.
        ConfigError: not valid TOML, or not text.
    """
    if path.is_dir():
        raise DataFileError(f"{what} {path} is a folder, not a TOML file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {path} is not a text TOML file") from None
    except OSError as exc:
        raise DataFileError(f"{what} {path} cannot be read: {exc}") from None
