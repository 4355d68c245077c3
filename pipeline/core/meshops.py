"""Mesh operations shared by every stage: welding, compaction, repair, decimation,
closedness checks and outward orientation.

Free functions over :class:`~pipeline.core.mesh.Mesh` or ``(vertices, faces)`` arrays;
none modifies its input. Repair, decimation (quadric edge collapse, Garland & Heckbert
1997), the self-intersection test and the Hausdorff deviation use pymeshlab, imported
inside the functions so that importing this module stays cheap.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh, signed_volume
from pipeline.core.meshkernels import compact_faces, frozen, gather_rows, weld_cells, weld_work
from pipeline.core.meshlab import run_filter
from pipeline.core.topology import edge_stats, split_bodies
from pipeline.tolerances import MAX_HOLE_EDGES, WELD_TOLERANCE_MM

__all__ = ["weld", "merge_vertices", "compact", "repair", "decimate", "check_closed_mesh",
           "self_intersecting_faces", "orient_outward", "surface_deviation", "to_meshset",
           "from_meshset"]


def weld(triangles: np.ndarray, *, tolerance_mm: float = WELD_TOLERANCE_MM) -> Mesh:
    """Indexed mesh of a triangle soup: corners in the same ``tolerance_mm`` cell merged.

    Parameters
    ----------
    triangles : (m, 3, 3) float, mm
    tolerance_mm : quantisation step; corners that round to the same multiple of it
        become one vertex (0: only bit-for-bit equal corners).

    Returns
    -------
    Mesh with m faces (none dropped, even if collapsed) and the first corner of each
    cell as its vertex position; vertices in lexicographic order of their cells.
    """
    corners = frozen(triangles, np.float64).reshape(-1, 3)
    # a closed mesh's soup has ~6 corners a vertex; int32 cells: Mesh makes its int64 copy
    group, first = _cells(corners, tolerance_mm, len(corners) // 6)
    vertices = gather_rows(corners, first, np.empty((len(first), 3)))
    return Mesh(vertices, group.reshape(-1, 3))


def merge_vertices(vertices: np.ndarray, faces: np.ndarray, *, tolerance_mm: float,
                   drop_collapsed: bool = False) -> tuple[Mesh, np.ndarray]:
    """Merge the coincident vertices of an indexed mesh, keeping the index map.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    tolerance_mm : vertices whose coordinates round to the same multiple of it merge
        (0: only exactly equal vertices, e.g. the copies of a mesh split at sharp edges).
    drop_collapsed : also drop the faces that merging leaves with a repeated vertex.

    Returns
    -------
    mesh : the merged mesh; a group's position is that of its lowest-index vertex,
        groups in lexicographic order of their (rounded) coordinates, vertices no kept
        face uses left out.
    old_to_new : (n,) int64, the merged index of every input vertex, -1 where no kept
        face uses it.
    """
    points = frozen(vertices, np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if points.ndim != 2 or points.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"need (n, 3) vertices and (m, 3) faces, got {points.shape} "
                         f"and {faces.shape}")
    group, first = _cells(points, tolerance_mm, len(points))
    merged = group[faces]
    if drop_collapsed:
        merged = merged[(merged[:, 0] != merged[:, 1]) & (merged[:, 1] != merged[:, 2])
                        & (merged[:, 0] != merged[:, 2])]
    out = np.empty(merged.shape, np.int32)  # Mesh makes its int64 copy
    used = np.empty(len(first), np.int64)
    used = used[:compact_faces(frozen(merged, np.int64), frozen(np.ones(len(merged), bool),
                                                                 np.bool_), out, used)]
    new_index = np.full(len(first), -1, np.int64)
    new_index[used] = np.arange(len(used))
    return Mesh(points[first[used]], out), new_index[group]


def _cells(points: np.ndarray, tolerance_mm: float,
           n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(int32 cell of each of the (n, 3) points, in lexicographic order of the cells; the
    first point of each cell) for :func:`weld` and :func:`merge_vertices`; ``n_cells``:
    how many cells to expect."""
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"need (n, 3) points, got {points.shape}")
    if not tolerance_mm >= 0.0 or not np.isfinite(tolerance_mm):
        raise ValueError(f"tolerance_mm must be finite and >= 0, got {tolerance_mm}")
    group, *work = weld_work(len(points), n_cells)
    return group, weld_cells(points, float(tolerance_mm), group, *work)


def compact(vertices: np.ndarray, faces: np.ndarray, *,
            keep: np.ndarray | None = None) -> Mesh:
    """Mesh with only the vertices ``faces`` references, re-indexed in order.

    keep : (m,) bool, the faces to keep (default all): the same as ``faces[keep]``
        without that copy.
    """
    faces = frozen(faces, np.int64).reshape(-1, 3)
    mask = frozen(np.ones(len(faces), bool) if keep is None else keep, np.bool_).ravel()
    if mask.shape != (len(faces),):
        raise ValueError(f"keep has {mask.size} flags for {len(faces)} faces")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise IndexError("faces reference vertices that do not exist")
    if len(vertices) >= 2**31:
        raise ValueError(f"{len(vertices)} vertices: more than int32 indices can count")
    out = np.empty((int(np.count_nonzero(mask)), 3), np.int32)  # Mesh makes its int64 copy
    used = np.empty(len(vertices), np.int64)
    return Mesh(vertices[used[:compact_faces(faces, mask, out, used)]], out)


