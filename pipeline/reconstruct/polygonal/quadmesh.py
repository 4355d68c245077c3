"""Closed pure-quad remeshing of one shell (QuadriFlow) and the checks on its result.

QuadriFlow (Huang et al., *QuadriFlow: A Scalable and Robust Method for
Quadrangulation*, SGP 2018; the ``pyQuadriFlow`` ctypes wrapper) solves the
integer position field as a minimum-cost flow, which keeps the output
manifold; measured here it closed every corpus shell, where Instant Meshes
left 8 of 11 open (DESIGN §5). Each result is still checked — closed,
manifold, every quad non-degenerate, Euler characteristic equal to the
input shell's, outward — and a failed check is retried with another seed
and a denser target by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshlab import run_filter
from pipeline.core.unique import unique_int_rows, unique_ints
from pipeline.errors import ReconstructionFailed

__all__ = ["QuadMesh", "QuadLayout", "QuadCheck", "quadriflow", "check_quads", "shells",
           "euler_characteristic", "paired_quads", "split_polygons", "decimate"]


@dataclass(frozen=True)
class QuadMesh:
    """vertices : (n, 3) float64 mm; quads : (q, 4) int64, counter-clockwise from outside."""

    vertices: np.ndarray
    quads: np.ndarray


@dataclass(frozen=True)
class QuadLayout:
    """The closed quad meshes a polygonal solid was built on, kept for its variants.

    shells : one quad mesh per shell, in the order the shells were covered (each body's
        outer shell, then its cavities, bodies in order); quad_size_mm : their quad size.
    A thickness variant moves these quads with the surface (:meth:`carried`) instead of
    remeshing: no QuadriFlow run, and the variant's patches are the parent's patches.
    """

    shells: tuple[QuadMesh, ...]
    quad_size_mm: float

    def carried(self, source: Mesh, target: Mesh) -> QuadLayout:
        """The layout moved from ``source`` onto ``target``, a deformed copy of it (same
        faces: the MAT surface and its thickness-scaled version)."""
        from pipeline.reconstruct.polygonal.project import carry_points

        if not self.shells:
            return self
        sizes = np.cumsum([0, *(len(s.vertices) for s in self.shells)])
        moved = carry_points(np.concatenate([s.vertices for s in self.shells]), source, target)
        return QuadLayout(tuple(QuadMesh(moved[a:z], s.quads)
                                for s, a, z in zip(self.shells, sizes[:-1], sizes[1:],
                                                   strict=True)),
                          self.quad_size_mm)


@dataclass(frozen=True)
class QuadCheck:
    n_quads: int
    n_boundary_edges: int
    n_nonmanifold_edges: int
    n_degenerate: int
    euler: int
    volume_mm3: float

    def ok(self, euler: int) -> bool:
        return (self.n_quads > 0 and self.n_boundary_edges == 0 and self.n_nonmanifold_edges == 0
                and self.n_degenerate == 0 and self.euler == euler and self.volume_mm3 > 0)

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


def euler_characteristic(n_vertices: int, faces: np.ndarray) -> int:
    """V − E + F of a polygon mesh with (m, k) faces (only referenced vertices count)."""
    k = faces.shape[1]
    edges = np.sort(np.concatenate([faces[:, [i, (i + 1) % k]] for i in range(k)]), axis=1)
    n_edges = len(unique_int_rows(edges)[0])
    return int(len(unique_ints(faces)[0]) - n_edges + len(faces))


def shells(mesh: Mesh) -> list[np.ndarray]:
    """Face-index arrays of the vertex-connected components of a welded, closed mesh
    (two shells touching at one vertex count as one: QuadriFlow then sees them together)."""
    from pipeline.core.topology import face_components

    n, label = face_components(mesh.n_vertices, mesh.faces)
    return [np.flatnonzero(label == k) for k in range(n)]


def quadriflow(vertices: np.ndarray, faces: np.ndarray, n_quads: int, *, seed: int) -> QuadMesh:
    """QuadriFlow pure-quad remesh of one closed triangle shell to about ``n_quads`` quads."""
    # QuadriFlow prints nothing on this build (checked), so stdout is left alone.
    v, q = _remesh_quadriflow(vertices, faces, int(n_quads), int(seed))
    used, _, inverse, _ = unique_ints(q)
    v, q = v[used], inverse.reshape(-1, 4)
    if _signed_volume(v, q) < 0:
        q = q[:, ::-1].copy()
    return QuadMesh(v, q)


def _remesh_quadriflow(vertices: np.ndarray, faces: np.ndarray, n_quads: int,
                       seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``pyQuadriFlow`` library call with numpy buffers: its Python wrapper builds a
    ctypes object per vertex and per face each way (0.45 s of 5 s on 136k triangles)."""
    import ctypes

    from pyQuadriFlow.pyQuadriFlow import MESH_DATA, QuadriFlow_clib

    call = QuadriFlow_clib.remesh_quadriflow
    call.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                     ctypes.POINTER(ctypes.c_float * 3), ctypes.POINTER(ctypes.c_int * 3),
                     *[ctypes.c_bool] * 5]
    call.restype = ctypes.POINTER(MESH_DATA)
    free = QuadriFlow_clib.free_mem
    free.argtypes = [ctypes.POINTER(MESH_DATA)]
    v32 = np.ascontiguousarray(vertices, dtype=np.float32)
    f32 = np.ascontiguousarray(faces, dtype=np.int32)
    # flags: preserve sharp, preserve boundary, adaptive scale, aggressive SAT, min-cost flow
    result = call(n_quads, seed, len(v32), len(f32),
                  v32.ctypes.data_as(ctypes.POINTER(ctypes.c_float * 3)),
                  f32.ctypes.data_as(ctypes.POINTER(ctypes.c_int * 3)),
                  False, False, False, False, False)
    if not result:
        raise ReconstructionFailed("QuadriFlow returned no result (NULL mesh data).")
    data = result.contents
    try:
        if data.has_error:
            detail = data.str_error.decode("ascii", "replace") if data.str_error else "no message"
            raise ReconstructionFailed(f"QuadriFlow internal error: {detail}")
        # QuadriFlow gives up without setting has_error on shells it cannot cover (a
        # 4-triangle sliver cavity left by the union-of-balls rebuild): no vertices and
        # NULL buffers, which ctypes would dereference as "NULL pointer access".
        if data.nn_verts <= 0 or data.nn_faces <= 0 or not data.vertices or not data.faces:
            raise ReconstructionFailed(
                f"QuadriFlow produced an empty quad mesh ({data.nn_verts} vertices, "
                f"{data.nn_faces} quads) for a shell of {len(f32)} triangles, target "
                f"{n_quads} quads.")
        v = np.ctypeslib.as_array(data.vertices, shape=(data.nn_verts,)).astype(np.float64)
        q = np.ctypeslib.as_array(data.faces, shape=(data.nn_faces,)).astype(np.int64)
    finally:
        free(result)
    return v.reshape(-1, 3), q.reshape(-1, 4)


