"""Medial axis by the shrinking-ball algorithm (Ma, Bae & Choi 2012), compiled with numba.

For every oriented sample point ``p`` (outward unit normal ``n``) a ball that
touches ``p`` with its centre on the inward normal, ``c = p - r n``, starts
large and shrinks: while another sample ``q`` lies inside it, the radius
becomes that of the ball through ``p`` and ``q`` tangent at ``p``,
``r = |p - q|^2 / (2 (q - p) · (-n))``. When the ball is empty it is the
(sampled) maximal inscribed ball; ``q`` is its second feature point.

Denoising follows masbcpp (Peters' implementation of the paper): once a ball
would shrink to a separation angle ∠(p - c, q - c) below ``denoise_preserve_deg``
while its radius still exceeds |p - q|, the previous ball is kept. This stops
tiny bumps of a faceted surface from pulling the ball into the surface.

Speed (DESIGN §5; profile in ``docs/benchmarks.md``): the queries walk the
compiled kd-tree of :mod:`pipeline.medial.kdtree` and are processed *in the
tree's order* (a spatially sorted order: consecutive balls visit the same
nodes, so they stay in cache — 3x at 1M torus samples over input order), in
chunks dealt round-robin to the threads (both cores get near and far parts).
Warm start, in levels: every ``warm_stride``-th point in tree order is solved
first (itself warm-started from every ``warm_stride``²-th …, down to at most
``MAT_COLD_MAX_POINTS`` cold ones); every other point starts from
``MAT_WARM_START_FACTOR`` × the larger radius of the two solved points that
bracket it in tree order (its spatial neighbours — no nearest-seed search). A
start whose first ball is already empty is redone from ``MAT_REGROW_FACTOR``
times that radius (up to the cold radius), so the warm start never changes the
answer: balls tangent at p are nested, and a non-empty start ball contains the
maximal one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from pipeline.errors import InvalidInput
from pipeline.medial.kdtree import box_dist2, build_tree, disk_dist2
from pipeline.tolerances import (
    MAT_COINCIDENT_FRACTION,
    MAT_COLD_MAX_POINTS,
    MAT_CONVERGENCE_FRACTION,
    MAT_DENOISE_PRESERVE_DEG,
    MAT_REGROW_FACTOR,
    MAT_WARM_START_FACTOR,
    MAT_WARM_STRIDE,
)

__all__ = ["BallResult", "shrinking_ball", "check_oriented_points"]


@dataclass(frozen=True)
class BallResult:
    """Raw per-sample medial balls (one per input point; invalid ones flagged).

    centers : (n, 3) float64, mm.
    radii : (n,) float64, mm.
    feature_index : (n,) int64, index of the second feature point (the first is
        the point itself); -1 where no ball was found (``valid`` is False).
    n_cold_restarts : start balls that were already empty and were regrown (by
        ``MAT_REGROW_FACTOR``, up to the cold radius) and searched again.
    """

    centers: np.ndarray
    radii: np.ndarray
    feature_index: np.ndarray
    n_cold_restarts: int

    @property
    def valid(self) -> np.ndarray:
        return self.feature_index >= 0


def check_oriented_points(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validated float64 copies of ``points`` (n,3) and unit ``normals`` (n,3)."""
    pts = np.array(points, dtype=np.float64, copy=True)
    nrm = np.array(normals, dtype=np.float64, copy=True)
    if pts.ndim != 2 or pts.shape[1] != 3 or nrm.shape != pts.shape:
        raise InvalidInput(f"points and normals must both be (n, 3); got {pts.shape}, {nrm.shape}")
    if len(pts) < 4:
        raise InvalidInput(f"the medial axis needs at least 4 sample points, got {len(pts)}")
    if not (np.isfinite(pts).all() and np.isfinite(nrm).all()):
        raise InvalidInput("sample points or normals contain NaN or infinite values")
    length = np.linalg.norm(nrm, axis=1)
    if (length < 1e-12).any():
        raise InvalidInput("some sample normals have zero length")
    extent = pts.max(axis=0) - pts.min(axis=0)
    if np.sort(extent)[1] <= 0.0:
        raise InvalidInput("the sample points are degenerate (collinear or coincident)")
    return pts, nrm / length[:, None]


