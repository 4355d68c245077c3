"""A compiled (numba) kd-tree for the medial-axis inner loops.

scipy's ``cKDTree`` is ~100x too slow when queried from the mid-plane of
planar, CAD-like samples (DESIGN §5), and it cannot be called from numba code.
This tree is built once in compiled code (median split on the widest axis,
quickselect, leaves of :data:`LEAF_SIZE` points) and queried from ``prange``
loops: :func:`nearest_within` (nearest point to a query within a radius,
excluding up to two indices and points coincident with a third one) and
:func:`gather_within` (all points within a radius).

The tree is a tuple of four arrays so it passes straight into jitted functions:
``(points in tree order (n,3) f8, perm (n,) i8 (tree order → input index),
inode (m,4) i8 [lo, hi, left, right], fnode (m,16) f8 [box_min(3), box_max(3),
disk_centre(3), disk_normal(3), disk_half_thickness, disk_radius, 0, 0])``;
node 0 is the root, ``left == -1`` marks a leaf holding ``points[lo:hi]``
(input indices ``perm[lo:hi]``). A node's bounds are one 128-byte row: a
query touches two cache lines per node instead of eight separate arrays
(measured ~1.5x on the shrinking ball), and storing the points in tree order
keeps a leaf's points in one run (~5x over input order).

Surface samples make leaves thin, nearly planar patches. Besides its
axis-aligned box every small node stores the thickened disk (centroid,
normal of least variance, half-thickness, radius) holding its points; the
distance bound to that disk is much tighter for a ball tangent to a curved
surface along a curve (the torus core's balls touch a whole circle), where box
bounds visit ~4x more nodes. The disk normal comes from a closed-form 3x3
eigen-solve (any normal gives a valid bound; LAPACK per node cost 1.7 s at 1M).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["LEAF_SIZE", "build_tree", "nearest_within", "gather_within"]

#: Points per leaf (8–32 measured within 10 % of each other at 1M torus samples; 16 best).
LEAF_SIZE = 16
#: Nodes with at most this many points also store a bounding disk (small patches
#: of a smooth surface are nearly planar; larger ones gain nothing from it).
DISK_MAX_POINTS = 400
_STACK = 128
# fnode columns
_BMIN, _BMAX, _DC, _DN, _DH, _DR = 0, 3, 6, 9, 12, 13


def build_tree(points: np.ndarray) -> tuple:
    """Kd-tree over ``points`` (n, 3) float64 (copied, contiguous)."""
    pts = np.ascontiguousarray(points, dtype=np.float64).copy()
    n = len(pts)
    max_nodes = max(1, 2 * (n // max(1, LEAF_SIZE // 2)) + 2)
    perm, inode, fnode = _build(pts, max_nodes)
    ordered = np.ascontiguousarray(pts[perm])
    _node_disks(ordered, inode, fnode)
    return (ordered, perm, inode, fnode)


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
    inode = np.full((max_nodes, 4), -1, np.int64)
    fnode = np.zeros((max_nodes, 16))
    stack = np.zeros(_STACK, np.int64)
    inode[0, 0], inode[0, 1] = 0, n
    n_nodes, top = 1, 1
    stack[0] = 0
    while top > 0:
        top -= 1
        node = stack[top]
        a, b = inode[node, 0], inode[node, 1]
        for d in range(3):
            fnode[node, _BMIN + d] = np.inf
            fnode[node, _BMAX + d] = -np.inf
        for i in range(a, b):
            for d in range(3):
                v = pts[perm[i], d]
                fnode[node, _BMIN + d] = min(fnode[node, _BMIN + d], v)
                fnode[node, _BMAX + d] = max(fnode[node, _BMAX + d], v)
        fnode[node, _DH] = np.inf
        if b - a <= LEAF_SIZE:
            continue
        axis = 0
        for d in range(1, 3):
            if (fnode[node, _BMAX + d] - fnode[node, _BMIN + d]
                    > fnode[node, _BMAX + axis] - fnode[node, _BMIN + axis]):
                axis = d
        mid = (a + b) // 2
        _select(perm, pts, a, b, mid, axis)
        inode[n_nodes, 0], inode[n_nodes, 1] = a, mid
        inode[n_nodes + 1, 0], inode[n_nodes + 1, 1] = mid, b
        stack[top] = n_nodes
        stack[top + 1] = n_nodes + 1
        top += 2
        inode[node, 2], inode[node, 3] = n_nodes, n_nodes + 1
        n_nodes += 2
    return perm, inode[:n_nodes].copy(), fnode[:n_nodes].copy()


@nb.njit(cache=True, parallel=True)
def _node_disks(pts: np.ndarray, inode: np.ndarray, fnode: np.ndarray) -> None:
    """Fill the disk columns of every node of 3..DISK_MAX_POINTS (tree-ordered) points."""
    for node in nb.prange(len(inode)):
        a, b = inode[node, 0], inode[node, 1]
        if b - a > DISK_MAX_POINTS or b - a < 3:
            continue
        c0 = c1 = c2 = 0.0
        for i in range(a, b):
            c0 += pts[i, 0]
            c1 += pts[i, 1]
            c2 += pts[i, 2]
        c0 /= b - a
        c1 /= b - a
        c2 /= b - a
        xx = xy = xz = yy = yz = zz = 0.0
        for i in range(a, b):
            d0, d1, d2 = pts[i, 0] - c0, pts[i, 1] - c1, pts[i, 2] - c2
            xx += d0 * d0
            xy += d0 * d1
            xz += d0 * d2
            yy += d1 * d1
            yz += d1 * d2
            zz += d2 * d2
        n0, n1, n2 = _least_eigenvector(xx, xy, xz, yy, yz, zz)
        h, r2 = 0.0, 0.0
        for i in range(a, b):
            d0, d1, d2 = pts[i, 0] - c0, pts[i, 1] - c1, pts[i, 2] - c2
            h = max(h, abs(d0 * n0 + d1 * n1 + d2 * n2))
            r2 = max(r2, d0 * d0 + d1 * d1 + d2 * d2)
        fnode[node, _DC], fnode[node, _DC + 1], fnode[node, _DC + 2] = c0, c1, c2
        fnode[node, _DN], fnode[node, _DN + 1], fnode[node, _DN + 2] = n0, n1, n2
        fnode[node, _DH] = h
        fnode[node, _DR] = np.sqrt(r2)


@nb.njit(cache=True)
def _least_eigenvector(xx: float, xy: float, xz: float, yy: float, yz: float,
                       zz: float) -> tuple:
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix
    (trigonometric eigenvalues, then the longest cross product of two rows of
    A - λI); falls back to the axis of least variance when degenerate."""
    p1 = xy * xy + xz * xz + yz * yz
    q = (xx + yy + zz) / 3.0
    p2 = (xx - q) ** 2 + (yy - q) ** 2 + (zz - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    lam = q
    if p > 0.0:
        b00, b11, b22 = (xx - q) / p, (yy - q) / p, (zz - q) / p
        b01, b02, b12 = xy / p, xz / p, yz / p
        det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
               + b02 * (b01 * b12 - b11 * b02))
        half = min(1.0, max(-1.0, det / 2.0))
        phi = np.arccos(half) / 3.0
        lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    r0 = (xx - lam, xy, xz)
    r1 = (xy, yy - lam, yz)
    r2 = (xz, yz, zz - lam)
    best0 = best1 = best2 = 0.0
    best = -1.0
    for u, v in ((r0, r1), (r0, r2), (r1, r2)):
        e0 = u[1] * v[2] - u[2] * v[1]
        e1 = u[2] * v[0] - u[0] * v[2]
        e2 = u[0] * v[1] - u[1] * v[0]
        s = e0 * e0 + e1 * e1 + e2 * e2
        if s > best:
            best, best0, best1, best2 = s, e0, e1, e2
    if best <= 1e-300:
        if xx <= yy and xx <= zz:
            return 1.0, 0.0, 0.0
        if yy <= zz:
            return 0.0, 1.0, 0.0
        return 0.0, 0.0, 1.0
    s = np.sqrt(best)
    return best0 / s, best1 / s, best2 / s


