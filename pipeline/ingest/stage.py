"""Stage 1 — ingest: bytes → welded, validated mesh in mm, tiny islands dropped.

Binary/ASCII STL go through :func:`pipeline.ingest.stl.read_stl` (numpy only); OBJ,
PLY, OFF and 3MF are loaded with trimesh, chosen by the file name's extension.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshkernels import bad_faces, frozen
from pipeline.core.meshops import compact, weld
from pipeline.core.topology import Body, Shells, edge_stats, mesh_shells
from pipeline.errors import InvalidInput
from pipeline.ingest.formats import TRIMESH_FORMATS, extension, read_trimesh_format
from pipeline.ingest.stl import read_stl
from pipeline.ingest.voxels import VoxelRebuild, rebuild_voxel_soup
from pipeline.params import UNIT_TO_MM, ReconstructParams, Units
from pipeline.tolerances import (
    DEGENERATE_AREA_MM2,
    MAX_TRIANGLES_DEFAULT,
    MIN_VOLUME_MM3,
)

__all__ = ["IngestResult", "ingest", "load_triangles", "drop_bad_faces", "TRIMESH_FORMATS"]



@dataclass(frozen=True)
class IngestResult:
    """Output of :func:`ingest`.

    mesh : the welded mesh in mm with the dropped islands removed.
    raw_mesh : the welded mesh in mm before island removal (the "input" the
        reconstruction is compared against is ``mesh``; ``raw_mesh`` is kept for
        the report and the ghost preview).
    bodies : bodies of ``mesh`` (outer shell + cavities), largest first.
    report : JSON-ready stage report.
    """

    mesh: Mesh
    raw_mesh: Mesh
    bodies: tuple[Body, ...]
    report: dict[str, Any] = field(default_factory=dict)


def ingest(
    data: bytes | memoryview,
    filename: str,
    params: ReconstructParams,
    *,
    max_triangles: int = MAX_TRIANGLES_DEFAULT,
) -> IngestResult:
    """Read, convert to mm, weld, clean, validate and de-island a mesh file.

    Raises
    ------
    InvalidInput
        Any ``read_stl`` code, ``unsupported_format`` for unreadable non-STL
        files, ``degenerate_mesh`` when nothing with volume remains.
    """
    triangles = load_triangles(data, filename, max_triangles=max_triangles)
    scale = UNIT_TO_MM[Units(params.units)]
    if scale != 1.0:
        triangles *= scale  # our own fresh array: scaled in place, not copied
    n_file = int(len(triangles))
    welded = weld(triangles)
    voxels = None
    welded_edges = edge_stats(welded.faces)
    if not welded_edges.is_closed_oriented:
        # a voxel-face soup (pytopo3d, ToOptix) is rebuilt from its cells, exactly
        voxels = rebuild_voxel_soup(triangles)
        if voxels is not None:
            welded, welded_edges = voxels.mesh, edge_stats(voxels.mesh.faces)
    del triangles  # the largest array of the stage (72 bytes a triangle)
    cleaned, n_degenerate, n_duplicate = drop_bad_faces(welded)
    nothing_dropped = cleaned is welded  # drop_bad_faces returns its input when so
    del welded
    if cleaned.n_faces == 0:
        raise InvalidInput("Every face of the mesh is degenerate.", code="degenerate_mesh")
    shells = mesh_shells(cleaned)
    bodies = shells.bodies()
    total = float(sum(b.volume_mm3 for b in bodies))
    if total <= MIN_VOLUME_MM3:
        raise InvalidInput(
            f"The mesh encloses no volume ({total:.3g} mm^3) after welding.",
            code="degenerate_mesh",
        )
    threshold = params.min_island_volume_fraction * total
    kept = [b for b in bodies if b.volume_mm3 >= threshold]
    dropped = [b for b in bodies if b.volume_mm3 < threshold]
    mesh, kept_shells = _subset(cleaned, shells, threshold)
    warnings = [] if voxels is None else [_voxel_warning(voxels)]
    if any(b.intersects_other for b in kept):
        warnings.append("some shells of the mesh cross each other (self-intersecting input); "
                        "they are kept as separate overlapping bodies")
    if dropped:
        warnings.append(
            f"dropped {len(dropped)} island(s) below {params.min_island_volume_fraction:.3%} "
            f"of the volume ({sum(b.volume_mm3 for b in dropped):.4g} mm^3 in all)"
        )
    # the welded mesh's counts when nothing was dropped since (the common case): one
    # edge pass per ingest, not two
    edges = welded_edges if nothing_dropped and mesh is cleaned else edge_stats(mesh.faces)
    report = {
        "format": extension(filename) or "stl",
        "units": Units(params.units).value,
        "scale_to_mm": scale,
        "n_triangles_file": n_file,
        "n_vertices": mesh.n_vertices,
        "n_faces": mesh.n_faces,
        "n_degenerate_faces_dropped": n_degenerate,
        "n_duplicate_faces_dropped": n_duplicate,
        "n_bodies_input": len(bodies),
        "n_bodies": len(kept),
        "n_cavities": int(sum(len(b.cavities) for b in kept)),
        "islands_dropped": {
            "count": len(dropped),
            "volume_mm3": float(sum(b.volume_mm3 for b in dropped)),
            "volume_pct": float(100.0 * sum(b.volume_mm3 for b in dropped) / total),
        },
        "volume_mm3": float(sum(b.volume_mm3 for b in kept)),
        "edges": {"n_boundary": edges.n_boundary, "n_nonmanifold": edges.n_nonmanifold,
                  "n_misoriented": edges.n_misoriented, "watertight": edges.is_closed},
        "bbox_mm": mesh.bbox.tolist(),
        "voxel_rebuild": voxels.as_dict() if voxels is not None else None,
        "warnings": warnings,
    }
    kept_bodies = tuple(kept_shells.bodies())
    return IngestResult(mesh=mesh, raw_mesh=cleaned, bodies=kept_bodies, report=report)


def load_triangles(
    data: bytes | memoryview, filename: str, *, max_triangles: int = MAX_TRIANGLES_DEFAULT
) -> np.ndarray:
    """(m, 3, 3) float64 triangle corners (file units) from STL/OBJ/PLY/OFF/3MF bytes."""
    ext = extension(filename)
    if ext not in TRIMESH_FORMATS:
        return read_stl(data, max_triangles=max_triangles)
    return read_trimesh_format(data, ext, max_triangles=max_triangles)


def drop_bad_faces(mesh: Mesh) -> tuple[Mesh, int, int]:
    """Remove degenerate faces (repeated index or area below tolerance) and duplicates.

    Returns (cleaned mesh with unreferenced vertices removed, n_degenerate, n_duplicate).
    Duplicates are faces over the same three vertices regardless of winding; the
    first occurrence is kept. A mesh with nothing to remove is returned as it is.
    """
    m = mesh.n_faces
    keep = np.empty(m, dtype=bool)
    n_degenerate, n_duplicate, n_unused = bad_faces(
        frozen(mesh.vertices, np.float64), frozen(mesh.faces, np.int64),
        float(DEGENERATE_AREA_MM2), keep, np.empty(m, np.int64), np.empty(m, np.int64),
        np.empty(mesh.n_vertices + 1, np.int64), np.empty((m, 2), np.int64))
    if n_degenerate == n_duplicate == n_unused == 0:
        return mesh, 0, 0
    return compact(mesh.vertices, mesh.faces, keep=keep), int(n_degenerate), int(n_duplicate)


def _subset(mesh: Mesh, shells: Shells, threshold_mm3: float) -> tuple[Mesh, Shells]:
    """The mesh of the bodies of at least ``threshold_mm3`` and its shells (the mesh
    itself when every body stays, or none would)."""
    groups = [g for g, b in zip(shells.body_shells(), shells.bodies(), strict=True)
              if b.volume_mm3 >= threshold_mm3]
    kept = sorted(k for g in groups for k in g)
    if not kept or len(kept) == len(shells.faces):
        return mesh, shells
    in_kept = np.zeros(mesh.n_faces, dtype=bool)
    for k in kept:
        in_kept[shells.faces[k]] = True
    return compact(mesh.vertices, mesh.faces, keep=in_kept), shells.subset(kept)


def _voxel_warning(voxels: VoxelRebuild) -> str:
    cell = " x ".join(f"{c:.4g}" for c in voxels.cell_mm)
    text = (f"the input is a soup of voxel faces ({cell} mm cells, not a closed oriented "
            f"surface): rebuilt as the boundary of its {voxels.n_cells} cells, orientation "
            "taken from the cells")
    if voxels.n_internal_faces:
        text += f", {voxels.n_internal_faces} faces between two solid cells dropped"
    if voxels.n_edge_contacts:
        share = 100.0 * voxels.filler_volume_mm3 / max(voxels.volume_mm3, 1e-30)
        text += (f"; {voxels.n_edge_contacts} cell edges where cells touched only along the "
                 f"edge welded with quarter-cell fillers (+{voxels.filler_volume_mm3:.4g} "
                 f"mm^3, {share:.2f} % of the volume)")
    return text
