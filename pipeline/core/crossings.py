"""Triangles of a mesh that cross each other, grouped by the labels of their faces.

The broad phase is a bounding-volume hierarchy over the triangles' boxes (median split
on the widest axis of the centroids, leaves of ``_LEAF`` triangles) traversed against
itself; the narrow phase is the plane–interval test of Möller (1997, "A fast
triangle-triangle intersection test"): two triangles cross when each straddles the
other's plane and their intervals on the line where the planes meet overlap. Touching
(a vertex on the other plane, a shared vertex or edge) and coplanar contact do not count:
what is looked for are surfaces that pass through each other.

:func:`crossing_pairs` is what the self-intersection gate of
:mod:`pipeline.reconstruct.gates` runs on a B-Rep's tessellation (labels = B-Rep faces);
:func:`crossing_reach` then says, per pair of faces, how far their crossings reach from
the boundary the two share (tessellation noise stays close to it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshkernels import frozen

__all__ = ["Crossings", "crossing_pairs", "crossing_reach"]

#: triangles per BVH leaf
_LEAF = 8


@dataclass(frozen=True)
class Crossings:
    """Crossing triangle pairs of a mesh.

    tri_a, tri_b : (k,) int64 triangle indices, ``tri_a < tri_b``.
    segments : (k, 2, 3) float, mm: the stretch of each pair's crossing line that lies
        in both triangles.
    """

    tri_a: np.ndarray
    tri_b: np.ndarray
    segments: np.ndarray

    def __len__(self) -> int:
        return len(self.tri_a)


def crossing_pairs(mesh: Mesh, labels: np.ndarray | None = None, *,
                   eps_mm: float = 0.0) -> Crossings:
    """Every pair of triangles of ``mesh`` that pass through each other.

    Parameters
    ----------
    mesh : triangle mesh, mm (need not be closed).
    labels : (m,) int, a label per triangle (e.g. its B-Rep face); pairs with the same
        label are not tested. Default: every triangle its own label.
    eps_mm : a vertex within this distance of the other triangle's plane counts as on it.

    Pairs that share a vertex index are not tested (weld the mesh first so that
    neighbours share theirs).
    """
    faces = frozen(mesh.faces, np.int64)
    vertices = frozen(mesh.vertices, np.float64)
    if labels is None:
        labels = np.arange(len(faces))
    labels = frozen(labels, np.int64)
    if labels.shape != (len(faces),):
        raise ValueError(f"{labels.size} labels for {len(faces)} triangles")
    if len(faces) < 2:
        empty = np.empty(0, np.int64)
        return Crossings(empty, empty, np.empty((0, 2, 3)))
    tris = vertices[faces]
    lo, hi = tris.min(axis=1) - eps_mm, tris.max(axis=1) + eps_mm
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    planes = frozen(np.column_stack([normal, np.einsum("ij,ij->i", normal, tris[:, 0])]),
                    np.float64)
    order, box_lo, box_hi, child, span = _build(frozen(lo, np.float64),
                                                frozen(hi, np.float64), _LEAF)
    capacity = 1024
    while True:
        pair = np.empty((capacity, 2), np.int64)
        seg = np.empty((capacity, 2, 3))
        n = _traverse(vertices, faces, planes, labels, order, box_lo, box_hi, child, span,
                      float(eps_mm), pair, seg)
        if n <= capacity:
            break
        capacity = n
    return Crossings(pair[:n, 0].copy(), pair[:n, 1].copy(), seg[:n].copy())


def crossing_reach(mesh: Mesh, labels: np.ndarray,
                   crossings: Crossings) -> dict[tuple[int, int], float]:
    """How far (mm) the crossings of each pair of labels (a < b) reach from the boundary
    the two share: the largest distance of a crossing segment's end to their common
    edges and vertices (inf for labels that share none).

    A B-Rep's neighbouring faces are tessellated independently, so their chords may
    cross a little way off the edge they share: a small reach is tessellation noise, a
    large one faces that pass through each other.
    """
    labels = np.asarray(labels, dtype=np.int64)
    la, lb = labels[crossings.tri_a], labels[crossings.tri_b]
    first, second = np.minimum(la, lb), np.maximum(la, lb)
    out: dict[tuple[int, int], float] = {}
    for a, b in sorted(set(zip(first.tolist(), second.tolist(), strict=True))):
        rows = np.flatnonzero((first == a) & (second == b))
        points = crossings.segments[rows].reshape(-1, 3)
        out[(a, b)] = float(_distance_to_shared(mesh, labels, a, b, points).max())
    return out


def _distance_to_shared(mesh: Mesh, labels: np.ndarray, a: int, b: int,
                        points: np.ndarray) -> np.ndarray:
    """Distance (mm) of each point to the edges and vertices labels ``a`` and ``b``
    share (inf when they share none)."""
    fa, fb = mesh.faces[labels == a], mesh.faces[labels == b]
    shared_vertices = np.intersect1d(fa.ravel(), fb.ravel())
    if not len(shared_vertices):
        return np.full(len(points), np.inf)
    ea = np.sort(np.concatenate([fa[:, [0, 1]], fa[:, [1, 2]], fa[:, [2, 0]]]), axis=1)
    eb = np.sort(np.concatenate([fb[:, [0, 1]], fb[:, [1, 2]], fb[:, [2, 0]]]), axis=1)
    key_a = ea[:, 0] * len(mesh.vertices) + ea[:, 1]
    key_b = eb[:, 0] * len(mesh.vertices) + eb[:, 1]
    shared_keys = np.intersect1d(key_a, key_b)
    ends = np.stack([shared_keys // len(mesh.vertices), shared_keys % len(mesh.vertices)], 1)
    p = mesh.vertices[ends[:, 0]]
    d = mesh.vertices[ends[:, 1]] - p
    out = np.linalg.norm(points[:, None, :] - mesh.vertices[shared_vertices][None], axis=2)
    best = out.min(axis=1)
    if len(ends):
        t = np.einsum("kij,ij->ki", points[:, None, :] - p[None], d) / np.maximum(
            np.einsum("ij,ij->i", d, d), 1e-300)[None]
        foot = p[None] + np.clip(t, 0.0, 1.0)[..., None] * d[None]
        best = np.minimum(best, np.linalg.norm(points[:, None, :] - foot, axis=2).min(axis=1))
    return best


# --- compiled ----------------------------------------------------------------------

@nb.njit(cache=True)
def _build(lo, hi, leaf):  # noqa: ANN001, ANN202
    """BVH over boxes ``lo``/``hi``: (triangle order, node boxes, children (-1: leaf),
    each node's [start, end) in ``order``); node 0 is the root."""
    m = len(lo)
    order = np.arange(m)
    centre = 0.5 * (lo + hi)
    cap = 2 * (m // max(leaf // 2, 1) + 1)
    box_lo = np.empty((cap, 3))
    box_hi = np.empty((cap, 3))
    child = np.full((cap, 2), -1, np.int64)
    span = np.empty((cap, 2), np.int64)
    span[0, 0], span[0, 1] = 0, m
    n_nodes = 1
    stack = np.empty(cap, np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        start, end = span[node, 0], span[node, 1]
        for k in range(3):
            box_lo[node, k] = np.inf
            box_hi[node, k] = -np.inf
        c_lo = np.full(3, np.inf)
        c_hi = np.full(3, -np.inf)
        for i in range(start, end):
            t = order[i]
            for k in range(3):
                box_lo[node, k] = min(box_lo[node, k], lo[t, k])
                box_hi[node, k] = max(box_hi[node, k], hi[t, k])
                c_lo[k] = min(c_lo[k], centre[t, k])
                c_hi[k] = max(c_hi[k], centre[t, k])
        if end - start <= leaf:
            continue
        axis = np.argmax(c_hi - c_lo)
        if c_hi[axis] - c_lo[axis] <= 0.0:
            continue  # identical centres: a leaf however large
        keys = centre[order[start:end], axis]
        order[start:end] = order[start:end][np.argsort(keys)]
        mid = (start + end) // 2
        for j in range(2):
            child[node, j] = n_nodes
            span[n_nodes, 0] = start if j == 0 else mid
            span[n_nodes, 1] = mid if j == 0 else end
            stack[top] = n_nodes
            top += 1
            n_nodes += 1
    return order, box_lo[:n_nodes], box_hi[:n_nodes], child[:n_nodes], span[:n_nodes]


@nb.njit(cache=True)
def _traverse(vertices, faces, planes, labels, order, box_lo, box_hi, child, span, eps,
              pair, seg):  # noqa: ANN001, ANN202
    """Test every overlapping pair of leaves; write crossings to ``pair``/``seg`` up to
    their capacity and return how many there are."""
    n = 0
    cap = len(pair)
    stack = np.empty((4 * len(child) + 16, 2), np.int64)
    stack[0, 0], stack[0, 1] = 0, 0
    top = 1
    out = np.empty((2, 3))
    while top > 0:
        top -= 1
        a, b = stack[top, 0], stack[top, 1]
        if a != b:
            apart = False
            for k in range(3):
                if box_lo[a, k] > box_hi[b, k] or box_lo[b, k] > box_hi[a, k]:
                    apart = True
            if apart:
                continue
        leaf_a, leaf_b = child[a, 0] < 0, child[b, 0] < 0
        if leaf_a and leaf_b:
            for i in range(span[a, 0], span[a, 1]):
                j0 = i + 1 if a == b else span[b, 0]
                for j in range(j0, span[b, 1]):
                    ta, tb = order[i], order[j]
                    if labels[ta] == labels[tb]:
                        continue
                    if _cross(vertices, planes, ta, tb, faces[ta], faces[tb], eps, out):
                        if n < cap:
                            pair[n, 0], pair[n, 1] = min(ta, tb), max(ta, tb)
                            seg[n] = out
                        n += 1
            continue
        if a == b:
            left, right = child[a, 0], child[a, 1]
            stack[top, 0], stack[top, 1] = left, left
            stack[top + 1, 0], stack[top + 1, 1] = right, right
            stack[top + 2, 0], stack[top + 2, 1] = left, right
            top += 3
        elif leaf_b or (not leaf_a and span[a, 1] - span[a, 0] >= span[b, 1] - span[b, 0]):
            stack[top, 0], stack[top, 1] = child[a, 0], b
            stack[top + 1, 0], stack[top + 1, 1] = child[a, 1], b
            top += 2
        else:
            stack[top, 0], stack[top, 1] = a, child[b, 0]
            stack[top + 1, 0], stack[top + 1, 1] = a, child[b, 1]
            top += 2
    return n


@nb.njit(cache=True)
def _cross(vertices, planes, a, b, fa, fb, eps, out):  # noqa: ANN001, ANN202
    """Whether triangles ``a`` and ``b`` (corners ``fa``, ``fb``; ``planes``: unit
    normal and offset per triangle, zero for a degenerate one) pass through each other;
    the common stretch of their crossing line goes to ``out`` (2, 3)."""
    for i in range(3):
        for j in range(3):
            if fa[i] == fb[j]:
                return False
    d_p = np.empty(3)  # a's corners above b's plane, and b's above a's
    d_q = np.empty(3)
    for k in range(3):
        d_p[k] = (vertices[fa[k], 0] * planes[b, 0] + vertices[fa[k], 1] * planes[b, 1]
                  + vertices[fa[k], 2] * planes[b, 2] - planes[b, 3])
        d_q[k] = (vertices[fb[k], 0] * planes[a, 0] + vertices[fb[k], 1] * planes[a, 1]
                  + vertices[fb[k], 2] * planes[a, 2] - planes[a, 3])
    if not _straddles(d_p, eps) or not _straddles(d_q, eps):
        return False
    lx = planes[a, 1] * planes[b, 2] - planes[a, 2] * planes[b, 1]
    ly = planes[a, 2] * planes[b, 0] - planes[a, 0] * planes[b, 2]
    lz = planes[a, 0] * planes[b, 1] - planes[a, 1] * planes[b, 0]
    if lx * lx + ly * ly + lz * lz == 0.0:
        return False
    ends_p = np.empty((2, 3))
    ends_q = np.empty((2, 3))
    _plane_cut(vertices, fa, d_p, eps, ends_p)
    _plane_cut(vertices, fb, d_q, eps, ends_q)
    tp0 = ends_p[0, 0] * lx + ends_p[0, 1] * ly + ends_p[0, 2] * lz
    tp1 = ends_p[1, 0] * lx + ends_p[1, 1] * ly + ends_p[1, 2] * lz
    tq0 = ends_q[0, 0] * lx + ends_q[0, 1] * ly + ends_q[0, 2] * lz
    tq1 = ends_q[1, 0] * lx + ends_q[1, 1] * ly + ends_q[1, 2] * lz
    ip0, ip1 = (0, 1) if tp0 <= tp1 else (1, 0)
    iq0, iq1 = (0, 1) if tq0 <= tq1 else (1, 0)
    lo_p, hi_p = min(tp0, tp1), max(tp0, tp1)
    lo_q, hi_q = min(tq0, tq1), max(tq0, tq1)
    if min(hi_p, hi_q) <= max(lo_p, lo_q):
        return False
    out[0] = ends_p[ip0] if lo_p >= lo_q else ends_q[iq0]
    out[1] = ends_p[ip1] if hi_p <= hi_q else ends_q[iq1]
    return True


@nb.njit(cache=True)
def _straddles(d, eps):  # noqa: ANN001, ANN202
    above = below = False
    for k in range(3):
        above |= d[k] > eps
        below |= d[k] < -eps
    return above and below


@nb.njit(cache=True)
def _plane_cut(vertices, f, d, eps, ends):  # noqa: ANN001, ANN202
    """The two points where triangle ``f`` (corners at signed distances ``d``) meets the
    plane: corners on it and edges through it."""
    k = 0
    for i in range(3):
        if abs(d[i]) <= eps and k < 2:
            ends[k] = vertices[f[i]]
            k += 1
    for i in range(3):
        j = (i + 1) % 3
        if k < 2 and ((d[i] > eps and d[j] < -eps) or (d[i] < -eps and d[j] > eps)):
            w = d[i] / (d[i] - d[j])
            for c in range(3):
                ends[k, c] = vertices[f[i], c] + (vertices[f[j], c] - vertices[f[i], c]) * w
            k += 1
