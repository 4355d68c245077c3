"""The medial mesh: connectivity of the medial points from the input triangulation.

Every kept ball belongs to one input vertex, so every input face whose three
vertices kept their balls gives a medial triangle (DESIGN §3.3; the seed
thesis chapter builds the medial surface the same way). Then:

1. faces spanning different medial sheets (an edge much longer than the
   input face's, e.g. at a Y-junction or where the two sides of a plate meet
   the rim) and faces of near-zero area are dropped;
2. very close medial points are merged (a plate's top and bottom samples map
   to the same mid-plane points): one point per cell of size ``merge_mm``,
   with the mean centre and radius, the feature points of its member closest
   to the mean; duplicate and collapsed faces are removed;
3. a few uniform Laplacian steps smooth the centres (radii are kept).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline.core.unique import unique_int_rows
from pipeline.tolerances import MEDIAL_MAX_EDGE_FACTOR, MEDIAL_MIN_FACE_AREA_FRACTION

__all__ = ["medial_faces", "merge_close", "smooth"]


def medial_faces(
    input_faces: np.ndarray, input_vertices: np.ndarray, centers: np.ndarray, keep: np.ndarray
) -> np.ndarray:
    """(f, 3) medial triangles over the ``n`` per-vertex centres (indices into centres).

    input_faces : (m, 3) int; input_vertices, centers : (n, 3); keep : (n,) bool.
    """
    faces = np.ascontiguousarray(input_faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros((0, 3), np.int64)
    ok = _face_ok(faces, np.ascontiguousarray(input_vertices, dtype=np.float64),
                  np.ascontiguousarray(centers, dtype=np.float64), np.asarray(keep, np.bool_),
                  MEDIAL_MAX_EDGE_FACTOR, MEDIAL_MIN_FACE_AREA_FRACTION)
    return faces[ok]


@nb.njit(parallel=True, cache=True)
def _face_ok(faces: np.ndarray, vertices: np.ndarray, centers: np.ndarray, keep: np.ndarray,
             max_edge_factor: float, min_area_fraction: float) -> np.ndarray:
    """Per face: all three balls kept, the medial face's longest edge at most
    ``max_edge_factor`` × the input face's, and its area above ``min_area_fraction``
    × (input longest edge)² (one fused pass; the numpy version took 2.5 s at 2M faces)."""
    out = np.zeros(len(faces), np.bool_)
    for f in nb.prange(len(faces)):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if not (keep[a] and keep[b] and keep[c]):
            continue
        src = max(_dist(vertices, a, b), _dist(vertices, b, c), _dist(vertices, c, a))
        med = max(_dist(centers, a, b), _dist(centers, b, c), _dist(centers, c, a))
        u0, u1, u2 = centers[b, 0] - centers[a, 0], centers[b, 1] - centers[a, 1], \
            centers[b, 2] - centers[a, 2]
        v0, v1, v2 = centers[c, 0] - centers[a, 0], centers[c, 1] - centers[a, 1], \
            centers[c, 2] - centers[a, 2]
        x0, x1, x2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
        area = 0.5 * np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        out[f] = med <= max_edge_factor * src and area > min_area_fraction * src * src
    return out


@nb.njit(cache=True, inline="always")
def _dist(x: np.ndarray, i: int, j: int) -> float:
    return np.sqrt((x[i, 0] - x[j, 0]) ** 2 + (x[i, 1] - x[j, 1]) ** 2
                   + (x[i, 2] - x[j, 2]) ** 2)


def merge_close(
    centers: np.ndarray, radii: np.ndarray, faces: np.ndarray, merge_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Merge points sharing a ``merge_mm`` grid cell.

    Returns (centres (k', 3), radii (k',), representative (k',) index of the
    kept original point, faces (f', 3) reindexed, collapsed/duplicates removed).
    """
    if len(centers) == 0 or merge_mm <= 0:
        return centers, radii, np.arange(len(centers)), faces
    cell = np.floor((centers - centers.min(axis=0)) / merge_mm).astype(np.int64)
    _, _, group, counts = unique_int_rows(cell)
    k = len(counts)
    mean_c = np.zeros((k, 3))
    np.add.at(mean_c, group, centers)
    mean_c /= counts[:, None]
    mean_r = np.bincount(group, weights=radii, minlength=k) / counts
    dist = np.linalg.norm(centers - mean_c[group], axis=1)
    order = np.lexsort((dist, group))
    first = np.flatnonzero(np.r_[True, group[order][1:] != group[order][:-1]])
    rep = np.empty(k, np.int64)
    rep[group[order][first]] = order[first]
    new_faces = group[faces] if len(faces) else np.zeros((0, 3), np.int64)
    if len(new_faces):
        f = new_faces
        distinct = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        f = f[distinct]
        _, uniq, _, _ = unique_int_rows(np.sort(f, axis=1))
        new_faces = f[np.sort(uniq)]
    return mean_c, mean_r, rep, new_faces


def smooth(centers: np.ndarray, faces: np.ndarray, iterations: int,
           weight: float = 0.5) -> np.ndarray:
    """Uniform Laplacian smoothing of (k, 3) centres over the medial edges (new array)."""
    out = np.array(centers, dtype=np.float64, copy=True)
    if iterations <= 0 or len(faces) == 0:
        return out
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = unique_int_rows(np.sort(edges, axis=1))[0]
    i, j = np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]]
    degree = np.bincount(i, minlength=len(out)).astype(np.float64)
    has = degree > 0
    for _ in range(iterations):
        acc = np.zeros_like(out)
        np.add.at(acc, i, out[j])
        out[has] += weight * (acc[has] / degree[has, None] - out[has])
    return out
