"""Classification of medial points by their contact groups (seed thesis chapter §2.2.2).

A medial ball touches the surface in a set of *contact groups*. Generic points
of a medial sheet touch it in two separate points (A1²), points of a Y-junction
curve in three or more (A1³), points of a sheet's free boundary in one point
of higher contact (A3). On a sample, the contacts of a ball are the samples
within ``r + contact_mm`` of its centre, and groups are the components of
those contacts linked at ``link_mm``. A single group that surrounds the ball
(the mean of the unit contact directions is short — a ring, as on the core of
a tube or strut) is labelled a curve point.
"""

from __future__ import annotations

from enum import IntEnum

import numba as nb
import numpy as np

from pipeline.medial.kdtree import build_tree, gather_within
from pipeline.tolerances import CLASSIFY_RING_MEAN_LENGTH

__all__ = ["Label", "classify"]

#: Contacts examined per ball (evenly subsampled beyond that).
_MAX_CONTACTS = 192


class Label(IntEnum):
    """Per-point medial label (stored as int8, written as the PLY ``label``)."""

    SHEET = 0
    JUNCTION = 1  # on a Y-junction curve: three or more contact groups
    BOUNDARY = 2  # on a sheet's free boundary: one point-like contact group
    CURVE = 3  # on a medial curve (tube / strut core): one ring-shaped contact group


def classify(
    points: np.ndarray, centers: np.ndarray, radii: np.ndarray, *, contact_mm: float,
    link_mm: float, tree: tuple | None = None,
) -> np.ndarray:
    """(k,) int8 labels of balls (centres (k,3), radii (k,)) against samples (n,3), mm.

    tree : :func:`.kdtree.build_tree` of ``points`` if the caller has it (built here if not).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if len(centers) == 0:
        return np.zeros(0, np.int8)
    if tree is None:
        tree = build_tree(pts)
    return _classify(tree, pts, np.ascontiguousarray(centers, dtype=np.float64),
                     np.ascontiguousarray(radii, dtype=np.float64), float(contact_mm),
                     float(link_mm) ** 2, CLASSIFY_RING_MEAN_LENGTH)


@nb.njit(parallel=True, cache=True)
def _classify(tree: tuple, pts: np.ndarray, centers: np.ndarray, radii: np.ndarray,
              contact_mm: float, link2: float, ring: float) -> np.ndarray:
    k = len(radii)
    out = np.zeros(k, np.int8)
    for b in nb.prange(k):
        buf = np.empty(8 * _MAX_CONTACTS, np.int64)
        c = centers[b]
        count = gather_within(tree, c, (radii[b] + contact_mm) ** 2, buf)
        m = min(count, len(buf))
        step = max(1, (m + _MAX_CONTACTS - 1) // _MAX_CONTACTS)
        idx = buf[0:m:step]
        parent = np.arange(len(idx))
        for u in range(len(idx)):
            for v in range(u + 1, len(idx)):
                d2 = 0.0
                for d in range(3):
                    d2 += (pts[idx[u], d] - pts[idx[v], d]) ** 2
                if d2 < link2:
                    ru, rv = _root(parent, u), _root(parent, v)
                    if ru != rv:
                        parent[max(ru, rv)] = min(ru, rv)
        n_groups = 0
        mean = np.zeros(3)
        for u in range(len(idx)):
            if _root(parent, u) == u:
                n_groups += 1
            e = pts[idx[u]] - c
            mean += e / max(np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2), 1e-300)
        if n_groups >= 3:
            out[b] = 1
        elif n_groups == 2:
            out[b] = 0
        else:
            length = np.sqrt(mean[0] ** 2 + mean[1] ** 2 + mean[2] ** 2) / max(len(idx), 1)
            out[b] = 3 if length < ring else 2
    return out


@nb.njit(cache=True)
def _root(parent: np.ndarray, u: int) -> int:
    while parent[u] != u:
        parent[u] = parent[parent[u]]
        u = parent[u]
    return u
