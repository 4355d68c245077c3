"""The MAT input: isotropic remeshing, bounded Taubin smoothing, sharp-edge-split normals.

The faceted route keeps :func:`pipeline.prepare.prepare` unchanged; the medial
axis needs a different mesh: evenly spaced vertices (the shrinking ball's
samples), no voxel staircase (every step would grow a spurious medial sheet),
and normals that are smooth within a face group but not averaged across sharp
edges.

1. *Target edge* from the feature size: the median input edge (the TO element
   size when the input is a voxel/element surface), bounded below by
   ``bbox diagonal / MAT_MAX_EDGES_PER_DIAG`` … and by the vertex budget
   ``MAT_MAX_VERTICES``; pymeshlab's isotropic explicit remeshing (Hoppe-style
   split/collapse/flip/relax, feature edges above ``MAT_SHARP_EDGE_DEG`` kept),
   ``MAT_REMESH_ITERATIONS`` passes.
   *Large facets* (a CAD tessellation: edges needing more than
   ``MAT_LARGE_FACET_SPLITS`` halvings, which the remesher makes one per pass) are
   midpoint-subdivided first, as before, while that stays within
   ``MAT_SUBDIVISION_MAX_FACE_RATIO`` × the faces the area needs; beyond, the
   slivers' short edges are collapsed first (:mod:`pipeline.medial.collapse`), then
   the remesh runs coarse to fine — targets ``2^k × target`` for k = K … 0
   (K ≤ ``MAT_COARSE_LEVELS``), each stage's vertices projected back onto the
   collapsed input — so the passes that split the long edges run on a small mesh and the
   work is bounded by the vertex budget, not by the facets' size. (The midpoint
   subdivision made 192k faces of a 1,276-triangle sliver box.)
2. *Taubin λ|μ smoothing* (Taubin 1995) with a bounded step count from the
   element size: a voxel staircase (most face normals axis-aligned, element
   size ≈ target edge) gets ``ceil(TAUBIN_STEPS_PER_VOXEL · (voxel/edge)²)``
   steps (the seed paper: enough to cancel the staircase while keeping the
   material distribution), clamped to [``TAUBIN_MIN_STEPS``, ``TAUBIN_MAX_STEPS``];
   other inputs get ``TAUBIN_MIN_STEPS``.
3. *Normals*: vertices are split along edges sharper than ``MAT_SHARP_EDGE_DEG``
   (trimesh ``smooth_shade``), then area-weighted vertex normals per split vertex.

4. *Volume*: a result more than ``MAT_MAX_VOLUME_CHANGE_PCT`` off the input's volume
   has every vertex moved along its normal by the one offset that restores it
   (:func:`restore_volume`): thin members keep their volume.

The report gives the surface deviation (one-sided Hausdorff of the result's
vertices to the input surface, mm — the result is the dense one) and the
volume change (%), in all and by step (remesh, smooth, restore).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshlab import run_filter
from pipeline.core.meshops import from_meshset, surface_deviation, to_meshset
from pipeline.errors import InvalidInput
from pipeline.medial.collapse import collapse_short_edges
from pipeline.tolerances import (
    MAT_COARSE_LEVELS,
    MAT_COARSE_STAGE_SCALE,
    MAT_COLLAPSE_EDGE_FRACTION,
    MAT_COLLAPSE_MAX_TURN_DEG,
    MAT_LARGE_FACET_SPLITS,
    MAT_MAX_EDGES_PER_DIAG,
    MAT_MAX_VERTICES,
    MAT_MAX_VOLUME_CHANGE_PCT,
    MAT_REMESH_ITERATIONS,
    MAT_SHARP_EDGE_DEG,
    MAT_STAGE_ITERATIONS,
    MAT_SUBDIVISION_MAX_FACE_RATIO,
    TAUBIN_MAX_STEPS,
    TAUBIN_MIN_STEPS,
    TAUBIN_STEPS_PER_VOXEL,
)

__all__ = ["MatInput", "remesh_for_mat", "split_normals", "restore_volume"]


@dataclass(frozen=True)
class MatInput:
    """mesh : remeshed, smoothed, vertices split at sharp edges (mm);
    normals : (n, 3) outward unit vertex normals of ``mesh``."""

    mesh: Mesh
    normals: np.ndarray
    report: dict[str, Any] = field(default_factory=dict)


def remesh_for_mat(mesh: Mesh, *, max_vertices: int = MAT_MAX_VERTICES,
                   edges_per_diag: float = MAT_MAX_EDGES_PER_DIAG) -> MatInput:
    """Remesh and smooth a closed, outward mesh (mm) into the MAT's samples.

    max_vertices : vertex budget; edges_per_diag : the finest resolution
    (target edge ≥ bbox diagonal / edges_per_diag unless the input is finer).
    """
    if mesh.n_faces < 4:
        raise InvalidInput("the medial axis needs a closed mesh with at least 4 faces")
    edge_in = mesh.median_edge_mm
    target, staircase = target_edge_mm(mesh, edge_in, max_vertices, edges_per_diag)
    steps = TAUBIN_MIN_STEPS
    if staircase:
        ratio = edge_in / target
        steps = min(TAUBIN_MAX_STEPS, max(TAUBIN_MIN_STEPS,
                                          math.ceil(TAUBIN_STEPS_PER_VOXEL * ratio**2)))
    seconds: dict[str, float] = {}
    clock = time.perf_counter()
    stages = remesh_stages(float(mesh.edge_lengths.max()), target)
    reference, n_collapsed = mesh, 0
    ms = _subdivided_remesh(mesh, target) if len(stages) > 1 else None
    if ms is not None:
        stages = [(target, MAT_REMESH_ITERATIONS)]
        clock = _lap(seconds, "remesh", clock)
    else:
        if len(stages) > 1:
            reference, n_collapsed = collapse_short_edges(
                mesh, MAT_COLLAPSE_EDGE_FRACTION * target, sharp_deg=MAT_SHARP_EDGE_DEG,
                max_turn_deg=MAT_COLLAPSE_MAX_TURN_DEG)
            clock = _lap(seconds, "collapse", clock)
        ms = _remesh(reference, stages)
        clock = _lap(seconds, "remesh", clock)
    volume_in = abs(mesh.volume_mm3)
    remeshed_volume = abs(from_meshset(ms).volume_mm3)
    run_filter(ms, "apply_coord_taubin_smoothing", lambda_=0.5, mu=-0.53,
               stepsmoothnum=int(steps))
    smoothed = from_meshset(ms)
    smoothed_volume = abs(smoothed.volume_mm3)
    smoothed, offset_mm = restore_volume(smoothed, volume_in)
    clock = _lap(seconds, "smooth", clock)
    points, faces, normals = split_normals(smoothed, MAT_SHARP_EDGE_DEG)
    out = Mesh(points, faces)
    clock = _lap(seconds, "normals", clock)
    report = {
        "target_edge_mm": target,
        "input_median_edge_mm": edge_in,
        "voxel_staircase": staircase,
        "taubin_steps": steps,
        "stages": [{"target_edge_mm": t, "iterations": n} for t, n in stages],
        "n_collapsed_edges": n_collapsed,
        "n_vertices": out.n_vertices,
        "n_faces": out.n_faces,
        "surface_deviation_mm": surface_deviation(smoothed, mesh),
        "volume_change_pct": _pct(abs(smoothed.volume_mm3), volume_in),
        "volume_change_pct_by_step": {
            "remesh": _pct(remeshed_volume, volume_in),
            "smooth": _pct(smoothed_volume, remeshed_volume),
            "restore": _pct(abs(smoothed.volume_mm3), smoothed_volume)},
        "volume_restore_offset_mm": offset_mm,
    }
    _lap(seconds, "report", clock)
    report["seconds"] = seconds
    return MatInput(mesh=out, normals=normals, report=report)


def restore_volume(mesh: Mesh, volume_mm3: float, *,
                   max_change_pct: float = MAT_MAX_VOLUME_CHANGE_PCT) -> tuple[Mesh, float]:
    """``mesh`` as it is when its volume is within ``max_change_pct`` of ``volume_mm3``,
    else every vertex moved along its area-weighted normal by the one offset δ that
    restores the volume (V(δ) ≈ V + A δ, two Newton steps); (mesh, δ mm).

    Remeshing and smoothing a voxel staircase moves thin members' walls: a frame of
    3-voxel bars (1 mm voxels) grew 2.0 % — the same δ on every wall (0.02 mm there)
    gives the volume back without moving one member more than another."""
    if volume_mm3 <= 0.0 or abs(_pct(abs(mesh.volume_mm3), volume_mm3)) <= max_change_pct:
        return mesh, 0.0
    normals = _vertex_normals(mesh)
    sign = 1.0 if mesh.volume_mm3 >= 0 else -1.0
    offset = 0.0
    moved = mesh
    for _ in range(2):
        offset += (volume_mm3 - abs(moved.volume_mm3)) / max(moved.area_mm2, 1e-300)
        moved = Mesh(mesh.vertices + sign * offset * normals, mesh.faces)
    return moved, float(offset)


def _vertex_normals(mesh: Mesh) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals (outward for an outward mesh)."""
    tris = mesh.triangles
    face_normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals = np.zeros_like(mesh.vertices)
    for k in range(3):
        np.add.at(normals, mesh.faces[:, k], face_normals)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)


