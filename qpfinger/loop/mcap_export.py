"""Export a log (controller log, and the ground truth when there is one) to MCAP.

MCAP is the log container Foxglove and the ROS 2 tools (``ros2 bag`` with the MCAP storage)
open. One channel per series, topic ``/qpfinger/<series>`` (a finger's other than the first:
``/qpfinger/<finger>/<series>``), JSON messages ``{"t": t, "value": x}`` (x a number or a list
of numbers, null for NaN) described by a JSON-schema; log and publish time are the tick's time
on the controller's clock in integer nanoseconds. The metadata travels as the attachment
``meta.json`` (``application/json``) and as the MCAP metadata record ``qpfinger`` (log format
version, controlled fingers, which series are ground truth).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpfinger.exceptions import InputError
from qpfinger.loop.controller_log import LOG_FORMAT_VERSION
from qpfinger.resources import write_atomic

TOPIC_PREFIX = "/qpfinger/"
"""Prefix of every channel's topic."""

_SCALAR_SCHEMA = {
    "type": "object",
    "properties": {"t": {"type": "number"}, "value": {"type": ["number", "null"]}},
    "required": ["t", "value"],
}
_VECTOR_SCHEMA = {
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "value": {"type": "array", "items": {"type": ["number", "null"]}},
    },
    "required": ["t", "value"],
}


def topic_of(series: str) -> str:
    """The channel topic of a series (``<finger>.<name>`` becomes ``<finger>/<name>``)."""
    return TOPIC_PREFIX + series.replace(".", "/")


def _clean(x: Any) -> Any:
    """A JSON value for one tick of a series: NaN and Inf become None."""
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x if math.isfinite(x) else None


def export_mcap(
    series: Mapping[str, np.ndarray], meta: Mapping[str, Any], path: str | Path,
    ground_truth: Sequence[str] = (),
) -> Path:  # fmt: skip
    """Write the series and metadata of a log as an MCAP file (see the module docstring);
    return its path. ``ground_truth``: the series only a simulator knows.

    Raises:
        InputError: a log without a time series ``t``, or a non-finite or negative time.
        OutputPathError: ``path`` is a folder or cannot be written.
    """
    from mcap.writer import Writer

    if "t" not in series:
        raise InputError("a log to export needs its time series 't'")
    t = np.asarray(series["t"], dtype=float)
    if t.size and not (np.all(np.isfinite(t)) and t.min() >= 0.0):
        raise InputError("a log to export needs finite times >= 0 [s]")
    stamps = [round(x * 1e9) for x in t.tolist()]
    t_list = t.tolist()

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            w = Writer(f)
            w.start(profile="", library="qpfinger")
            schemas = {
                "scalar": w.register_schema(
                    "qpfinger.Scalar", "jsonschema", json.dumps(_SCALAR_SCHEMA).encode()
                ),
                "vector": w.register_schema(
                    "qpfinger.Vector", "jsonschema", json.dumps(_VECTOR_SCHEMA).encode()
                ),
            }
            for name, arr in series.items():
                if name == "t":
                    continue
                a = np.asarray(arr, dtype=float)
                kind = "scalar" if a.ndim == 1 else "vector"
                channel = w.register_channel(
                    topic_of(name), "json", schemas[kind],
                    {"ground_truth": str(name in ground_truth).lower()},
                )  # fmt: skip
                rows = a.reshape(a.shape[0], -1).tolist() if kind == "vector" else a.tolist()
                for i, (ti, ns, v) in enumerate(zip(t_list, stamps, rows, strict=True)):
                    msg = json.dumps({"t": ti, "value": _clean(v)}).encode()
                    w.add_message(channel, ns, msg, ns, sequence=i)
            end = stamps[-1] if stamps else 0
            w.add_attachment(
                0, end, "meta.json", "application/json", json.dumps(dict(meta)).encode()
            )
            w.add_metadata(
                "qpfinger",
                {
                    "log_format_version": str(LOG_FORMAT_VERSION),
                    "fingers": json.dumps(meta.get("fingers", [meta.get("finger", "")])),
                    "ground_truth": json.dumps([k for k in series if k in ground_truth]),
                },
            )
            w.finish()

    return write_atomic(path, write)