def paired_quads(vertices: np.ndarray, faces: np.ndarray, *,
                 max_fold_deg: float, max_corner_deg: float) -> QuadMesh:
    """An all-quad mesh of a closed triangle shell with its topology, by construction.

    Neighbouring triangles are first paired into quads (a greedy matching, squarest
    and flattest pairs first; a pair is refused where the two normals differ by more
    than ``max_fold_deg`` or a corner of the quad would exceed ``max_corner_deg`` or be
    reflex), then every quad is split into four and every unpaired triangle into three
    (:func:`split_polygons`): one Catmull-Clark step of a quad-dominant mesh, which on a
    closed, manifold shell is closed and manifold with the same Euler characteristic.
    Pairing first halves the patches the layout merges into (the voxel frame of the
    tests: 1,230 decimated triangles split alone gave 1,223 patches, paired 576).
    Triangles are paired only where the result is a fair quad, so on a decimated mesh
    (uneven triangles) a third or more stay triangles.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    f1, s1, f2, s2 = _interior_edges(f)
    # tri1 = (a, b, c) with a = f[f1, s1]; tri2 runs b -> a -> d: the quad is (a, d, b, c)
    a, b, c = (f[f1, (s1 + i) % 3] for i in range(3))
    d = f[f2, (s2 + 2) % 3]
    quads = np.stack([a, d, b, c], axis=1)
    p = v[quads]
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    convex = np.ones(len(quads), dtype=bool)
    worst = np.zeros(len(quads))
    for i in range(4):
        e_next, e_prev = p[:, (i + 1) % 4] - p[:, i], p[:, (i - 1) % 4] - p[:, i]
        convex &= np.einsum("ij,ij->i", np.cross(e_next, e_prev), normal) > 0
        worst = np.maximum(worst, _angle_deg(e_next, e_prev))
    fold = _angle_deg(np.cross(v[b] - v[a], v[c] - v[a]), np.cross(v[a] - v[b], v[d] - v[b]))
    ok = convex & (fold <= max_fold_deg) & (worst <= max_corner_deg)
    kept = _matching(np.flatnonzero(ok), (worst - 90.0 + fold), f1, f2, len(f))
    used = np.zeros(len(f), dtype=bool)
    used[f1[kept]] = used[f2[kept]] = True
    return split_polygons(v, quads[kept], f[~used])


def _matching(candidates: np.ndarray, cost: np.ndarray, f1: np.ndarray, f2: np.ndarray,
              n_faces: int) -> list[int]:
    """Edges (indices into ``f1``/``f2``) pairing faces: greedy by increasing ``cost``,
    then augmenting paths of three edges (free – paired – free) while any is left.
    On the voxel-soup bracket's 2,000 decimated triangles it paired 1,332 (greedy alone
    1,288; a maximum matching, networkx, 1,338 in 0.9 s instead of 9 ms)."""
    order = candidates[np.argsort(cost[candidates], kind="stable")].tolist()
    mate = [-1] * n_faces  # the edge pairing each face
    around: list[list[int]] = [[] for _ in range(n_faces)]
    a_of, b_of = f1.tolist(), f2.tolist()
    for e in order:
        around[a_of[e]].append(e)
        around[b_of[e]].append(e)
        if mate[a_of[e]] < 0 and mate[b_of[e]] < 0:
            mate[a_of[e]] = mate[b_of[e]] = e

    def other(e: int, face: int) -> int:
        return b_of[e] if a_of[e] == face else a_of[e]

    changed = True
    while changed:
        changed = False
        for t1 in range(n_faces):
            if mate[t1] >= 0:
                continue
            for e12 in around[t1]:
                t2 = other(e12, t1)
                e23 = mate[t2]
                t3 = other(e23, t2)
                e34 = next((e for e in around[t3] if e != e23 and mate[other(e, t3)] < 0
                            and other(e, t3) != t1), -1)
                if e34 >= 0:
                    t4 = other(e34, t3)
                    mate[t1] = mate[t2] = e12
                    mate[t3] = mate[t4] = e34
                    changed = True
                    break
    return sorted({e for e in mate if e >= 0})


def _interior_edges(faces: np.ndarray) -> tuple[np.ndarray, ...]:
    """(f1, s1, f2, s2): the two faces and their local sides of every edge with two faces."""
    directed = np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2)
    _, _, inverse, counts = unique_int_rows(np.sort(directed, axis=1))
    order = np.argsort(inverse, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])[counts == 2]
    first, second = order[starts], order[starts + 1]
    return first // 3, first % 3, second // 3, second % 3


def _angle_deg(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    cos = np.einsum("ij,ij->i", x, y) / (np.linalg.norm(x, axis=1) * np.linalg.norm(y, axis=1)
                                         + 1e-300)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def split_polygons(vertices: np.ndarray, quads: np.ndarray, triangles: np.ndarray) -> QuadMesh:
    """Every quad into four and every triangle into three quads (corner, edge midpoints,
    centroid): the all-quad refinement of a closed quad-dominant mesh, closed and
    manifold with the same Euler characteristic when the input is."""
    v = np.asarray(vertices, dtype=np.float64)
    polygons = [np.asarray(quads, dtype=np.int64).reshape(-1, 4),
                np.asarray(triangles, dtype=np.int64).reshape(-1, 3)]
    halves = [np.stack([p, np.roll(p, -1, axis=1)], axis=-1).reshape(-1, 2) for p in polygons]
    edges, _, edge_of, _ = unique_int_rows(np.sort(np.concatenate(halves), axis=1))
    points = [v, v[edges].mean(axis=1)]
    out = []
    first_edge, first_centre = 0, len(v) + len(edges)
    for poly in polygons:
        k = poly.shape[1]
        own = edge_of[first_edge:first_edge + k * len(poly)].reshape(-1, k) + len(v)
        centre = np.arange(len(poly)) + first_centre
        points.append(v[poly].mean(axis=1))
        out += [np.stack([poly[:, i], own[:, i], centre, own[:, (i - 1) % k]], axis=1)
                for i in range(k)]
        first_edge += k * len(poly)
        first_centre += len(poly)
    return QuadMesh(np.concatenate(points), np.concatenate(out))


def decimate(vertices: np.ndarray, faces: np.ndarray, n_faces: int) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """Topology-preserving quadric edge collapse to about ``n_faces`` triangles (pymeshlab)."""
    import pymeshlab

    if n_faces >= len(faces):
        return np.asarray(vertices), np.asarray(faces)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(vertices, np.float64),
                               np.asarray(faces, dtype=np.int32)))
    # planarquadric: what this call got in a job whose prepare had decimated (pymeshlab
    # kept prepare's value as the default; core/meshlab.py)
    run_filter(ms, "meshing_decimation_quadric_edge_collapse", targetfacenum=int(n_faces),
               preservetopology=True, preservenormal=True, qualitythr=0.5,
               planarquadric=True)
    m = ms.current_mesh()
    return (np.asarray(m.vertex_matrix(), dtype=np.float64),
            np.asarray(m.face_matrix(), dtype=np.int64))


def check_quads(quad_mesh: QuadMesh) -> QuadCheck:
    """Edge incidence, degenerate quads, Euler characteristic and volume of a quad mesh."""
    q = quad_mesh.quads
    edges = np.sort(np.concatenate([q[:, [i, (i + 1) % 4]] for i in range(4)]), axis=1)
    *_, counts = unique_int_rows(edges)
    degenerate = int(sum(len(set(f)) < 4 for f in q.tolist()))
    return QuadCheck(
        n_quads=len(q), n_boundary_edges=int((counts == 1).sum()),
        n_nonmanifold_edges=int((counts > 2).sum()), n_degenerate=degenerate,
        euler=int(len(unique_ints(q)[0]) - len(counts) + len(q)),
        volume_mm3=_signed_volume(quad_mesh.vertices, q))


def _signed_volume(v: np.ndarray, q: np.ndarray) -> float:
    if len(q) == 0:
        return 0.0
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    a, b, c = (v[tris[:, i]] - v.mean(axis=0) for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
