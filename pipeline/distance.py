"""Exact point-to-triangle-mesh distances and the two-sided surface distance.

Points are sampled area-uniformly on each surface (explicit ``rng``); for each
sample the distance to the other surface is the exact Euclidean distance to
its nearest triangle (closest point on a triangle after Ericson, *Real-Time
Collision Detection*, 2005, §5.1.5). Candidate triangles come from a k-d tree
of triangle centroids: after subdividing large triangles (this does not change
the surface) every triangle lies within ``r_max`` of its centroid, so all
triangles nearer than a known upper bound ``d`` have centroids within
``d + r_max`` — the search is exact, not approximate.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .mesh import Mesh, triangle_areas
from .tolerances import DISTANCE_MAX_TRIANGLE_RADIUS_FRACTION, DISTANCE_SAMPLES

__all__ = ["nearest_on_mesh", "sample_surface", "point_triangle_distance", "point_mesh_distance",
           "two_sided_distance"]


def sample_surface(mesh: Mesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points, uniformly distributed by area over the mesh surface."""
    tris = mesh.triangles
    areas = triangle_areas(tris)
    idx = rng.choice(len(tris), size=n, p=areas / areas.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    a, b, c = (tris[idx, i] for i in range(3))
    return (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c


def point_triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray,
                            c: np.ndarray) -> np.ndarray:
    """Row-wise exact distance from points p (k, 3) to triangles (a, b, c), each (k, 3)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        closest = a + v[:, None] * ab + w[:, None] * ac  # interior
        # Edge regions (projections clamped), then vertex regions override.
        t_ab = np.clip(d1 / np.where(d1 - d3 != 0, d1 - d3, 1), 0, 1)
        t_ac = np.clip(d2 / np.where(d2 - d6 != 0, d2 - d6, 1), 0, 1)
        t_bc = np.clip((d4 - d3) / np.where((d4 - d3) + (d5 - d6) != 0,
                                            (d4 - d3) + (d5 - d6), 1), 0, 1)
    on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    on_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    closest = np.where(on_ab[:, None], a + t_ab[:, None] * ab, closest)
    closest = np.where(on_ac[:, None], a + t_ac[:, None] * ac, closest)
    closest = np.where(on_bc[:, None], b + t_bc[:, None] * (c - b), closest)
    closest = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, closest)
    closest = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, closest)
    closest = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, closest)
    return np.linalg.norm(p - closest, axis=1)


def point_mesh_distance(points: np.ndarray, mesh: Mesh, *, k: int = 8,
                        chunk: int = 4096) -> np.ndarray:
    """(n,) exact distances (mm) from points (n, 3) to the surface of ``mesh``."""
    return nearest_on_mesh(points, mesh, k=k, chunk=chunk)[0]


def nearest_on_mesh(points: np.ndarray, mesh: Mesh, *, k: int = 8,
                    chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """(n,) exact distances (mm) from points (n, 3) to the surface of ``mesh`` and (n, 3)
    the unit normal of the triangle each point is nearest (winding as in ``mesh``)."""
    target = DISTANCE_MAX_TRIANGLE_RADIUS_FRACTION * max(mesh.bbox_diagonal_mm, 1e-12)
    tris = _subdivide(mesh.triangles, target)
    centroids = tris.mean(axis=1)
    r_max = float(np.linalg.norm(tris - centroids[:, None], axis=2).max())
    tree = cKDTree(centroids)
    k = min(k, len(tris))
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dist = np.empty(len(points))
    nearest = np.empty(len(points), dtype=np.int64)
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk]
        rows = np.arange(len(p))
        _, near = tree.query(p, k=k)
        near = near.reshape(len(p), k)
        rep = np.repeat(p, k, axis=0)
        t = tris[near.ravel()]
        first = point_triangle_distance(rep, t[:, 0], t[:, 1], t[:, 2]).reshape(-1, k)
        pick = first.argmin(axis=1)
        upper, upper_tri = first[rows, pick], near[rows, pick]
        lists = tree.query_ball_point(p, upper + r_max + 1e-12)
        counts = np.fromiter((len(c) for c in lists), dtype=np.int64, count=len(p))
        cand = np.fromiter((i for c in lists for i in c), dtype=np.int64, count=counts.sum())
        owner = np.repeat(rows, counts)
        t = tris[cand]
        d = point_triangle_distance(p[owner], t[:, 0], t[:, 1], t[:, 2])
        order = np.lexsort((d, owner))  # per point, its nearest candidate first
        head = order[np.r_[True, owner[order][1:] != owner[order][:-1]]] if len(order) else order
        best, best_tri = upper.copy(), upper_tri.copy()
        better = d[head] < best[owner[head]]
        best[owner[head][better]] = d[head][better]
        best_tri[owner[head][better]] = cand[head][better]
        dist[start:start + chunk] = best
        nearest[start:start + chunk] = best_tri
    t = tris[nearest]
    normals = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1), 1e-300)[:, None]
    return dist, normals


def two_sided_distance(reference: Mesh, candidate: Mesh, *, n_samples: int = DISTANCE_SAMPLES,
                       rng: np.random.Generator | None = None) -> dict[str, float]:
    """Symmetric surface distance statistics in mm and in % of the reference bbox diagonal.

    ``n_samples`` points are taken on each surface; the statistics pool both
    directions (reference→candidate and candidate→reference).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    d_ab = point_mesh_distance(sample_surface(reference, n_samples, rng), candidate)
    d_ba = point_mesh_distance(sample_surface(candidate, n_samples, rng), reference)
    d = np.concatenate([d_ab, d_ba])
    diag = reference.bbox_diagonal_mm
    p95 = float(np.percentile(d, 95))
    return {
        "mean_mm": float(d.mean()),
        "p95_mm": p95,
        "max_mm": float(d.max()),
        "p95_pct_diag": 100.0 * p95 / diag if diag > 0 else 0.0,
        "input_to_output_p95_mm": float(np.percentile(d_ab, 95)),
        "output_to_input_p95_mm": float(np.percentile(d_ba, 95)),
        "n_samples": int(len(d)),
    }


def _subdivide(tris: np.ndarray, max_radius: float, max_rounds: int = 12) -> np.ndarray:
    """Split triangles 1→4 at edge midpoints until each fits within ``max_radius``."""
    for _ in range(max_rounds):
        radius = np.linalg.norm(tris - tris.mean(axis=1)[:, None], axis=2).max(axis=1)
        big = radius > max_radius
        if not big.any():
            break
        t = tris[big]
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        split = np.concatenate([np.stack(x, axis=1) for x in
                                ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
        tris = np.concatenate([tris[~big], split])
    return tris


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)