def shrinking_ball(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    denoise_preserve_deg: float = MAT_DENOISE_PRESERVE_DEG,
    warm_stride: int = MAT_WARM_STRIDE,
    initial_radius_mm: float | None = None,
    tree: tuple | None = None,
) -> BallResult:
    """Inner medial balls of an oriented point sample.

    Parameters
    ----------
    points : (n, 3) float, mm — samples of a closed surface (e.g. prepared vertices).
    normals : (n, 3) float — outward normals (normalised here).
    denoise_preserve_deg : masbcpp's "denoise preserve" angle; 0 disables it.
    warm_stride : every ``warm_stride``-th point in kd-tree order is solved first
        (recursively, down to ``MAT_COLD_MAX_POINTS`` cold ones); 1 disables the warm start.
    initial_radius_mm : the cold start radius; default the bbox diagonal.
    tree : :func:`.kdtree.build_tree` of ``points`` if the caller has it (built here if not).

    Raises
    ------
    InvalidInput
        Fewer than 4 points, non-finite values, zero normals, degenerate extent.
    """
    pts, nrm = check_oriented_points(points, normals)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    r_cold = float(initial_radius_mm or diag)
    if tree is None:
        tree = build_tree(pts)
    perm = tree[1]
    inward = np.ascontiguousarray(-nrm[perm])  # in tree order, like the tree's points
    sin_half = float(np.sin(np.radians(denoise_preserve_deg) / 2.0))
    coincident2 = (MAT_COINCIDENT_FRACTION * diag) ** 2
    r_tree, q_tree, restarts = _solve_levels(tree, inward, r_cold, sin_half, coincident2,
                                             max(1, int(warm_stride)))
    radii = np.empty(len(pts))
    radii[perm] = r_tree
    feature = np.full(len(pts), -1, np.int64)
    feature[perm] = np.where(q_tree >= 0, perm[np.maximum(q_tree, 0)], -1)
    centers = pts - nrm * radii[:, None]
    return BallResult(centers=centers, radii=radii, feature_index=feature,
                      n_cold_restarts=restarts)


