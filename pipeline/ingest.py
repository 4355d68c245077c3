"""Stage 1 — ingest: bytes → welded, validated mesh in mm, tiny islands dropped.

Binary/ASCII STL go through :func:`pipeline.stl.read_stl` (numpy only); OBJ,
PLY, OFF and 3MF are loaded with trimesh, chosen by the file name's extension.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InvalidInput
from .mesh import Mesh, triangle_areas
from .params import UNIT_TO_MM, ReconstructParams, Units
from .progress import reraise_if_host
from .stl import read_stl
from .tolerances import (
    DEGENERATE_AREA_MM2,
    MAX_TRIANGLES_DEFAULT,
    MIN_VOLUME_MM3,
    WELD_TOLERANCE_MM,
)
from .topology import Body, edge_stats, split_bodies

__all__ = ["IngestResult", "ingest", "load_triangles", "weld", "drop_bad_faces", "TRIMESH_FORMATS"]

#: Extensions loaded via trimesh (everything else is treated as STL).
TRIMESH_FORMATS = ("obj", "ply", "off", "3mf")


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
        triangles = triangles * scale
    n_file = int(len(triangles))
    welded = weld(triangles)
    cleaned, n_degenerate, n_duplicate = drop_bad_faces(welded)
    if cleaned.n_faces == 0:
        raise InvalidInput("Every face of the mesh is degenerate.", code="degenerate_mesh")
    bodies = split_bodies(cleaned)
    total = float(sum(b.volume_mm3 for b in bodies))
    if total <= MIN_VOLUME_MM3:
        raise InvalidInput(
            f"The mesh encloses no volume ({total:.3g} mm^3) after welding.",
            code="degenerate_mesh",
        )
    threshold = params.min_island_volume_fraction * total
    kept = [b for b in bodies if b.volume_mm3 >= threshold]
    dropped = [b for b in bodies if b.volume_mm3 < threshold]
    mesh = _subset(cleaned, kept)
    warnings = []
    if any(b.intersects_other for b in kept):
        warnings.append("some shells of the mesh cross each other (self-intersecting input); "
                        "they are kept as separate overlapping bodies")
    if dropped:
        warnings.append(
            f"dropped {len(dropped)} island(s) below {params.min_island_volume_fraction:.3%} "
            f"of the volume ({sum(b.volume_mm3 for b in dropped):.4g} mm^3 in all)"
        )
    edges = edge_stats(mesh.faces)
    report = {
        "format": _extension(filename) or "stl",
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
        "warnings": warnings,
    }
    kept_bodies = tuple(split_bodies(mesh))
    return IngestResult(mesh=mesh, raw_mesh=cleaned, bodies=kept_bodies, report=report)


def load_triangles(
    data: bytes | memoryview, filename: str, *, max_triangles: int = MAX_TRIANGLES_DEFAULT
) -> np.ndarray:
    """(m, 3, 3) float64 triangle corners (file units) from STL/OBJ/PLY/OFF/3MF bytes."""
    ext = _extension(filename)
    if ext not in TRIMESH_FORMATS:
        return read_stl(data, max_triangles=max_triangles)
    if len(data) == 0:
        raise InvalidInput("The file is empty.", code="empty_file")
    import trimesh

    try:
        loaded = trimesh.load(
            io.BytesIO(bytes(data)), file_type=ext, process=False, force="mesh"
        )
        vertices = np.asarray(loaded.vertices, dtype=np.float64)  # type: ignore[attr-defined]
        faces = np.asarray(loaded.faces, dtype=np.int64)  # type: ignore[attr-defined]
    except Exception as exc:  # trimesh raises many types for bad files
        reraise_if_host(exc)
        raise InvalidInput(
            f"Could not read the file as {ext.upper()}: {exc}", code="unsupported_format"
        ) from None
    if len(faces) > max_triangles:
        raise InvalidInput(
            f"The mesh has {len(faces)} triangles; the limit is {max_triangles}.",
            code="too_many_triangles",
        )
    if len(faces) == 0:
        raise InvalidInput("The mesh contains no triangles.", code="no_triangles")
    if not np.isfinite(vertices).all():
        raise InvalidInput(
            "The mesh has NaN or infinite coordinates.", code="non_finite_coordinates"
        )
    return vertices[faces]


def weld(triangles: np.ndarray, tolerance_mm: float = WELD_TOLERANCE_MM) -> Mesh:
    """Merge corners that coincide after quantisation to ``tolerance_mm``.

    Parameters
    ----------
    triangles : (m, 3, 3) float, mm
    tolerance_mm : quantisation step; corners in the same cell become one vertex.

    Returns
    -------
    Mesh with the first corner of each cell as the vertex position.
    """
    corners = np.asarray(triangles, dtype=np.float64).reshape(-1, 3)
    quantised = np.round(corners / tolerance_mm).astype(np.int64)
    order = np.lexsort(quantised.T[::-1])
    sorted_q = quantised[order]
    new_group = np.empty(len(order), dtype=bool)
    new_group[:1] = True
    new_group[1:] = np.any(sorted_q[1:] != sorted_q[:-1], axis=1)
    group = np.cumsum(new_group) - 1
    inverse = np.empty(len(order), dtype=np.int64)
    inverse[order] = group
    vertices = corners[order[new_group]]
    return Mesh(vertices, inverse.reshape(-1, 3))


def drop_bad_faces(mesh: Mesh) -> tuple[Mesh, int, int]:
    """Remove degenerate faces (repeated index or area below tolerance) and duplicates.

    Returns (cleaned mesh with unreferenced vertices removed, n_degenerate, n_duplicate).
    Duplicates are faces over the same three vertices regardless of winding; the
    first occurrence is kept.
    """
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


def compact(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Mesh with only the vertices ``faces`` references, re-indexed in order."""
    used, inverse = np.unique(faces.ravel(), return_inverse=True)
    return Mesh(vertices[used], inverse.reshape(-1, 3))


def _subset(mesh: Mesh, bodies: list[Body]) -> Mesh:
    if not bodies:
        return mesh
    idx = np.concatenate([np.concatenate((b.outer, *b.cavities)) for b in bodies])
    return compact(mesh.vertices, mesh.faces[np.sort(idx)])


def _extension(filename: str) -> str:
    return os.path.splitext(filename or "")[1].lower().lstrip(".")
