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

import numpy as np

from ..tolerances import MEDIAL_MAX_EDGE_FACTOR, MEDIAL_MIN_FACE_AREA_FRACTION

__all__ = ["medial_faces", "merge_close", "smooth"]


def medial_faces(
    input_faces: np.ndarray, input_vertices: np.ndarray, centers: np.ndarray, keep: np.ndarray
) -> np.ndarray:
    """(f, 3) medial triangles over the ``n`` per-vertex centres (indices into centres).

    input_faces : (m, 3) int; input_vertices, centers : (n, 3); keep : (n,) bool.
    """
    faces = np.asarray(input_faces, dtype=np.int64)
    faces = faces[keep[faces].all(axis=1)]
    if len(faces) == 0:
        return np.zeros((0, 3), np.int64)
    src = input_vertices[faces]
    med = centers[faces]
    src_edge = _max_edge(src)
    med_edge = _max_edge(med)
    area = 0.5 * np.linalg.norm(np.cross(med[:, 1] - med[:, 0], med[:, 2] - med[:, 0]), axis=1)
    ok = (med_edge <= MEDIAL_MAX_EDGE_FACTOR * src_edge) & (
        area > MEDIAL_MIN_FACE_AREA_FRACTION * src_edge**2)
    return faces[ok]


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
    _, group, counts = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
    group = group.ravel()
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
        _, uniq = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        new_faces = f[np.sort(uniq)]
    return mean_c, mean_r, rep, new_faces


def smooth(centers: np.ndarray, faces: np.ndarray, iterations: int,
           weight: float = 0.5) -> np.ndarray:
    """Uniform Laplacian smoothing of (k, 3) centres over the medial edges (new array)."""
    out = np.array(centers, dtype=np.float64, copy=True)
    if iterations <= 0 or len(faces) == 0:
        return out
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    i, j = np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]]
    degree = np.bincount(i, minlength=len(out)).astype(np.float64)
    has = degree > 0
    for _ in range(iterations):
        acc = np.zeros_like(out)
        np.add.at(acc, i, out[j])
        out[has] += weight * (acc[has] / degree[has, None] - out[has])
    return out


def _max_edge(tri: np.ndarray) -> np.ndarray:
    return np.max(np.stack([np.linalg.norm(tri[:, a] - tri[:, b], axis=1)
                            for a, b in ((0, 1), (1, 2), (2, 0))]), axis=0)
