"""The straightforward numpy implementations the compiled kernels of
pipeline/core/meshkernels.py replaced (issue #19), kept as the reference the tests compare
against: weld / merge_vertices / compact, edge_stats, face_components, signed_volume,
split_bodies and ingest's drop_bad_faces, as they were before the kernels; and
:func:`assert_same_bodies`, the comparison of bodies."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pipeline.core.mesh import Mesh, triangle_areas
from pipeline.tolerances import DEGENERATE_AREA_MM2, WELD_TOLERANCE_MM


def merge_vertices(vertices, faces, *, tolerance_mm, drop_collapsed=False):
    points = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    key = points if tolerance_mm == 0.0 else np.round(points / tolerance_mm).astype(np.int64)
    order = np.lexsort(key.T[::-1])
    sorted_key = key[order]
    starts = np.empty(len(order), dtype=bool)
    starts[:1] = True
    starts[1:] = np.any(sorted_key[1:] != sorted_key[:-1], axis=1)
    group = np.empty(len(order), dtype=np.int64)
    group[order] = np.cumsum(starts) - 1
    merged = group[faces]
    if drop_collapsed:
        merged = merged[(merged[:, 0] != merged[:, 1]) & (merged[:, 1] != merged[:, 2])
                        & (merged[:, 0] != merged[:, 2])]
    used = np.zeros(int(starts.sum()), dtype=bool)
    used[merged.ravel()] = True
    new_index = np.where(used, np.cumsum(used) - 1, -1)
    return Mesh(points[order[starts][used]], new_index[merged]), new_index[group]


def weld(triangles, *, tolerance_mm=WELD_TOLERANCE_MM):
    corners = np.asarray(triangles, dtype=np.float64).reshape(-1, 3)
    faces = np.arange(len(corners), dtype=np.int64).reshape(-1, 3)
    return merge_vertices(corners, faces, tolerance_mm=tolerance_mm)[0]


def compact(vertices, faces):
    used, inverse = np.unique(faces.ravel(), return_inverse=True)
    return Mesh(vertices[used], inverse.reshape(-1, 3))


def edge_stats(faces):
    """(n_edges, n_boundary, n_nonmanifold, n_misoriented)."""
    faces = np.asarray(faces, dtype=np.int64)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    if len(directed) == 0:
        return 0, 0, 0, 0
    undirected = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(undirected, axis=0, return_inverse=True,
                                   return_counts=True)
    inverse = inverse.ravel()
    forward = np.bincount(inverse, weights=directed[:, 0] < directed[:, 1])
    manifold = counts == 2
    return (len(counts), int((counts == 1).sum()), int((counts > 2).sum()),
            int((manifold & (forward != 1)).sum()))


def face_components(n_vertices, faces):
    if len(faces) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), (n_vertices,) * 2)
    _, vertex_label = connected_components(graph, directed=False)
    face_label = vertex_label[faces[:, 0]]
    _, first, dense = np.unique(face_label, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))
    return int(len(first)), order[dense].astype(np.int64)


def signed_volume(triangles):
    if len(triangles) == 0:
        return 0.0
    origin = triangles.reshape(-1, 3).mean(axis=0)
    a, b, c = (triangles[:, i] - origin for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def point_in_closed_mesh(point, triangles):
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


def split_bodies(mesh):
    """[(outer faces, (cavity faces, ...), volume_mm3, intersects_other)], largest first."""
    n, label = face_components(mesh.n_vertices, mesh.faces)
    shells = [np.flatnonzero(label == k) for k in range(n)]
    tris = mesh.triangles
    volumes = np.array([abs(signed_volume(tris[s])) for s in shells])
    boxes = np.array([np.stack([tris[s].reshape(-1, 3).min(axis=0),
                                tris[s].reshape(-1, 3).max(axis=0)]) for s in shells])
    boxes = boxes.reshape(-1, 2, 3)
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
    bodies = []
    for i in order:
        if depth[i] % 2:
            continue
        cavities = tuple(shells[c] for c in order if parent[c] == i and depth[c] % 2)
        vol = volumes[i] - sum(volumes[c] for c in order if parent[c] == i and depth[c] % 2)
        bodies.append((shells[i], cavities, float(vol), bool(crossing[i])))
    return bodies


def drop_bad_faces(mesh):
    f = mesh.faces
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    tiny = triangle_areas(mesh.triangles) <= DEGENERATE_AREA_MM2
    good = ~(repeated | tiny)
    n_degenerate = int((~good).sum())
    f = f[good]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    n_duplicate = int(len(f) - len(first))
    f = f[np.sort(first)]
    return compact(mesh.vertices, f), n_degenerate, n_duplicate


def ingest_mesh(triangles, min_island_volume_fraction):
    """(raw mesh, mesh, bodies of mesh, n_degenerate, n_duplicate) as ingest made them."""
    cleaned, n_degenerate, n_duplicate = drop_bad_faces(weld(triangles))
    bodies = split_bodies(cleaned)
    threshold = min_island_volume_fraction * sum(b[2] for b in bodies)
    kept = [b for b in bodies if b[2] >= threshold]
    mesh = cleaned
    if kept:
        idx = np.concatenate([np.concatenate((b[0], *b[1])) for b in kept])
        mesh = compact(cleaned.vertices, cleaned.faces[np.sort(idx)])
    return cleaned, mesh, split_bodies(mesh), n_degenerate, n_duplicate


def assert_same_bodies(got: list, expected: list) -> None:
    """Bodies of the new code against the reference's (outer, cavities, volume, crosses):
    the same shells, volumes to 1e-9, in the same order but for bodies of equal volume
    (to rounding: equal bosses, or open slivers enclosing +-1e-16 mm^3), which either
    code's argsort may swap."""
    scale = max([abs(v) for _, _, v, _ in expected], default=1.0)
    by_outer = {int(outer[0]): (outer, cavities, volume, crossing)
                for outer, cavities, volume, crossing in expected}
    assert sorted(int(b.outer[0]) for b in got) == sorted(by_outer)
    for body in got:
        outer, cavities, volume, crossing = by_outer[int(body.outer[0])]
        np.testing.assert_array_equal(body.outer, outer)
        assert sorted(int(c[0]) for c in body.cavities) == sorted(int(c[0]) for c in cavities)
        for c in body.cavities:
            np.testing.assert_array_equal(c, next(x for x in cavities if x[0] == c[0]))
        assert body.volume_mm3 == pytest.approx(volume, rel=1e-9, abs=1e-12 * scale)
        assert body.intersects_other == crossing
    # largest first in both; bodies of equal volume (to rounding) may swap places
    assert [b.volume_mm3 for b in got] == pytest.approx([v for _, _, v, _ in expected],
                                                        rel=1e-9, abs=1e-12 * scale)
