"""Sort-based ``np.unique`` replacements for integer arrays (medial graph, edge and face keys).

numpy 2.4's ``np.unique`` measured 19-34 s on 12M int64 values where ``np.sort``
takes 0.6 s (and ``axis=0`` on rows is slower still), which made the medial mesh
and the importance graph dominate ``medial_axis`` at 1M samples. These give the
same results as ``np.unique`` (sorted unique values; first index; inverse;
counts) from one stable argsort.
"""

from __future__ import annotations

import numpy as np

__all__ = ["unique_ints", "unique_int_rows"]


def unique_ints(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(unique sorted values, index of each one's first occurrence, inverse, counts)
    of a 1-D integer array."""
    a = np.asarray(values, dtype=np.int64).ravel()
    if a.size == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, empty
    order = np.argsort(a, kind="stable")
    srt = a[order]
    start = np.ones(len(a), bool)
    start[1:] = srt[1:] != srt[:-1]
    group = np.cumsum(start) - 1
    inverse = np.empty(len(a), np.int64)
    inverse[order] = group
    first = order[start]
    counts = np.diff(np.append(np.flatnonzero(start), len(a)))
    return srt[start], first, inverse, counts


def unique_int_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(rows, axis=0, return_index, return_inverse, return_counts)`` for
    (k, d) non-negative-after-shift integer rows whose packed key fits in int64."""
    r = np.asarray(rows, dtype=np.int64)
    if len(r) == 0:
        empty = np.zeros(0, np.int64)
        return r.reshape(0, r.shape[1] if r.ndim == 2 else 0), empty, empty, empty
    low = r.min(axis=0)
    span = r.max(axis=0) - low + 1
    if float(np.prod(span.astype(np.float64))) >= 2.0**62:
        uniq, first, inverse, counts = np.unique(r, axis=0, return_index=True,
                                                 return_inverse=True, return_counts=True)
        return uniq, first, inverse.ravel(), counts
    key = np.zeros(len(r), np.int64)
    for d in range(r.shape[1]):
        key = key * span[d] + (r[:, d] - low[d])
    _, first, inverse, counts = unique_ints(key)
    return r[first], first, inverse, counts
