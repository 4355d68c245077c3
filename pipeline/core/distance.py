"""Exact point-to-triangle-mesh distances and the two-sided surface distance.

Points are sampled area-uniformly on each surface (explicit ``rng``); for each
sample the distance to the other surface is the exact Euclidean distance to
its nearest triangle, found in libigl's AABB tree of the triangles
(``igl.point_mesh_squared_distance``: branch and bound over boxes, exact). The
k-d tree of triangle centroids it replaces had to subdivide large triangles first,
and on CAD-like slivers (a 60 mm box face in one fan) its candidate lists grew to
57M triangles: 146 s where the AABB tree takes 1.1 s for 20k points, same distances
to 1e-14 mm. The closest point on one triangle (Ericson, *Real-Time Collision
Detection*, 2005, §5.1.5) stays here as a numba kernel for the compiled callers.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.core.mesh import Mesh, triangle_areas, triangle_normals
from pipeline.tolerances import DISTANCE_SAMPLES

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


def point_mesh_distance(points: np.ndarray, mesh: Mesh) -> np.ndarray:
    """(n,) exact distances (mm) from points (n, 3) to the surface of ``mesh``."""
    return nearest_on_mesh(points, mesh)[0]


def nearest_on_mesh(points: np.ndarray, mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """(n,) exact distances (mm) from points (n, 3) to the surface of ``mesh`` and (n, 3)
    the unit normal of the triangle each point is nearest (winding as in ``mesh``; of a
    point equally near several triangles, one of them)."""
    import igl  # libigl's AABB tree; imported on use (0.4 s)

    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0), np.zeros((0, 3))
    squared, nearest, _ = igl.point_mesh_squared_distance(
        points, np.ascontiguousarray(mesh.vertices), np.ascontiguousarray(mesh.faces))
    return np.sqrt(np.maximum(squared, 0.0)), triangle_normals(mesh.triangles[nearest])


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