def repair(mesh: Mesh) -> Mesh:
    """pymeshlab clean-up: duplicates, null faces, non-manifold parts, small holes, winding."""
    ms = to_meshset(mesh)
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    run_filter(ms, "meshing_repair_non_manifold_edges", method="Remove Faces")
    ms.meshing_repair_non_manifold_vertices()
    run_filter(ms, "meshing_close_holes", maxholesize=MAX_HOLE_EDGES, selfintersection=False)
    ms.meshing_re_orient_faces_coherently()
    ms.meshing_remove_unreferenced_vertices()
    return from_meshset(ms)


def decimate(mesh: Mesh, target_faces: int) -> Mesh:
    """Quadric edge collapse to ``target_faces``, topology and normals preserved."""
    ms = to_meshset(mesh)
    run_filter(
        ms, "meshing_decimation_quadric_edge_collapse",
        targetfacenum=int(target_faces),
        qualitythr=0.3,
        preserveboundary=True,
        preservenormal=True,
        preservetopology=True,
        optimalplacement=True,
        planarquadric=True,
        autoclean=True,
    )
    ms.meshing_remove_unreferenced_vertices()
    return from_meshset(ms)


def check_closed_mesh(mesh: Mesh) -> str | None:
    """None if the mesh is closed, consistently wound and free of self-intersections,
    else what is wrong with it (one line)."""
    stats = edge_stats(mesh.faces)
    if not stats.is_closed_oriented:
        return (f"{stats.n_boundary} open / {stats.n_nonmanifold} non-manifold / "
                f"{stats.n_misoriented} misoriented edges")
    n_self = self_intersecting_faces(mesh)
    if n_self:
        return f"{n_self} self-intersecting faces"
    return None


def self_intersecting_faces(mesh: Mesh) -> int:
    """How many faces of ``mesh`` pass through another face (:mod:`pipeline.core.crossings`;
    faces sharing a vertex, touching or coplanar contact do not count).

    Not pymeshlab's ``compute_selection_by_self_intersections_per_face``: that answered
    differently for the same mesh depending on what the process had run before (two
    coplanar, disjoint triangles of a flat plate top flagged after one pipeline run, not
    in a fresh interpreter), so a worker's earlier jobs changed a later job's result.
    """
    from pipeline.core.crossings import crossing_pairs  # numba: load on use

    # the test skips pairs that share a vertex index: exact copies of a vertex (a mesh
    # split at sharp edges, a marching-cubes surface) must be one index first
    welded, _ = merge_vertices(mesh.vertices, mesh.faces, tolerance_mm=0.0)
    found = crossing_pairs(welded)
    return int(np.union1d(found.tri_a, found.tri_b).size)


def orient_outward(mesh: Mesh) -> Mesh:
    """Flip shells so that outer shells have positive and cavities negative volume.

    The roles come from nesting (see :func:`pipeline.core.topology.split_bodies`), so
    this works whatever the input winding was, as long as each shell is
    consistently wound.
    """
    faces = mesh.faces.copy()
    tris = mesh.triangles
    for body in split_bodies(mesh):
        for shell, sign in [(body.outer, 1.0), *[(c, -1.0) for c in body.cavities]]:
            if sign * signed_volume(tris[shell]) < 0:
                faces[shell] = faces[shell][:, ::-1]
    return Mesh(mesh.vertices, faces)


def surface_deviation(reference: Mesh, candidate: Mesh) -> dict[str, float]:
    """Hausdorff-style one-sided deviation of ``reference`` vertices from ``candidate`` (mm)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.array(reference.vertices), np.array(reference.faces)))
    ms.add_mesh(pymeshlab.Mesh(np.array(candidate.vertices), np.array(candidate.faces)))
    res = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True)
    return {"mean_mm": float(res["mean"]), "max_mm": float(res["max"]),
            "rms_mm": float(res["RMS"])}


def to_meshset(mesh: Mesh):  # noqa: ANN202 - pymeshlab imported lazily
    """A ``pymeshlab.MeshSet`` holding a copy of ``mesh`` (its only, current mesh)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.array(mesh.vertices), np.array(mesh.faces, dtype=np.int32)))
    return ms


def from_meshset(ms) -> Mesh:  # noqa: ANN001
    m = ms.current_mesh()
    vertices = np.asarray(m.vertex_matrix(), dtype=np.float64)
    faces = np.asarray(m.face_matrix(), dtype=np.int64)
    return compact(vertices, faces)
