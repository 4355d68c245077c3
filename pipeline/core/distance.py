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

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from pipeline.core.mesh import Mesh, triangle_areas, triangle_normals
from pipeline.tolerances import DISTANCE_MAX_TRIANGLE_RADIUS_FRACTION, DISTANCE_SAMPLES

__all__ = ["nearest_on_mesh", "sample_surface", "point_triangle_distance",
           "point_triangle_distance_kernel", "point_mesh_distance", "two_sided_distance"]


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
    """Row-wise exact distance (mm) from points p (k, 3) to triangles (a, b, c), each
    (k, 3) or broadcastable to it: :func:`point_triangle_distance_kernel` per row."""
    p, a, b, c = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (p, a, b, c)))
    return _row_distances(np.ascontiguousarray(p.reshape(-1, 3)),
                          np.stack([a, b, c], axis=-2).reshape(-1, 3, 3))


# inline="always": numba inlines the kernel into each compiled caller (resurface's voxel
# loop ran ~10 % faster than with a call). Numba's cache does not see edits here from a
# caller in another file: after changing this kernel, delete that caller's cached
# pipeline/export/fea/__pycache__/resurface.*.nbi/.nbc files.
@nb.njit(cache=True, inline="always")
def point_triangle_distance_kernel(px: float, py: float, pz: float, tri: np.ndarray) -> float:
    """Exact distance from the point (px, py, pz) to the triangle ``tri`` (3, 3), for
    compiled callers (Ericson 2005, §5.1.5: the point's Voronoi region picks a vertex,
    an edge or the interior; regions are tested in that order, each dot product
    computed only when a test needs it).

    A zero-length edge is never picked as the closest edge (its regions overlap the
    others'), so a triangle with two equal corners still gives the distance to the
    segment it is, instead of a division by zero.
    """
    ax, ay, az = tri[0, 0], tri[0, 1], tri[0, 2]
    abx, aby, abz = tri[1, 0] - ax, tri[1, 1] - ay, tri[1, 2] - az
    acx, acy, acz = tri[2, 0] - ax, tri[2, 1] - ay, tri[2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - tri[1, 0], py - tri[1, 1], pz - tri[1, 2]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - tri[2, 0], py - tri[2, 1], pz - tri[2, 2]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = tri[1, 0], tri[1, 1], tri[1, 2]
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = tri[2, 0], tri[2, 1], tri[2, 2]
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
            s = d1 / (d1 - d3)
            qx, qy, qz = ax + s * abx, ay + s * aby, az + s * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
            s = d2 / (d2 - d6)
            qx, qy, qz = ax + s * acx, ay + s * acy, az + s * acz
        elif (va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0
              and (d4 - d3) + (d5 - d6) > 0.0):
            s = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx = tri[1, 0] + s * (tri[2, 0] - tri[1, 0])
            qy = tri[1, 1] + s * (tri[2, 1] - tri[1, 1])
            qz = tri[1, 2] + s * (tri[2, 2] - tri[1, 2])
        else:
            total = va + vb + vc
            inverse = 1.0 / total if total != 0.0 else 0.0  # 0: a degenerate triangle
            v = vb * inverse
            w = vc * inverse
            qx = ax + v * abx + w * acx
            qy = ay + v * aby + w * acy
            qz = az + v * abz + w * acz
    dx, dy, dz = px - qx, py - qy, pz - qz
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@nb.njit(cache=True)
def _row_distances(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(k,) distances from points (k, 3) to triangles (k, 3, 3), row by row."""
    out = np.empty(len(points))
    for i in range(len(points)):
        out[i] = point_triangle_distance_kernel(points[i, 0], points[i, 1], points[i, 2],
                                                tris[i])
    return out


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
        first = _row_distances(rep, tris[near.ravel()]).reshape(-1, k)
        pick = first.argmin(axis=1)
        upper, upper_tri = first[rows, pick], near[rows, pick]
        lists = tree.query_ball_point(p, upper + r_max + 1e-12)
        counts = np.fromiter((len(c) for c in lists), dtype=np.int64, count=len(p))
        cand = np.fromiter((i for c in lists for i in c), dtype=np.int64, count=counts.sum())
        owner = np.repeat(rows, counts)
        d = _row_distances(p[owner], tris[cand])
        order = np.lexsort((d, owner))  # per point, its nearest candidate first
        head = order[np.r_[True, owner[order][1:] != owner[order][:-1]]] if len(order) else order
        best, best_tri = upper.copy(), upper_tri.copy()
        better = d[head] < best[owner[head]]
        best[owner[head][better]] = d[head][better]
        best_tri[owner[head][better]] = cand[head][better]
        dist[start:start + chunk] = best
        nearest[start:start + chunk] = best_tri
    return dist, triangle_normals(tris[nearest])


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