@nb.njit(cache=True, inline="always")
def box_dist2(q0: float, q1: float, q2: float, fnode: np.ndarray, node: int) -> float:
    """Squared distance from (q0, q1, q2) to the node's box (0 inside)."""
    s = 0.0
    v = fnode[node, 0] - q0
    if v > 0.0:
        s += v * v
    v = q0 - fnode[node, 3]
    if v > 0.0:
        s += v * v
    v = fnode[node, 1] - q1
    if v > 0.0:
        s += v * v
    v = q1 - fnode[node, 4]
    if v > 0.0:
        s += v * v
    v = fnode[node, 2] - q2
    if v > 0.0:
        s += v * v
    v = q2 - fnode[node, 5]
    if v > 0.0:
        s += v * v
    return s


@nb.njit(cache=True, inline="always")
def disk_dist2(q0: float, q1: float, q2: float, fnode: np.ndarray, node: int) -> float:
    """Lower bound of the squared distance from q to the node's points (0 if no disk)."""
    h = fnode[node, _DH]
    if h == np.inf:
        return 0.0
    d0 = q0 - fnode[node, _DC]
    d1 = q1 - fnode[node, _DC + 1]
    d2 = q2 - fnode[node, _DC + 2]
    a = d0 * fnode[node, _DN] + d1 * fnode[node, _DN + 1] + d2 * fnode[node, _DN + 2]
    lat2 = d0 * d0 + d1 * d1 + d2 * d2 - a * a
    hn = max(0.0, abs(a) - h)
    lat = max(0.0, np.sqrt(max(lat2, 0.0)) - fnode[node, _DR])
    return hn * hn + lat * lat


