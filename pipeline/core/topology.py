"""Combinatorial mesh helpers: edges, closedness, components, nesting, orientation.

All functions are free functions over ``(vertices, faces)`` arrays and never
modify their inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pipeline.core.mesh import Mesh, signed_volume
from pipeline.core.unique import unique_int_rows

__all__ = [
    "EdgeStats",
    "edge_stats",
    "face_components",
    "boundary_loops",
    "Body",
    "split_bodies",
    "point_in_closed_mesh",
]


@dataclass(frozen=True)
class EdgeStats:
    """Edge incidence summary of a triangle mesh.

    ``n_boundary`` edges have one face, ``n_nonmanifold`` more than two;
    ``n_misoriented`` manifold edges are traversed in the same direction by both
    faces (inconsistent winding). Closed and consistently oriented ⇔ all zero.
    """

    n_edges: int
    n_boundary: int
    n_nonmanifold: int
    n_misoriented: int

    @property
    def is_closed(self) -> bool:
        return self.n_boundary == 0 and self.n_nonmanifold == 0

    @property
    def is_closed_oriented(self) -> bool:
        return self.is_closed and self.n_misoriented == 0


def edge_stats(faces: np.ndarray) -> EdgeStats:
    """Count boundary / non-manifold / misoriented edges of (m, 3) int faces."""
    faces = np.asarray(faces, dtype=np.int64)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    if len(directed) == 0:
        return EdgeStats(n_edges=0, n_boundary=0, n_nonmanifold=0, n_misoriented=0)
    # one int64 key per undirected edge and a sort: numpy 2.4's np.unique(axis=0) took
    # 0.3-0.6 s on a 172k-face mesh, this ~0.03 s (same counts)
    lo, hi = directed.min(axis=1), directed.max(axis=1)
    key = lo * (int(hi.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    srt = key[order]
    start = np.ones(len(srt), bool)
    start[1:] = srt[1:] != srt[:-1]
    starts = np.flatnonzero(start)
    counts = np.diff(np.append(starts, len(srt)))
    forward = (directed[:, 0] < directed[:, 1]).astype(np.int64)[order]
    n_forward = np.add.reduceat(forward, starts)
    manifold = counts == 2
    return EdgeStats(
        n_edges=int(len(starts)),
        n_boundary=int((counts == 1).sum()),
        n_nonmanifold=int((counts > 2).sum()),
        n_misoriented=int((manifold & (n_forward != 1)).sum()),
    )


def face_components(n_vertices: int, faces: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components through shared vertices.

    Returns
    -------
    n_components : int
    face_label : (m,) int64 component index per face
    """
    if len(faces) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), (n_vertices,) * 2)
    n, vertex_label = connected_components(graph, directed=False)
    # Relabel so that only components that own faces count, ordered by first face.
    face_label = vertex_label[faces[:, 0]]
    _, first, dense = np.unique(face_label, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))
    return int(len(first)), order[dense].astype(np.int64)


def boundary_loops(faces: np.ndarray) -> tuple[list[np.ndarray], list[bool]]:
    """Chains of the edges used by exactly one face, as ordered vertex indices.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    loops : (k_i,) int64 vertex indices per chain, each in the faces' winding direction
        (a loop is not repeated at its end).
    closed : per chain, True if it comes back to its start (a proper loop), False for
        an open chain (inconsistent winding, or boundaries meeting at a vertex).
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return [], []
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, _, inverse, counts = unique_int_rows(np.sort(edges, axis=1))
    directed = edges[counts[inverse] == 1]
    following: dict[int, list[int]] = {}
    for a, b in directed.tolist():
        following.setdefault(a, []).append(b)
    loops, closed = [], []
    while following:
        start = next(iter(following))
        chain, current, is_closed = [start], start, False
        while current in following:
            b = following[current].pop()
            if not following[current]:
                del following[current]
            if b == start:
                is_closed = True
                break
            chain.append(b)
            current = b
        loops.append(np.asarray(chain, np.int64))
        closed.append(is_closed)
    return loops, closed


@dataclass(frozen=True)
class Body:
    """One solid body: an outer shell and the cavity shells inside it.

    ``outer`` and each of ``cavities`` are face-index arrays into the parent
    mesh; ``volume_mm3`` is outer volume minus cavity volumes (positive).
    """

    outer: np.ndarray
    cavities: tuple[np.ndarray, ...]
    volume_mm3: float
    #: True if this body's outer shell crosses another shell (nesting undecidable):
    #: the mesh then has self-intersections the faceted route does not resolve.
    intersects_other: bool = False


def split_bodies(mesh: Mesh) -> list[Body]:
    """Group the mesh's connected shells into bodies (outer shell + cavities).

    A shell nested inside an odd number of other shells is a cavity of the
    innermost shell containing it (parity of the nesting depth, evaluated by
    ray casting from three points of the shell, which must agree; shells
    whose points disagree cross each other and are kept as separate bodies,
    flagged ``intersects_other``). Shell orientation in the input does not
    matter: volumes are taken as absolute values. Bodies are returned largest first.
    """
    n, label = face_components(mesh.n_vertices, mesh.faces)
    shells = [np.flatnonzero(label == k) for k in range(n)]
    tris = mesh.triangles
    volumes = np.array([abs(signed_volume(tris[s])) for s in shells])
    boxes = np.array([_bbox(tris[s]) for s in shells]).reshape(-1, 2, 3)
    parent = np.full(n, -1)
    depth = np.zeros(n, dtype=int)
    crossing = np.zeros(n, dtype=bool)
    order = np.argsort(-volumes)
    for i in order:
        s = shells[i]
        probes = tris[s[[0, len(s) // 2, len(s) - 1]]].mean(axis=1)
        containing = []
        for j in order:
            if j == i or volumes[j] <= volumes[i] or not (
                np.all(boxes[j, 0] <= boxes[i, 0]) and np.all(boxes[j, 1] >= boxes[i, 1])
            ):
                continue
            inside = [point_in_closed_mesh(p, tris[shells[j]]) for p in probes]
            if all(inside):
                containing.append(j)
            elif any(inside):
                crossing[i] = crossing[j] = True
        depth[i] = len(containing)
        if containing:
            parent[i] = min(containing, key=lambda j: volumes[j])
    bodies: list[Body] = []
    for i in order:
        if depth[i] % 2:
            continue
        cavities = tuple(shells[c] for c in order if parent[c] == i and depth[c] % 2)
        vol = volumes[i] - sum(volumes[c] for c in order if parent[c] == i and depth[c] % 2)
        bodies.append(Body(outer=shells[i], cavities=cavities, volume_mm3=float(vol),
                           intersects_other=bool(crossing[i])))
    return bodies


def point_in_closed_mesh(point: np.ndarray, triangles: np.ndarray) -> bool:
    """Parity ray test: is ``point`` (3,) inside the closed (k, 3, 3) triangle set?

    Casts a ray in a fixed irrational direction (avoids hitting edges of
    axis-aligned voxel meshes) and counts Möller–Trumbore intersections.
    """
    direction = np.array([0.5773502691896258, 0.5773502691896258, 0.5773502691896258])
    direction = direction + np.array([0.0123, -0.0071, 0.0])
    direction /= np.linalg.norm(direction)
    v0, v1, v2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = point - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return bool(hit.sum() % 2 == 1)


def _bbox(triangles: np.ndarray) -> np.ndarray:
    pts = triangles.reshape(-1, 3)
    return np.stack([pts.min(axis=0), pts.max(axis=0)])