def _pct(value: float, reference: float) -> float:
    return 100.0 * (value - reference) / reference if reference else 0.0


def target_edge_mm(mesh: Mesh, edge_in: float, max_vertices: int,
                   edges_per_diag: float = MAT_MAX_EDGES_PER_DIAG) -> tuple[float, bool]:
    """(target edge mm, whether the input looks like a voxel staircase)."""
    diag = mesh.bbox_diagonal_mm
    # n_vertices ≈ n_faces / 2 = area / (2 · (√3/4) e²)
    budget_edge = math.sqrt(mesh.area_mm2 / (0.866 * max_vertices))
    target = max(min(edge_in, diag / edges_per_diag), budget_edge)
    normals = np.cross(mesh.triangles[:, 1] - mesh.triangles[:, 0],
                       mesh.triangles[:, 2] - mesh.triangles[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    aligned = float((np.abs(normals).max(axis=1) > 0.999).mean())
    staircase = aligned > 0.5 and edge_in <= 3.0 * target and mesh.n_faces > 1000
    return float(target), staircase


def split_normals(mesh: Mesh, sharp_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices split along edges sharper than ``sharp_deg``; (points, faces, normals)."""
    import trimesh
    from trimesh.graph import smooth_shade

    tm = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
    split = smooth_shade(tm, angle=math.radians(sharp_deg), facet_minarea=None)
    normals = np.array(split.vertex_normals, dtype=np.float64)
    return np.array(split.vertices), np.array(split.faces, dtype=np.int64), normals


def remesh_stages(longest_edge_mm: float, target: float) -> list[tuple[float, int]]:
    """(target edge mm, iterations) of each remeshing stage, coarse to fine.

    One stage of ``MAT_REMESH_ITERATIONS`` when the longest edge reaches 4/3 target in
    ``MAT_LARGE_FACET_SPLITS`` halvings; otherwise up to ``MAT_COARSE_LEVELS`` coarser
    stages (``2^k × MAT_COARSE_STAGE_SCALE × target``) first, the first one with enough
    passes to split its long edges."""
    splits = math.ceil(math.log2(max(longest_edge_mm / (4.0 / 3.0 * target), 1.0)))
    if splits <= MAT_LARGE_FACET_SPLITS:
        return [(target, MAT_REMESH_ITERATIONS)]
    levels = min(MAT_COARSE_LEVELS, splits - MAT_LARGE_FACET_SPLITS)
    first = splits - levels + 1
    coarse = [target * 2.0**k * MAT_COARSE_STAGE_SCALE for k in range(levels, 0, -1)]
    return ([(coarse[0], first)] + [(t, MAT_STAGE_ITERATIONS) for t in coarse[1:]]
            + [(target, MAT_STAGE_ITERATIONS)])


def _subdivided_remesh(mesh: Mesh, target: float):  # noqa: ANN202 - pymeshlab
    """The remesh of large facets as it was before the coarse-to-fine stages: midpoint
    subdivision of the edges over 2 x target, then the isotropic remesh with its surface
    check — kept while the subdivision stays within ``MAT_SUBDIVISION_MAX_FACE_RATIO`` x
    the faces the target edge gives the area (None beyond: the coarse-to-fine stages).

    The stages changed the medial sheets of the analytical tests' CAD plates enough
    that analytical lost them (a tapered rod's sweep in two solids, a plate's thickness
    variant 0.6 % thin); where the subdivision is cheap the old samples stay. On a
    sliver-fan box it made 192k faces of 1,276 (6.5 x the area's 30k) and the remesh
    took 87 s: that goes through the stages."""
    import pymeshlab

    longest = float(mesh.edge_lengths.max())
    ms = to_meshset(mesh)
    run_filter(
        ms, "meshing_surface_subdivision_midpoint",
        iterations=min(10, math.ceil(math.log2(longest / target)) + 1),
        threshold=pymeshlab.PureValue(2.0 * target))
    expected = mesh.area_mm2 / (0.433 * target**2)
    if ms.current_mesh().face_number() > MAT_SUBDIVISION_MAX_FACE_RATIO * expected:
        return None
    run_filter(ms, "meshing_isotropic_explicit_remeshing", iterations=MAT_REMESH_ITERATIONS,
               targetlen=pymeshlab.PureValue(target), featuredeg=MAT_SHARP_EDGE_DEG,
               checksurfdist=True)
    return ms


def _remesh(reference: Mesh, stages: list[tuple[float, int]]):  # noqa: ANN202 - pymeshlab
    """A MeshSet whose current mesh is ``reference`` remeshed through ``stages``; after
    each stage of several, its vertices are moved to their closest point on ``reference``
    (the remesher reprojects onto its own input, which a coarse stage has flattened).

    No surface-distance check (``checksurfdist``): on the corpus it changed a handful of
    vertices in 6 of 10 cases and took 30-60 % of the remesh time."""
    import pymeshlab

    ms = to_meshset(reference)
    if len(stages) > 1:
        ms.add_mesh(ms.current_mesh())  # mesh 0 stays the reference, mesh 1 is remeshed
    for target, iterations in stages:
        ms.set_current_mesh(ms.mesh_number() - 1)
        run_filter(ms, "meshing_isotropic_explicit_remeshing", iterations=iterations,
                   targetlen=pymeshlab.PureValue(target), featuredeg=MAT_SHARP_EDGE_DEG,
                   checksurfdist=False)
        if len(stages) > 1:
            run_filter(ms, "transfer_attributes_per_vertex", sourcemesh=0, targetmesh=1,
                       geomtransfer=True, colortransfer=False,
                       upperbound=pymeshlab.PureValue(4.0 * target))
    return ms


def _lap(seconds: dict[str, float], name: str, since: float) -> float:
    now = time.perf_counter()
    seconds[name] = now - since
    return now