@nb.njit(cache=True)
def nearest_within(tree: tuple, q: np.ndarray, radius2: float, skip_a: int, skip_b: int,
                   origin: np.ndarray, coincident2: float) -> tuple:
    """Index and squared distance of the point nearest ``q`` with d² < ``radius2``.

    Points ``skip_a``/``skip_b`` and points within sqrt(``coincident2``) of
    ``origin`` are ignored. Returns ``(-1, radius2)`` if there is none.
    """
    pts, perm, inode, fnode = tree
    q0, q1, q2 = q[0], q[1], q[2]
    best, best_d2 = -1, radius2
    stack = np.empty(_STACK, np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if box_dist2(q0, q1, q2, fnode, node) >= best_d2:
            continue
        if inode[node, 2] < 0:
            if disk_dist2(q0, q1, q2, fnode, node) >= best_d2:
                continue
            for i in range(inode[node, 0], inode[node, 1]):
                j = perm[i]
                if j == skip_a or j == skip_b:
                    continue
                d2 = (pts[i, 0] - q0) ** 2 + (pts[i, 1] - q1) ** 2 + (pts[i, 2] - q2) ** 2
                o2 = 0.0
                for d in range(3):
                    o2 += (pts[i, d] - origin[d]) ** 2
                if d2 < best_d2 and o2 > coincident2:
                    best, best_d2 = j, d2
            continue
        a, b = inode[node, 2], inode[node, 3]
        if box_dist2(q0, q1, q2, fnode, a) < box_dist2(q0, q1, q2, fnode, b):
            stack[top] = b  # the farther child first, so the nearer is searched first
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
    pts, perm, inode, fnode = tree
    q0, q1, q2 = q[0], q[1], q[2]
    stack = np.empty(_STACK, np.int64)
    stack[0] = 0
    top, count = 1, 0
    while top > 0:
        top -= 1
        node = stack[top]
        if box_dist2(q0, q1, q2, fnode, node) > radius2:
            continue
        if inode[node, 2] < 0:
            if disk_dist2(q0, q1, q2, fnode, node) > radius2:
                continue
            for i in range(inode[node, 0], inode[node, 1]):
                d2 = (pts[i, 0] - q0) ** 2 + (pts[i, 1] - q1) ** 2 + (pts[i, 2] - q2) ** 2
                if d2 <= radius2:
                    if count < len(out):
                        out[count] = perm[i]
                    count += 1
            continue
        stack[top] = inode[node, 2]
        stack[top + 1] = inode[node, 3]
        top += 2
    return count
