"""Closest points on a triangle surface (moving Catmull-Clark limit points back onto it).

Candidates are the triangles whose centroids are among the ``k`` nearest to the
point (the covered surface is an isotropic remesh, so its triangles are small
and even); the closest point on each candidate is exact (Ericson, *Real-Time
Collision Detection*, 2005, §5.1.5, via barycentric clamping).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from pipeline.core.mesh import Mesh

__all__ = ["SurfaceProjector", "carry_points"]


class SurfaceProjector:
    """Closest points on the triangles (m, 3, 3) mm given at construction."""

    def __init__(self, triangles: np.ndarray, *, k: int = 10) -> None:
        self.triangles = np.asarray(triangles, dtype=np.float64)
        self.tree = cKDTree(self.triangles.mean(axis=1))
        self.k = min(k, len(self.triangles))

    def closest(self, points: np.ndarray, chunk: int = 8192) -> np.ndarray:
        """(n, 3) closest surface points of points (n, 3)."""
        return self.locate(points, chunk)[0]

    def locate(self, points: np.ndarray, chunk: int = 8192) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points (n, 3) of points (n, 3) and the triangle each lies on (n,)."""
        points = np.asarray(points, dtype=np.float64)
        out = np.empty_like(points)
        on = np.empty(len(points), dtype=np.int64)
        for start in range(0, len(points), chunk):
            p = points[start:start + chunk]
            _, near = self.tree.query(p, k=self.k)
            near = np.asarray(near).reshape(len(p), self.k)
            t = self.triangles[near.ravel()]
            rep = np.repeat(p, self.k, axis=0)
            c = _closest_on_triangles(rep, t[:, 0], t[:, 1], t[:, 2])
            d = np.einsum("ij,ij->i", rep - c, rep - c).reshape(len(p), self.k)
            best = d.argmin(axis=1)
            rows = np.arange(len(p))
            out[start:start + chunk] = c.reshape(len(p), self.k, 3)[rows, best]
            on[start:start + chunk] = near[rows, best]
        return out, on


def carry_points(points: np.ndarray, source: Mesh, target: Mesh) -> np.ndarray:
    """Points near ``source`` moved with it onto ``target``, a deformed copy (same faces).

    Each point keeps its offset from its closest point on ``source``; that closest
    point is re-expressed in barycentric coordinates of its triangle and evaluated on
    the same triangle of ``target``.
    """
    if source.faces.shape != target.faces.shape or not np.array_equal(source.faces,
                                                                      target.faces):
        raise ValueError("carry_points needs two meshes with the same faces")
    points = np.asarray(points, dtype=np.float64)
    triangles = source.triangles
    foot, on = SurfaceProjector(triangles).locate(points)
    a, b, c = (triangles[on, i] for i in range(3))
    weights = _barycentric(foot, a, b, c)
    moved = np.einsum("ij,ijk->ik", weights, target.triangles[on])
    return moved + (points - foot)


def _barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(n, 3) barycentric coordinates of points p in triangles abc (degenerate: a vertex)."""
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    ok = np.abs(den) > 1e-300
    safe = np.where(ok, den, 1.0)
    v = np.where(ok, (d11 * d20 - d01 * d21) / safe, 0.0)
    w = np.where(ok, (d00 * d21 - d01 * d20) / safe, 0.0)
    return np.stack([1.0 - v - w, v, w], axis=1)


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray,
                          c: np.ndarray) -> np.ndarray:
    ab, ac = b - a, c - a
    normal = np.cross(ab, ac)
    nn = np.einsum("ij,ij->i", normal, normal)
    nn = np.where(nn > 0, nn, 1.0)
    # Project onto the plane, then clamp to the triangle (edge segments if outside).
    q = p - (np.einsum("ij,ij->i", p - a, normal) / nn)[:, None] * normal
    inside = np.ones(len(p), dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, q - u), normal) >= 0
    best = q.copy()
    best_d = np.where(inside, 0.0, np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        ee = np.einsum("ij,ij->i", e, e)
        t = np.clip(np.einsum("ij,ij->i", p - u, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        s = u + t[:, None] * e
        d = np.einsum("ij,ij->i", p - s, p - s) - np.einsum("ij,ij->i", p - q, p - q)
        better = ~inside & (d < best_d)
        best[better] = s[better]
        best_d = np.where(better, d, best_d)
    return best