def _solve_levels(tree: tuple, inward: np.ndarray, r_cold: float, sin_half: float,
                  coincident2: float, stride: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Radii and feature points (tree positions) of every tree position, coarse to fine."""
    n = len(inward)
    step = 1
    while stride > 1 and -(-n // step) > MAT_COLD_MAX_POINTS:
        step *= stride
    radii = np.full(n, np.nan)
    feature = np.full(n, -1, np.int64)
    shell = 1.0 - MAT_CONVERGENCE_FRACTION
    coarse = np.arange(0, n, step)
    r, q, restarts = _shrink_kernel(tree, coarse, inward, np.full(len(coarse), r_cold), r_cold,
                                    sin_half, coincident2, shell, MAT_REGROW_FACTOR,
                                    nb.get_num_threads())
    radii[coarse], feature[coarse] = r, q
    while step > 1:
        finer = step // stride
        pos = np.arange(0, n, finer)
        pos = pos[pos % step != 0]
        below = (pos // step) * step
        above = np.minimum(below + step, coarse[-1])
        r_seed = np.fmax(np.where(feature[below] >= 0, radii[below], np.nan),
                         np.where(feature[above] >= 0, radii[above], np.nan))
        start = np.where(np.isnan(r_seed), r_cold,
                         np.minimum(r_cold, MAT_WARM_START_FACTOR * r_seed))
        r, q, more = _shrink_kernel(tree, pos, inward, start, r_cold, sin_half, coincident2,
                                    shell, MAT_REGROW_FACTOR, nb.get_num_threads())
        radii[pos], feature[pos] = r, q
        restarts += more
        step = finer
        coarse = np.arange(0, n, step)
    return radii, feature, int(restarts)


#: Queries per chunk of the parallel loop (chunks go round-robin to the threads).
_CHUNK = 256


@nb.njit(parallel=True, cache=True)
def _shrink_kernel(tree: tuple, pos: np.ndarray, inward: np.ndarray, r_start: np.ndarray,
                   r_cold: float, sin_half_preserve: float, coincident2: float, shell: float,
                   regrow: float, n_threads: int) -> tuple:
    """Balls of tree positions ``pos`` (ascending); returns (radii, feature tree
    position or -1, number of regrown starts). Tolerances are arguments, not
    globals: numba's cache would freeze a global's value (and ``nb.get_num_threads``
    inside the kernel would make it uncacheable)."""
    pts = tree[0]
    m = len(pos)
    out_r = np.empty(m)
    out_q = np.full(m, -1, np.int64)
    n_chunks = (m + _CHUNK - 1) // _CHUNK
    regrown = np.zeros(n_threads, np.int64)
    for w in nb.prange(n_threads):
        stack_node = np.empty(128, np.int64)
        stack_key = np.empty(128)
        for chunk in range(w, n_chunks, n_threads):
            for k in range(chunk * _CHUNK, min(m, (chunk + 1) * _CHUNK)):
                s = pos[k]
                r0 = r_start[k]
                r, q = _nested_ball(tree, s, pts[s, 0], pts[s, 1], pts[s, 2], inward[s, 0],
                                    inward[s, 1], inward[s, 2], r0, sin_half_preserve,
                                    coincident2, shell, stack_node, stack_key)
                while q < 0 and r0 < r_cold:  # the start ball was empty: grow it
                    r0 = min(r_cold, r0 * regrow)
                    regrown[w] += 1
                    r, q = _nested_ball(tree, s, pts[s, 0], pts[s, 1], pts[s, 2],
                                        inward[s, 0], inward[s, 1], inward[s, 2], r0,
                                        sin_half_preserve, coincident2, shell, stack_node,
                                        stack_key)
                out_r[k] = r
                out_q[k] = q
    return out_r, out_q, regrown.sum()


@nb.njit(cache=True)
def _nested_ball(tree: tuple, s: int, p0: float, p1: float, p2: float, n0: float, n1: float,
                 n2: float, r0: float, sin_half_preserve: float, coincident2: float,
                 shell: float, stack_node: np.ndarray, stack_key: np.ndarray) -> tuple:
    """Single-pass nested-ball search for tree position ``s`` (point p, inward normal n).

    Every sample inside the current ball B(p + r n, r) shrinks it to the ball
    through p and that sample; later balls are nested in earlier ones, so a
    tree node that misses the current ball can be pruned for good. One tree
    traversal therefore gives the exact (sampled) maximal ball — the loop of
    Ma et al. without re-starting the nearest-neighbour query per shrink.
    Each stack entry carries its box distance at push time, so a node the
    ball no longer reaches is dropped without reading it (the triangle
    inequality bounds the distance from the moved centre). Samples that would make a
    ball with separation angle below the preserve angle (|p - q| < 2 r
    sin(angle/2)) are ignored (denoising, masbcpp). Returns (r, feature tree
    position or -1).
    """
    pts, perm, inode, fnode = tree
    r = r0
    q_best = -1
    c0, c1, c2 = p0 + n0 * r, p1 + n1 * r, p2 + n2 * r
    limit = (r * shell) ** 2
    slack = 1.0 - shell
    stack_node[0] = 0
    stack_key[0] = -np.inf
    top = 1
    while top > 0:
        top -= 1
        # key = |c_push - box| - r_push; the centre moved by r_push - r since, so
        # |c - box| >= key + r: the node misses B(c, shell r) if key >= -slack r.
        if stack_key[top] >= -slack * r:
            continue
        node = stack_node[top]
        if disk_dist2(c0, c1, c2, fnode, node) >= limit:
            continue
        a = inode[node, 2]
        if a >= 0:
            b = inode[node, 3]
            da = box_dist2(c0, c1, c2, fnode, a)
            db = box_dist2(c0, c1, c2, fnode, b)
            ka = np.sqrt(da) - r if da > 0.0 else -np.inf
            kb = np.sqrt(db) - r if db > 0.0 else -np.inf
            if da < db:  # nearer child on top
                stack_node[top], stack_key[top] = b, kb
                stack_node[top + 1], stack_key[top + 1] = a, ka
            else:
                stack_node[top], stack_key[top] = a, ka
                stack_node[top + 1], stack_key[top + 1] = b, kb
            top += 2
            continue
        for t in range(inode[node, 0], inode[node, 1]):
            if t == s:
                continue
            e0, e1, e2 = pts[t, 0] - c0, pts[t, 1] - c1, pts[t, 2] - c2
            if e0 * e0 + e1 * e1 + e2 * e2 >= limit:
                continue
            g0, g1, g2 = pts[t, 0] - p0, pts[t, 1] - p1, pts[t, 2] - p2
            gg = g0 * g0 + g1 * g1 + g2 * g2
            den = 2.0 * (g0 * n0 + g1 * n1 + g2 * n2)
            if gg <= coincident2 or den <= 0.0:
                continue
            r_new = gg / den
            if r_new >= r or gg < (2.0 * r_new * sin_half_preserve) ** 2:
                continue
            r = r_new
            q_best = t
            c0, c1, c2 = p0 + n0 * r, p1 + n1 * r, p2 + n2 * r
            limit = (r * shell) ** 2
    return r, q_best
