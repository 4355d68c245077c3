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

Speed (DESIGN §5): the nearest-neighbour queries use the compiled kd-tree of
:mod:`pipeline.medial.kdtree`, points are processed in parallel (``prange``),
and a first pass over every ``warm_stride``-th point gives each remaining
point a warm-start radius (``WARM_START_FACTOR`` × the radius of its nearest
first-pass point); a warm start whose first ball is already empty is redone
from the cold radius, so the warm start never changes the answer's nature.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..errors import InvalidInput
from ..tolerances import (
    MAT_COINCIDENT_FRACTION,
    MAT_COLD_MAX_POINTS,
    MAT_CONVERGENCE_FRACTION,
    MAT_DENOISE_PRESERVE_DEG,
    MAT_WARM_START_FACTOR,
    MAT_WARM_STRIDE,
)
from .kdtree import _box_dist2, _disk_dist2, build_tree, nearest_within

__all__ = ["BallResult", "shrinking_ball", "check_oriented_points"]


@dataclass(frozen=True)
class BallResult:
    """Raw per-sample medial balls (one per input point; invalid ones flagged).

    centers : (n, 3) float64, mm.
    radii : (n,) float64, mm.
    feature_index : (n,) int64, index of the second feature point (the first is
        the point itself); -1 where no ball was found (``valid`` is False).
    n_cold_restarts : warm starts that had to be redone from the cold radius.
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
) -> BallResult:
    """Inner medial balls of an oriented point sample.

    Parameters
    ----------
    points : (n, 3) float, mm — samples of a closed surface (e.g. prepared vertices).
    normals : (n, 3) float — outward normals (normalised here).
    denoise_preserve_deg : masbcpp's "denoise preserve" angle; 0 disables it.
    warm_stride : every ``warm_stride``-th point is solved first from the cold
        radius; 1 disables the warm start.
    initial_radius_mm : the cold start radius; default the bbox diagonal.

    Raises
    ------
    InvalidInput
        Fewer than 4 points, non-finite values, zero normals, degenerate extent.
    """
    pts, nrm = check_oriented_points(points, normals)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    r_cold = float(initial_radius_mm or diag)
    inward = -nrm
    tree = build_tree(pts)
    sin_half = float(np.sin(np.radians(denoise_preserve_deg) / 2.0))
    coincident2 = (MAT_COINCIDENT_FRACTION * diag) ** 2
    solve = _Solver(tree, pts, inward, r_cold, sin_half, coincident2)
    radii, feature, restarts = solve(np.arange(len(pts)), max(1, int(warm_stride)))
    centers = pts + inward * radii[:, None]
    return BallResult(centers=centers, radii=radii, feature_index=feature,
                      n_cold_restarts=restarts)


class _Solver:
    """Multi-level warm start: every ``stride``-th point is solved first (recursively,
    itself warm-started from a sparser level, down to ``MAT_COLD_MAX_POINTS`` cold
    ones); the others start from ``MAT_WARM_START_FACTOR`` × their nearest solved
    point's radius. A cold start from the bbox diagonal visits much of the tree,
    so keeping the cold level small keeps the whole search near-linear."""

    def __init__(self, tree: tuple, pts: np.ndarray, inward: np.ndarray, r_cold: float,
                 sin_half: float, coincident2: float) -> None:
        self.tree, self.pts, self.inward, self.r_cold = tree, pts, inward, r_cold
        self.sin_half, self.coincident2 = sin_half, coincident2

    def cold(self, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, q, _ = _shrink(self.tree, self.pts, which, self.inward,
                          np.full(len(which), self.r_cold), self.r_cold, self.sin_half,
                          self.coincident2)
        return r, q

    def __call__(self, which: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray, int]:
        if stride <= 1 or len(which) <= MAT_COLD_MAX_POINTS:
            r, q = self.cold(which)
            return r, q, 0
        is_seed = np.zeros(len(which), dtype=bool)
        is_seed[::stride] = True
        r_seed, q_seed, restarts = self(which[is_seed], stride)
        ok = q_seed >= 0
        if not ok.any():  # nothing to warm-start from
            r, q = self.cold(which)
            return r, q, restarts
        rest = which[~is_seed]
        seed_tree = build_tree(self.pts[which[is_seed][ok]])
        seed_r = r_seed[ok][_nearest_seed(seed_tree, self.pts[rest])]
        start = np.minimum(self.r_cold, MAT_WARM_START_FACTOR * seed_r)
        r_rest, q_rest, empty = _shrink(self.tree, self.pts, rest, self.inward, start,
                                        self.r_cold, self.sin_half, self.coincident2)
        if empty.any():
            r_rest[empty], q_rest[empty] = self.cold(rest[empty])
        radii = np.empty(len(which))
        feature = np.empty(len(which), dtype=np.int64)
        radii[is_seed], feature[is_seed] = r_seed, q_seed
        radii[~is_seed], feature[~is_seed] = r_rest, q_rest
        return radii, feature, restarts + int(empty.sum())


def _shrink(tree: tuple, points: np.ndarray, which: np.ndarray, inward: np.ndarray,
            r_start: np.ndarray,
            r_cold: float, sin_half_preserve: float, coincident2: float) -> tuple:
    """Shrink the balls of points ``which``; returns (radii, feature index, none-found)."""
    return _shrink_kernel(tree, points, which, inward, r_start, r_cold, sin_half_preserve,
                          coincident2, 1.0 - MAT_CONVERGENCE_FRACTION)


@nb.njit(parallel=True, cache=True)
def _shrink_kernel(tree: tuple, points: np.ndarray, which: np.ndarray, inward: np.ndarray,
                   r_start: np.ndarray, r_cold: float, sin_half_preserve: float,
                   coincident2: float, shell: float) -> tuple:
    # Tolerances are arguments, not globals: numba's cache would freeze a global's value.
    m = len(which)
    out_r = np.empty(m)
    out_q = np.full(m, -1, np.int64)
    out_empty = np.zeros(m, np.bool_)
    for k in nb.prange(m):
        i = which[k]
        r, q = _nested_ball(tree, i, points[i], inward[i], r_start[k], sin_half_preserve,
                            coincident2, shell)
        out_r[k] = r
        out_q[k] = q
        out_empty[k] = q < 0 and r_start[k] < r_cold
    return out_r, out_q, out_empty


@nb.njit(cache=True)
def _nested_ball(tree: tuple, i: int, p: np.ndarray, nv: np.ndarray, r0: float,
                 sin_half_preserve: float, coincident2: float, shell: float) -> tuple:
    """Single-pass nested-ball search for point ``i`` with inward normal ``nv``.

    Every sample inside the current ball B(p + r nv, r) shrinks it to the ball
    through p and that sample; later balls are nested in earlier ones, so a
    tree node that misses the current ball can be pruned for good. One tree
    traversal therefore gives the exact (sampled) maximal ball — the loop of
    Ma et al. without re-starting the nearest-neighbour query per shrink.
    Samples that would make a ball with separation angle below the preserve
    angle (|p - q| < 2 r sin(angle/2)) are ignored (denoising, masbcpp).
    """
    pts, perm, lo, hi, left, right, bmin, bmax, dc, dn, dh, dr = tree
    r = r0
    q_best = -1
    c = np.empty(3)
    for d in range(3):
        c[d] = p[d] + nv[d] * r
    stack = np.empty(128, np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        limit = (r * shell) ** 2
        if _box_dist2(c, bmin, bmax, node) >= limit:
            continue
        if _disk_dist2(c, dc, dn, dh, dr, node) >= limit:
            continue
        if left[node] >= 0:
            a, b = left[node], right[node]
            if _box_dist2(c, bmin, bmax, a) < _box_dist2(c, bmin, bmax, b):
                stack[top] = b
                stack[top + 1] = a
            else:
                stack[top] = a
                stack[top + 1] = b
            top += 2
            continue
        for s in range(lo[node], hi[node]):
            if perm[s] == i:
                continue
            e0, e1, e2 = pts[s, 0] - c[0], pts[s, 1] - c[1], pts[s, 2] - c[2]
            if e0 * e0 + e1 * e1 + e2 * e2 >= (r * shell) ** 2:
                continue
            g0, g1, g2 = pts[s, 0] - p[0], pts[s, 1] - p[1], pts[s, 2] - p[2]
            gg = g0 * g0 + g1 * g1 + g2 * g2
            den = 2.0 * (g0 * nv[0] + g1 * nv[1] + g2 * nv[2])
            if gg <= coincident2 or den <= 0.0:
                continue
            r_new = gg / den
            if r_new >= r or gg < (2.0 * r_new * sin_half_preserve) ** 2:
                continue
            r = r_new
            q_best = perm[s]
            for d in range(3):
                c[d] = p[d] + nv[d] * r
    return r, q_best


@nb.njit(parallel=True, cache=True)
def _nearest_seed(seed_tree: tuple, queries: np.ndarray) -> np.ndarray:
    out = np.empty(len(queries), np.int64)
    origin = np.zeros(3)
    for k in nb.prange(len(queries)):
        j, _ = nearest_within(seed_tree, queries[k], np.inf, -1, -1, origin, -1.0)
        out[k] = j
    return out
