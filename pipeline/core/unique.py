"""``np.unique`` replacements for integer arrays (medial graph, edge and face keys).

numpy 2.4's ``np.unique`` measured 19-34 s on 12M int64 values where ``np.sort``
takes 0.6 s (and ``axis=0`` on rows is slower still), which made the medial mesh
and the importance graph dominate ``medial_axis`` at 1M samples. These give the
same results as ``np.unique`` (sorted unique values; first index; inverse;
counts) from one stable radix argsort (:mod:`pipeline.core.meshkernels`), linear in
the number of values.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["unique_ints", "unique_int_rows"]


def unique_ints(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(unique sorted values, index of each one's first occurrence, inverse, counts)
    of a 1-D integer array."""
    a = np.ascontiguousarray(values, dtype=np.int64).ravel()
    if a.size == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, empty
    inverse, first, counts = _groups(a.reshape(-1, 1))
    return a[first], first, inverse, counts


def unique_int_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(rows, axis=0, return_index, return_inverse, return_counts)`` for
    (k, d) integer rows."""
    r = np.asarray(rows, dtype=np.int64)
    if len(r) == 0:
        empty = np.zeros(0, np.int64)
        return r.reshape(0, r.shape[1] if r.ndim == 2 else 0), empty, empty, empty
    low, high = r.min(axis=0), r.max(axis=0)
    span = [int(h) - int(lo) + 1 for lo, h in zip(low.tolist(), high.tolist(), strict=True)]
    if r.shape[1] > 1 and math.prod(span) < 2**62:
        # one packed int64 key per row (same order) sorts in fewer passes than the row
        key = np.zeros(len(r), np.int64)
        for d in range(r.shape[1]):
            key = key * span[d] + (r[:, d] - low[d])
        inverse, first, counts = _groups(key.reshape(-1, 1))
    else:
        inverse, first, counts = _groups(np.ascontiguousarray(r))
    return r[first], first, inverse, counts


def _groups(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inverse, first, counts) of the unique rows of (n, d) int64 ``rows`` (n > 0)."""
    # numba loaded on use: the gmsh child imports this module (export.fea.tets) and
    # never calls it; importing numba there cost each child start 0.5-0.8 s
    from pipeline.core.meshkernels import frozen, sorted_groups

    n = len(rows)
    inverse, first, counts = (np.empty(n, np.int64) for _ in range(3))
    k = sorted_groups(frozen(rows, np.int64), inverse, first, counts, np.empty((4, n), np.int64))
    return inverse, first[:k].copy(), counts[:k].copy()
