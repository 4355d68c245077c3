"""A compiled (numba) kd-tree for the medial-axis inner loops.

scipy's ``cKDTree`` is ~100x too slow when queried from the mid-plane of
planar, CAD-like samples (DESIGN §5), and it cannot be called from numba code.
This tree is built once in compiled code (median split on the widest axis,
quickselect, leaves of :data:`LEAF_SIZE` points) and queried from ``prange``
loops: :func:`nearest_within` (nearest point to a query within a radius,
excluding up to two indices and points coincident with a third one) and
:func:`count_within` / :func:`gather_within` (all points within a radius).

The tree is a tuple of arrays so it passes straight into jitted functions:
``(points in tree order (n,3) f8, perm (n,) i8 (tree order → input index),
lo (m,) i8, hi (m,) i8, left (m,) i8,
right (m,) i8, box_min (m,3) f8, box_max (m,3) f8, disk_centre (m,3) f8,
disk_normal (m,3) f8, disk_half_thickness (m,) f8, disk_radius (m,) f8)``;
node 0 is the root, ``left == -1`` marks a leaf holding ``points[lo:hi]``
(input indices ``perm[lo:hi]``); storing the points in tree order keeps a
leaf's points in one cache line run, which made queries ~5x faster.

Surface samples make leaves thin, nearly planar patches. Besides its
axis-aligned box every small node stores the thickened disk (centroid, PCA normal,
half-thickness, radius) holding its points; the distance bound to that disk is
much tighter for a ball tangent to a curved surface along a curve (the torus
core's balls touch a whole circle), where box bounds visit ~4x more leaves.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["LEAF_SIZE", "build_tree", "nearest_within", "gather_within"]

#: Points per leaf; 8–16 is fastest for 3-D nearest-neighbour queries.
LEAF_SIZE = 12
#: Nodes with at most this many points also store a bounding disk (small patches
#: of a smooth surface are nearly planar; larger ones gain nothing from it).
DISK_MAX_POINTS = 200
_STACK = 128


def build_tree(points: np.ndarray) -> tuple:
    """Kd-tree over ``points`` (n, 3) float64 (copied, contiguous)."""
    pts = np.ascontiguousarray(points, dtype=np.float64).copy()
    n = len(pts)
    max_nodes = max(1, 2 * (n // max(1, LEAF_SIZE // 2)) + 2)
    built = _build(pts, max_nodes)
    ordered = np.ascontiguousarray(pts[built[0]])
    return (ordered, *built, *_leaf_disks(pts, *built[:4]))


@nb.njit(cache=True)
def _select(perm: np.ndarray, pts: np.ndarray, lo: int, hi: int, k: int, axis: int) -> None:
    """Quickselect: reorder perm[lo:hi] so perm[k] has the k-th smallest coordinate."""
    left, right = lo, hi - 1
    while right > left:
        mid = (left + right) // 2
        pivot = pts[perm[mid], axis]
        i, j = left, right
        while i <= j:
            while pts[perm[i], axis] < pivot:
                i += 1
            while pts[perm[j], axis] > pivot:
                j -= 1
            if i <= j:
                t = perm[i]
                perm[i] = perm[j]
                perm[j] = t
                i += 1
                j -= 1
        if k <= j:
            right = j
        elif k >= i:
            left = i
        else:
            return


@nb.njit(cache=True)
def _build(pts: np.ndarray, max_nodes: int) -> tuple:
    n = pts.shape[0]
    perm = np.arange(n)
    lo = np.zeros(max_nodes, np.int64)
    hi = np.zeros(max_nodes, np.int64)
    left = -np.ones(max_nodes, np.int64)
    right = -np.ones(max_nodes, np.int64)
    box_min = np.zeros((max_nodes, 3))
    box_max = np.zeros((max_nodes, 3))
    stack = np.zeros(_STACK, np.int64)
    lo[0], hi[0] = 0, n
    n_nodes, top = 1, 1
    stack[0] = 0
    while top > 0:
        top -= 1
        node = stack[top]
        a, b = lo[node], hi[node]
        for d in range(3):
            box_min[node, d] = np.inf
            box_max[node, d] = -np.inf
        for i in range(a, b):
            for d in range(3):
                v = pts[perm[i], d]
                box_min[node, d] = min(box_min[node, d], v)
                box_max[node, d] = max(box_max[node, d], v)
        if b - a <= LEAF_SIZE:
            continue
        axis = 0
        for d in range(1, 3):
            if box_max[node, d] - box_min[node, d] > box_max[node, axis] - box_min[node, axis]:
                axis = d
        mid = (a + b) // 2
        _select(perm, pts, a, b, mid, axis)
        lo[n_nodes], hi[n_nodes] = a, mid
        lo[n_nodes + 1], hi[n_nodes + 1] = mid, b
        stack[top] = n_nodes
        stack[top + 1] = n_nodes + 1
        top += 2
        left[node], right[node] = n_nodes, n_nodes + 1
        n_nodes += 2
    return (perm, lo[:n_nodes].copy(), hi[:n_nodes].copy(), left[:n_nodes].copy(),
            right[:n_nodes].copy(), box_min[:n_nodes].copy(), box_max[:n_nodes].copy())


@nb.njit(cache=True, parallel=True)
def _leaf_disks(pts: np.ndarray, perm: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                left: np.ndarray) -> tuple:
    m = len(lo)
    centre = np.zeros((m, 3))
    normal = np.zeros((m, 3))
    half = np.full(m, np.inf)
    radius = np.full(m, np.inf)
    for node in nb.prange(m):
        if hi[node] - lo[node] > DISK_MAX_POINTS or hi[node] - lo[node] < 3:
            continue
        a, b = lo[node], hi[node]
        cen = np.zeros(3)
        for i in range(a, b):
            cen += pts[perm[i]]
        cen /= b - a
        cov = np.zeros((3, 3))
        for i in range(a, b):
            d = pts[perm[i]] - cen
            cov += np.outer(d, d)
        _, vecs = np.linalg.eigh(cov)
        nrm = vecs[:, 0].copy()
        h, r = 0.0, 0.0
        for i in range(a, b):
            d = pts[perm[i]] - cen
            h = max(h, abs(d[0] * nrm[0] + d[1] * nrm[1] + d[2] * nrm[2]))
            r = max(r, np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2))
        centre[node], normal[node], half[node], radius[node] = cen, nrm, h, r
    return centre, normal, half, radius


@nb.njit(cache=True, inline="always")
def _disk_dist2(q: np.ndarray, centre: np.ndarray, normal: np.ndarray, half: np.ndarray,
                radius: np.ndarray, node: int) -> float:
    """Lower bound of the squared distance from q to the leaf's points (0 if unknown)."""
    if not np.isfinite(half[node]):
        return 0.0
    d0, d1, d2 = q[0] - centre[node, 0], q[1] - centre[node, 1], q[2] - centre[node, 2]
    a = d0 * normal[node, 0] + d1 * normal[node, 1] + d2 * normal[node, 2]
    lat2 = d0 * d0 + d1 * d1 + d2 * d2 - a * a
    hn = max(0.0, abs(a) - half[node])
    lat = max(0.0, np.sqrt(max(lat2, 0.0)) - radius[node])
    return hn * hn + lat * lat


