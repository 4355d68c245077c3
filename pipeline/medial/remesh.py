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
   split/collapse/flip/relax, feature edges above ``MAT_SHARP_EDGE_DEG`` kept).
2. *Taubin λ|μ smoothing* (Taubin 1995) with a bounded step count from the
   element size: a voxel staircase (most face normals axis-aligned, element
   size ≈ target edge) gets ``ceil(TAUBIN_STEPS_PER_VOXEL · (voxel/edge)²)``
   steps (the seed paper: enough to cancel the staircase while keeping the
   material distribution), clamped to [``TAUBIN_MIN_STEPS``, ``TAUBIN_MAX_STEPS``];
   other inputs get ``TAUBIN_MIN_STEPS``.
3. *Normals*: vertices are split along edges sharper than ``MAT_SHARP_EDGE_DEG``
   (trimesh ``smooth_shade``), then area-weighted vertex normals per split vertex.

The report gives the surface deviation (one-sided Hausdorff of the result's
vertices to the input surface, mm — the result is the dense one) and the
volume change (%).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import from_meshset, surface_deviation, to_meshset
from pipeline.errors import InvalidInput
from pipeline.tolerances import (
    MAT_MAX_EDGES_PER_DIAG,
    MAT_MAX_VERTICES,
    MAT_SHARP_EDGE_DEG,
    TAUBIN_MAX_STEPS,
    TAUBIN_MIN_STEPS,
    TAUBIN_STEPS_PER_VOXEL,
)

__all__ = ["MatInput", "remesh_for_mat", "split_normals"]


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
    smoothed = _remesh_smooth(mesh, target, steps)
    points, faces, normals = split_normals(smoothed, MAT_SHARP_EDGE_DEG)
    out = Mesh(points, faces)
    volume_in = abs(mesh.volume_mm3)
    report = {
        "target_edge_mm": target,
        "input_median_edge_mm": edge_in,
        "voxel_staircase": staircase,
        "taubin_steps": steps,
        "n_vertices": out.n_vertices,
        "n_faces": out.n_faces,
        "surface_deviation_mm": surface_deviation(smoothed, mesh),
        "volume_change_pct": 100.0 * (abs(smoothed.volume_mm3) - volume_in) / volume_in
        if volume_in else 0.0,
    }
    return MatInput(mesh=out, normals=normals, report=report)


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


def _remesh_smooth(mesh: Mesh, target: float, steps: int) -> Mesh:
    import pymeshlab

    ms = to_meshset(mesh)
    longest = float(mesh.edge_lengths.max())
    if longest > 3.0 * target:  # a few huge facets: the remesher alone would not get there
        ms.meshing_surface_subdivision_midpoint(
            iterations=min(10, math.ceil(math.log2(longest / target)) + 1),
            threshold=pymeshlab.PureValue(2.0 * target))
    ms.meshing_isotropic_explicit_remeshing(iterations=4, targetlen=pymeshlab.PureValue(target),
                                            featuredeg=MAT_SHARP_EDGE_DEG)
    ms.apply_coord_taubin_smoothing(lambda_=0.5, mu=-0.53, stepsmoothnum=int(steps))
    return from_meshset(ms)

