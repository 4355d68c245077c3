"""Catmull-Clark limit points on a grid per quad, shared along quad edges.

Catmull & Clark, *Recursively generated B-spline surfaces on arbitrary
topological meshes*, CAD 10(6), 1978. ``L`` subdivision steps turn every quad
of the control mesh into a (2^L)² grid whose vertices are shared with the
neighbouring quads' grids (the edge and vertex points are computed once per
mesh edge / vertex); the vertices are then moved to their limit positions
(the vertex limit mask of Halstead, Kass & DeRose 1993:
``(n² v + 4 Σ e_j + Σ f_j) / (n (n + 5))`` over the n edge neighbours e_j and
the n face-opposite vertices f_j). Limit points of a coarse quad mesh lie
inside convex regions (DESIGN §5 measured 3.7–5.4 % volume loss), so the
caller projects them back onto the surface.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pipeline.core.unique import unique_int_rows

__all__ = ["limit_grids"]


def limit_grids(vertices: np.ndarray, quads: np.ndarray, levels: int,
                project: Callable[[np.ndarray], np.ndarray] | None = None,
                ) -> tuple[np.ndarray, np.ndarray]:
    """Subdivide ``levels`` times and return limit points and per-quad grids.

    Parameters
    ----------
    vertices : (n, 3) float mm; quads : (q, 4) int, a closed quad mesh.
    levels : Catmull-Clark steps (0 keeps the control points' limit positions).
    project : maps points (p, 3) onto the surface being covered; applied after every
        step and to the limit points, so the samples stay evenly spaced on it.

    Returns
    -------
    points : (p, 3) limit positions, mm.
    grids : (q, k+1, k+1) int indices into ``points`` with k = 2**levels;
        ``grids[f, i, j]`` runs from corner 0 along i towards corner 1 and along
        j towards corner 3 (so ``grids[f, k, k]`` is corner 2).
    """
    points = np.asarray(vertices, dtype=np.float64)
    q = np.asarray(quads, dtype=np.int64)
    grids = np.empty((len(q), 2, 2), dtype=np.int64)
    grids[:, 0, 0], grids[:, 1, 0], grids[:, 1, 1], grids[:, 0, 1] = q.T
    for _ in range(levels):
        points, grids = _subdivide(points, grids)
        if project is not None:
            points = project(points)
    limit = _limit(points, _cells(grids))
    return (project(limit) if project is not None else limit), grids


def _cells(grids: np.ndarray) -> np.ndarray:
    """(c, 4) counter-clockwise quads of every grid cell."""
    return np.stack([grids[:, :-1, :-1], grids[:, 1:, :-1], grids[:, 1:, 1:], grids[:, :-1, 1:]],
                    axis=-1).reshape(-1, 4)


def _subdivide(points: np.ndarray, grids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cells = _cells(grids)
    n_v, n_c, k = len(points), len(cells), grids.shape[1] - 1
    face_pts = points[cells].mean(axis=1)
    directed = np.stack([cells, np.roll(cells, -1, axis=1)], axis=-1).reshape(-1, 2)
    undirected = np.sort(directed, axis=1)
    edges, _, edge_of, _ = unique_int_rows(undirected)
    edge_of = edge_of.reshape(n_c, 4)
    # Edge point: mean of the two ends and the two adjacent face points (closed mesh).
    face_sum = np.zeros((len(edges), 3))
    np.add.at(face_sum, edge_of.ravel(), np.repeat(face_pts, 4, axis=0))
    edge_pts = (points[edges[:, 0]] + points[edges[:, 1]] + face_sum) / 4.0
    # Vertex point: (F + 2R + (n − 3) P) / n.
    valence = np.bincount(cells.ravel(), minlength=n_v).astype(np.float64)
    f_sum = np.zeros((n_v, 3))
    np.add.at(f_sum, cells.ravel(), np.repeat(face_pts, 4, axis=0))
    mid = 0.5 * (points[edges[:, 0]] + points[edges[:, 1]])
    r_sum = np.zeros((n_v, 3))
    np.add.at(r_sum, edges[:, 0], mid)
    np.add.at(r_sum, edges[:, 1], mid)
    n = np.maximum(valence, 1.0)[:, None]
    vert_pts = (f_sum / n + 2.0 * r_sum / n + (n - 3.0) * points) / n
    new_points = np.concatenate([vert_pts, edge_pts, face_pts])
    # New grid (2k+1)²: even/even old vertices, odd/odd face points, mixed edge points.
    q = len(grids)
    new = np.empty((q, 2 * k + 1, 2 * k + 1), dtype=np.int64)
    new[:, ::2, ::2] = grids
    cell_ids = (np.arange(n_c) + n_v + len(edges)).reshape(q, k, k)
    new[:, 1::2, 1::2] = cell_ids
    e = (edge_of + n_v).reshape(q, k, k, 4)  # edge 0: (i,j)->(i+1,j); 3: (i,j+1)->(i,j)
    new[:, 1::2, 0:-1:2] = e[..., 0]
    new[:, 2::2, 1::2] = e[..., 1]
    new[:, 1::2, 2::2] = e[..., 2]
    new[:, 0:-1:2, 1::2] = e[..., 3]
    return new_points, new


def _limit(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Limit positions of every vertex of a closed quad mesh."""
    n_v = len(points)
    valence = np.bincount(cells.ravel(), minlength=n_v).astype(np.float64)
    edge_sum = np.zeros((n_v, 3))
    diag_sum = np.zeros((n_v, 3))
    for i in range(4):
        v = cells[:, i]
        nxt, opp, prv = cells[:, (i + 1) % 4], cells[:, (i + 2) % 4], cells[:, (i + 3) % 4]
        np.add.at(edge_sum, v, 0.5 * (points[nxt] + points[prv]))
        np.add.at(diag_sum, v, points[opp])
    n = np.maximum(valence, 1.0)[:, None]
    return (n * n * points + 4.0 * edge_sum + diag_sum) / (n * (n + 5.0))
