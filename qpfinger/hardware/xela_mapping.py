"""Which server taxel is which fingertip taxel: the mapping file of a Xela Allegro kit.

The Allegro kit reports ONE sensor of many taxels (368 on the full kit: 4 fingertips x 30,
11 phalanges x 16, 3 palm pads x 24); the controller needs each fingertip's taxels in the
order of ``urdf/xela_fingertip_taxels.csv``. The file (``urdf/xela_allegro_mapping.toml``)::

    format = "qpfinger-xela-mapping"
    format_version = 1
    models = ["XR23AHRCPP"]   # server sensor models it fits (empty: any)
    sensor = 1                # the server's sensor number of the kit
    server_taxels = 368       # taxels the server reports for it
    zero = 32768              # raw reading of an unloaded taxel [counts], subtracted
    tare_frames = 0           # > 0: each taxel's zero is the mean of the first frames instead
    axis_sign = [1, 1, 1]     # sign of the server's x, y, z in the taxel frame {k}
    [fingers.index]
    first = 0                 # server taxels first .. first+29 are fingertip taxels 0..29
    # or: taxels = [...]      # one server taxel index per fingertip taxel

counts_k = axis_sign * (raw_{m(k)} - zero_{m(k)}), in the taxel frame {k} of the layout.

Validated on load: every index inside ``0..server_taxels-1``, as many indices as the layout
has taxels, no server taxel used twice, only known fingers and keys.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError
from qpfinger.resources import data_path, read_toml
from qpfinger.types import FINGERS, FloatArray

FORMAT = "qpfinger-xela-mapping"
_KEYS = {"format", "format_version", "models", "sensor", "server_taxels", "zero", "tare_frames",
         "axis_sign", "fingers"}  # fmt: skip


@dataclass(frozen=True)
class XelaMapping:
    """A validated mapping (see the module docstring).

    Attributes:
        path: the file it was read from ("" when built in code).
        models: sensor models it fits (empty: any).
        sensor: the server's sensor number.
        server_taxels: the sensor's taxel count on the server.
        zero: raw reading of an unloaded taxel [counts].
        tare_frames: frames averaged per taxel for its zero (0: use ``zero``).
        axis_sign: (3,) signs of x, y, z.
        fingers: finger -> (n,) server taxel index of each fingertip taxel.
    """

    path: str
    models: tuple[str, ...]
    sensor: int
    server_taxels: int
    zero: float
    tare_frames: int
    axis_sign: FloatArray
    fingers: dict[str, np.ndarray]

    @classmethod
    def default_path(cls) -> Path:
        """The shipped mapping, ``urdf/xela_allegro_mapping.toml``."""
        return data_path("urdf", "xela_allegro_mapping.toml")

    @classmethod
    def load(
        cls, path: str | Path | None = None, n_taxels: dict[str, int] | None = None
    ) -> XelaMapping:
        """Read and validate a mapping file (default: the shipped one).

        Args:
            path: the TOML file.
            n_taxels: the layout's taxel count per finger (default 30 each).

        Raises:
            ConfigError: the file's problem, named with the valid choices.
        """
        p = Path(path) if path is not None else cls.default_path()
        return cls.from_dict(read_toml(p, "Xela mapping"), str(p), n_taxels)

    @classmethod
    def from_dict(
        cls, d: dict[str, Any], path: str = "", n_taxels: dict[str, int] | None = None
    ) -> XelaMapping:
        """Validate a parsed mapping (see :meth:`load`)."""
        where = f"Xela mapping {path}" if path else "Xela mapping"

        def bad(msg: str) -> ConfigError:
            return ConfigError(f"{where}: {msg}")

        extra = set(d) - _KEYS
        if extra:
            raise bad(f"unknown keys {sorted(extra)}; valid: {', '.join(sorted(_KEYS))}")
        if d.get("format") != FORMAT or d.get("format_version") != 1:
            raise bad(f"format must be {FORMAT!r} with format_version = 1")
        try:
            sensor = int(d.get("sensor", 1))
            total = int(d["server_taxels"])
            zero = float(d.get("zero", 0.0))
            tare = int(d.get("tare_frames", 0))
        except (KeyError, TypeError, ValueError) as exc:
            raise bad(
                f"sensor, server_taxels, zero and tare_frames must be numbers ({exc})"
            ) from None
        if total <= 0 or sensor < 1 or tare < 0:
            raise bad("server_taxels must be > 0, sensor >= 1, tare_frames >= 0")
        sign = np.asarray(d.get("axis_sign", [1, 1, 1]), dtype=float)
        if sign.shape != (3,) or not np.all(np.abs(sign) == 1):
            raise bad(f"axis_sign must be three of +1 / -1, got {d.get('axis_sign')}")
        models = d.get("models", [])
        if not isinstance(models, list) or not all(isinstance(m, str) for m in models):
            raise bad("models must be a list of sensor model names")
        fingers_in = d.get("fingers", {})
        if not isinstance(fingers_in, dict) or not fingers_in:
            raise bad(
                f"needs a [fingers.<name>] table per fingertip; valid names: {', '.join(FINGERS)}"
            )
        counts = n_taxels or dict.fromkeys(FINGERS, 30)
        fingers: dict[str, np.ndarray] = {}
        used: dict[int, str] = {}
        for name, spec in fingers_in.items():
            if name not in FINGERS:
                raise bad(f"unknown finger {name!r}; valid: {', '.join(FINGERS)}")
            n = counts.get(name, 30)
            if (
                not isinstance(spec, dict)
                or len(set(spec) & {"first", "taxels"}) != 1
                or (set(spec) - {"first", "taxels"})
            ):
                raise bad(f"fingers.{name} needs exactly one of 'first' or 'taxels'")
            if "first" in spec:
                idx = np.arange(int(spec["first"]), int(spec["first"]) + n)
            else:
                idx = np.asarray(spec["taxels"])
                if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
                    raise bad(f"fingers.{name}.taxels must be a list of integers")
            if idx.shape[0] != n:
                raise bad(
                    f"fingers.{name} maps {idx.shape[0]} taxels, the fingertip layout has {n}"
                )
            if idx.min() < 0 or idx.max() >= total:
                worst = int(idx.max() if idx.max() >= total else idx.min())
                raise bad(
                    f"fingers.{name} uses server taxel {worst}, outside 0..{total - 1} "
                    f"(server_taxels = {total})"
                )
            for i in idx.tolist():
                if i in used:
                    raise bad(f"server taxel {i} is mapped twice ({used[i]} and {name})")
                used[i] = name
            fingers[name] = idx.astype(np.int64)
        return cls(path, tuple(models), sensor, total, zero, tare, sign, fingers)

    def check_server(self, model: str, taxels: int) -> None:
        """Raise a ConfigError when the server's sensor does not fit this mapping."""
        where = f"Xela mapping {self.path}" if self.path else "Xela mapping"
        if taxels != self.server_taxels:
            raise ConfigError(
                f"{where} is for {self.server_taxels} taxels, the server's sensor {self.sensor} "
                f"reports {taxels}"
            )
        if self.models and model not in self.models:
            raise ConfigError(
                f"{where} fits sensor models {', '.join(self.models)}; the server's sensor "
                f"{self.sensor} is {model!r}"
            )

    def counts(self, raw: FloatArray, zero: FloatArray | None = None) -> dict[str, FloatArray]:
        """Fingertip counts (n, 3) per mapped finger of one sensor's raw readings (N, 3);
        ``zero`` (N, 3) replaces the file's constant zero (a tare)."""
        z = self.zero if zero is None else zero
        d = (np.asarray(raw, dtype=float) - z) * self.axis_sign
        return {f: d[idx] for f, idx in self.fingers.items()}