@nb.njit(cache=True, inline="always")
def _box_dist2(q: np.ndarray, bmin: np.ndarray, bmax: np.ndarray, node: int) -> float:
    s = 0.0
    for d in range(3):
        v = q[d]
        if v < bmin[node, d]:
            s += (bmin[node, d] - v) ** 2
        elif v > bmax[node, d]:
            s += (v - bmax[node, d]) ** 2
    return s


@nb.njit(cache=True)
def nearest_within(tree: tuple, q: np.ndarray, radius2: float, skip_a: int, skip_b: int,
                   origin: np.ndarray, coincident2: float) -> tuple:
    """Index and squared distance of the point nearest ``q`` with d² < ``radius2``.

    Points ``skip_a``/``skip_b`` and points within sqrt(``coincident2``) of
    ``origin`` are ignored. Returns ``(-1, radius2)`` if there is none.
    """
    pts, perm, lo, hi, left, right, bmin, bmax, dc, dn, dh, dr = tree
    best, best_d2 = -1, radius2
    stack = np.empty(_STACK, np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if _box_dist2(q, bmin, bmax, node) >= best_d2:
            continue
        if left[node] < 0:
            if _disk_dist2(q, dc, dn, dh, dr, node) >= best_d2:
                continue
            for i in range(lo[node], hi[node]):
                j = perm[i]
                if j == skip_a or j == skip_b:
                    continue
                d2 = 0.0
                o2 = 0.0
                for d in range(3):
                    d2 += (pts[i, d] - q[d]) ** 2
                    o2 += (pts[i, d] - origin[d]) ** 2
                if d2 < best_d2 and o2 > coincident2:
                    best, best_d2 = j, d2
            continue
        a, b = left[node], right[node]
        da, db = _box_dist2(q, bmin, bmax, a), _box_dist2(q, bmin, bmax, b)
        if da < db:  # push the farther child first so the nearer is searched first
            stack[top] = b
            stack[top + 1] = a
        else:
            stack[top] = a
            stack[top + 1] = b
        top += 2
    return best, best_d2


@nb.njit(cache=True)
def gather_within(tree: tuple, q: np.ndarray, radius2: float, out: np.ndarray) -> int:
    """Write indices of points with d² <= ``radius2`` into ``out``; return their count.

    At most ``len(out)`` are written; the count returned may exceed it.
    """
    pts, perm, lo, hi, left, right, bmin, bmax, dc, dn, dh, dr = tree
    stack = np.empty(_STACK, np.int64)
    stack[0] = 0
    top, count = 1, 0
    while top > 0:
        top -= 1
        node = stack[top]
        if _box_dist2(q, bmin, bmax, node) > radius2:
            continue
        if left[node] < 0:
            if _disk_dist2(q, dc, dn, dh, dr, node) > radius2:
                continue
            for i in range(lo[node], hi[node]):
                j = perm[i]
                d2 = 0.0
                for d in range(3):
                    d2 += (pts[i, d] - q[d]) ** 2
                if d2 <= radius2:
                    if count < len(out):
                        out[count] = j
                    count += 1
            continue
        stack[top] = left[node]
        stack[top + 1] = right[node]
        top += 2
    return count
