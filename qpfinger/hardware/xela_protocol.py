"""The Xela server's websocket JSON: the parser of server versions 1.7.6, 1.7.7 and 1.8, and
the encoder a simulated server uses.

What the server sends (one JSON object per websocket text message, about 100 per second):

* first ``{"message": "Welcome", "type": "welcome", "version": "1.7.6", ...}``;
* then ``routine`` frames: ``message`` (a frame number), ``time`` (the server's Unix time [s]),
  ``type = "routine"``, ``sensors`` (their count), and one key per sensor, ``"1"``, ``"2"``,
  ..., each ``{"time", "sensor", "model", "taxels", "data", "calibrated"?, "temp"?}``.

The per-sensor ``data`` holds ``3 x taxels`` raw readings, x, y, z of each taxel in turn:

====== ==========================================================================
1.7.6  a comma-separated string of hexadecimal numbers (``"7FF0,8004,7A10,..."``)
1.7.7  a list of integers
1.8    the hexadecimal string again, plus the same values as an ``integer`` list
====== ==========================================================================

``calibrated`` (when the server calibrates, ``calibration = on`` in its ``xServ.ini``) is a
list of ``3 x taxels`` forces [N]; ``temp`` a list of per-taxel temperatures or one number.

:class:`XelaParser` turns a message into :class:`XelaSensorReading`s and never raises: a
message that is not JSON, a sensor whose value count is not ``3 x taxels``, a value that is not
a number are counted (:attr:`XelaParser.counts`) and skipped.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpfinger.types import FloatArray

log = logging.getLogger(__name__)

SUPPORTED_VERSIONS = ("1.7.6", "1.7.7", "1.8")
"""Server versions whose frames the parser reads (1.8 covers 1.8.x)."""


def version_family(version: str) -> str | None:
    """The supported family of a server version string (``"1.8.0_1234"`` -> ``"1.8"``), or
    None when it is not one of :data:`SUPPORTED_VERSIONS`."""
    v = str(version).strip().split("_")[0]
    for fam in SUPPORTED_VERSIONS:
        if v == fam or v.startswith(fam + "."):
            return fam
    return None


@dataclass(frozen=True)
class XelaSensorReading:
    """One sensor of one routine frame.

    Attributes:
        sensor: the server's sensor number (1, 2, ...).
        model: the sensor model (e.g. ``XR23AHRCPP``, the Allegro kit, right hand).
        time: the server's time of the reading [s].
        message: the routine frame's number.
        raw: (taxels, 3) raw readings x, y, z.
        calibrated: (taxels, 3) forces [N] when the server provides them, else None.
        temperature: mean temperature the server reports [degC], NaN when absent.
    """

    sensor: int
    model: str
    time: float
    message: int
    raw: FloatArray
    calibrated: FloatArray | None
    temperature: float


@dataclass(frozen=True)
class XelaWelcome:
    """The server's welcome: its version string and the supported family (None if not)."""

    version: str
    family: str | None


def _numbers(values: Any, n: int, hex_ok: bool) -> FloatArray | None:
    if isinstance(values, str):
        if not hex_ok:
            return None
        parts = [p for p in values.replace(" ", "").split(",") if p]
        try:
            out = np.array([int(p, 16) for p in parts], dtype=float)
        except ValueError:
            return None
    elif isinstance(values, list):
        try:
            out = np.array([float(v) for v in values], dtype=float)
        except (TypeError, ValueError):
            return None
    else:
        return None
    if out.shape != (n,) or not np.all(np.isfinite(out)):
        return None
    return out


