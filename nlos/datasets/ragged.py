"""Ragged-array helpers the real-data readers share: row ranges and scans grouped into frames."""

from __future__ import annotations

import numpy as np

__all__ = ["ranges", "group_by_window"]


def ranges(start: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(start[i], start[i] + length[i])`` without a loop."""
    start, length = np.asarray(start, dtype=np.int64), np.asarray(length, dtype=np.int64)
    ends = np.cumsum(length)
    return np.arange(ends[-1] if len(ends) else 0) - np.repeat(ends - length - start, length)


def group_by_window(t: np.ndarray, window: float) -> np.ndarray:
    """Index of the first scan of each frame for sorted scan times ``t``: a frame starts at the
    first scan not yet used and takes every following scan less than ``window`` after it (same
    unit as ``t``)."""
    first, i = [], 0
    while i < len(t):
        first.append(i)
        i = max(i + 1, int(np.searchsorted(t, t[i] + window, side="left")))
    return np.array(first, dtype=np.int64)
