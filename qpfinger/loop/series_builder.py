"""Preallocated time series filled one control tick at a time."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


class SeriesBuilder:
    """Arrays of fixed per-tick shapes, grown (doubled) when full, NaN where not written.

    Args:
        shapes: each series' per-tick shape (``()`` for a scalar).
        capacity: ticks allocated at first.
    """

    def __init__(self, shapes: Mapping[str, tuple[int, ...]], capacity: int = 1024) -> None:
        capacity = max(1, int(capacity))
        self._data = {k: np.full((capacity, *shape), np.nan) for k, shape in shapes.items()}
        self._capacity = capacity
        self._i = 0

    @property
    def n(self) -> int:
        """Ticks recorded."""
        return self._i

    def next_row(self) -> tuple[int, dict[str, np.ndarray]]:
        """(index, series) of a new tick's row, to be written in place (``series[name][i] =
        value``; a series not written stays NaN). The arrays may be replaced when they grow:
        look them up by name at every row."""
        i = self._i
        data = self._data
        if i >= self._capacity:
            for k, arr in data.items():
                data[k] = np.concatenate([arr, np.full_like(arr, np.nan)])
            self._capacity = next(iter(data.values())).shape[0]
        self._i = i + 1
        return i, data

    def append(self, **values: Any) -> None:
        """Record one tick; keys are series names (a series not given stays NaN)."""
        i, data = self.next_row()
        for k, val in values.items():
            data[k][i] = val

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of the series, trimmed to the ticks recorded."""
        return {k: v[: self._i].copy() for k, v in self._data.items()}