class XelaParser:
    """Parse the server's messages (see the module docstring); counts what it skips."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {
            "messages": 0, "routine": 0, "malformed_json": 0, "malformed_sensor": 0,
            "other_type": 0,
        }  # fmt: skip

    def _skip(self, kind: str, why: str) -> None:
        self.counts[kind] += 1
        if self.counts[kind] == 1:
            log.warning("Xela: %s (counted, skipped)", why)

    def parse(self, text: str | bytes) -> XelaWelcome | list[XelaSensorReading] | None:
        """A welcome, the readings of a routine frame, or None (skipped and counted)."""
        self.counts["messages"] += 1
        try:
            obj = json.loads(text)
        except (ValueError, UnicodeDecodeError):
            self._skip("malformed_json", "a message that is not JSON")
            return None
        if not isinstance(obj, dict):
            self._skip("malformed_json", "a JSON message that is not an object")
            return None
        kind = str(obj.get("type", "")).lower()
        if kind == "welcome" or str(obj.get("message", "")).lower() == "welcome":
            version = str(obj.get("version", ""))
            return XelaWelcome(version, version_family(version))
        if kind not in ("routine", ""):
            self.counts["other_type"] += 1
            return None
        self.counts["routine"] += 1
        try:
            number = int(obj.get("message", 0))
        except (TypeError, ValueError):
            number = 0
        frame_time = obj.get("time", math.nan)
        out = []
        for key, sens in obj.items():
            if not (isinstance(key, str) and key.isdigit()):
                continue
            r = self._sensor(key, sens, number, frame_time)
            if r is not None:
                out.append(r)
        return out

    def _sensor(self, key: str, s: Any, number: int, frame_time: Any) -> XelaSensorReading | None:
        if not isinstance(s, dict):
            self._skip("malformed_sensor", f"sensor {key} is not an object")
            return None
        try:
            taxels = int(s.get("taxels", -1))
            t = float(s.get("time", frame_time))
        except (TypeError, ValueError):
            self._skip("malformed_sensor", f"sensor {key} has a bad taxel count or time")
            return None
        if taxels <= 0 or not math.isfinite(t):
            self._skip("malformed_sensor", f"sensor {key} has no taxels or no time")
            return None
        n = 3 * taxels
        raw = None
        if "integer" in s:  # 1.8: the integer list beside the hex string
            raw = _numbers(s["integer"], n, hex_ok=False)
        if raw is None:
            raw = _numbers(s.get("data"), n, hex_ok=True)
        if raw is None:
            self._skip(
                "malformed_sensor", f"sensor {key}: data is not {n} numbers (3 x {taxels} taxels)"
            )
            return None
        cal = None
        if s.get("calibrated") is not None:
            cal = _numbers(s["calibrated"], n, hex_ok=False)
            if cal is None:
                self._skip("malformed_sensor", f"sensor {key}: calibrated is not {n} numbers")
                return None
            cal = cal.reshape(taxels, 3)
        temp = s.get("temp")
        try:
            temperature = (
                float(np.mean(np.asarray(temp, dtype=float))) if temp is not None else math.nan
            )
        except (TypeError, ValueError):
            temperature = math.nan
        try:
            sensor_no = int(s.get("sensor", key))
        except (TypeError, ValueError):
            sensor_no = int(key)
        return XelaSensorReading(
            sensor_no, str(s.get("model", "")), t, number, raw.reshape(taxels, 3), cal, temperature
        )


# -- the server's side (a simulated server encodes with these) ------------------------------
def welcome_message(version: str) -> str:
    """The server's first message."""
    return json.dumps({"message": "Welcome", "type": "welcome", "version": version})


def routine_message(number: int, time_s: float, sensors: list[dict[str, Any]], version: str) -> str:
    """A routine frame in the format of server ``version``.

    Args:
        number: the frame's number.
        time_s: the server's time [s].
        sensors: per sensor ``{"sensor": int, "model": str, "raw": (taxels, 3) ints,
            "calibrated": (taxels, 3) floats or None, "temp": float or None}``.
        version: one of :data:`SUPPORTED_VERSIONS` (or a string of that family).
    """
    fam = version_family(version)
    if fam is None:
        raise ValueError(f"unknown Xela server version {version!r}; valid: {SUPPORTED_VERSIONS}")
    obj: dict[str, Any] = {
        "message": number, "time": time_s, "type": "routine", "version": version,
        "sensors": len(sensors),
    }  # fmt: skip
    for s in sensors:
        raw = np.asarray(s["raw"], dtype=np.int64)
        flat = [int(v) for v in raw.reshape(-1)]
        entry: dict[str, Any] = {
            "time": time_s, "sensor": str(s["sensor"]), "model": s["model"],
            "taxels": int(raw.shape[0]),
        }  # fmt: skip
        hexed = ",".join(f"{v:04X}" for v in flat)
        if fam == "1.7.7":
            entry["data"] = flat
        else:
            entry["data"] = hexed
            if fam == "1.8":
                entry["integer"] = flat
        cal = s.get("calibrated")
        if cal is not None:
            entry["calibrated"] = [float(v) for v in np.asarray(cal, dtype=float).reshape(-1)]
        if s.get("temp") is not None:
            entry["temp"] = [float(s["temp"])] * int(raw.shape[0])
        obj[str(s["sensor"])] = entry
    return json.dumps(obj)
