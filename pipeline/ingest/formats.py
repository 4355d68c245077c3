"""Mesh files other than STL (OBJ, PLY, OFF, 3MF), read with trimesh.

Chosen by the file name's extension; the checks and limits are those of STL
(:func:`pipeline.ingest.stl.read_stl`): a triangle limit, finite coordinates,
faces that index the vertices. numpy and trimesh only (trimesh imported when a
file is read), so the API can check uploads with it at the door.
"""

from __future__ import annotations

import io
import os

import numpy as np

from pipeline.errors import InvalidInput
from pipeline.progress import reraise_if_host
from pipeline.tolerances import MAX_TRIANGLES_DEFAULT

__all__ = ["TRIMESH_FORMATS", "extension", "read_trimesh_format"]

#: Extensions loaded via trimesh (everything else is treated as STL).
TRIMESH_FORMATS = ("obj", "ply", "off", "3mf")


def extension(filename: str | None) -> str:
    """The lower-case extension without its dot ("" for none)."""
    return os.path.splitext(filename or "")[1].lower().lstrip(".")


def read_trimesh_format(data: bytes | memoryview, ext: str, *,
                        max_triangles: int = MAX_TRIANGLES_DEFAULT) -> np.ndarray:
    """(m, 3, 3) float64 triangle corners (file units) of an OBJ/PLY/OFF/3MF file.

    Raises
    ------
    InvalidInput
        ``empty_file``, ``unsupported_format`` (unreadable, or faces that are not
        triangles over the vertices), ``too_many_triangles``, ``no_triangles``,
        ``non_finite_coordinates``.
    """
    if len(data) == 0:
        raise InvalidInput("The file is empty.", code="empty_file")
    import trimesh

    try:
        loaded = trimesh.load(io.BytesIO(bytes(data)), file_type=ext, process=False,
                              force="mesh")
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
    # checked here, at the door: Mesh treats bad shapes and indices as programming errors
    if (vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3
            or faces.min() < 0 or faces.max() >= len(vertices)):
        raise InvalidInput(
            f"The {ext.upper()} file's faces are not triangles over its vertices.",
            code="unsupported_format",
        )
    if not np.isfinite(vertices).all():
        raise InvalidInput(
            "The mesh has NaN or infinite coordinates.", code="non_finite_coordinates"
        )
    return vertices[faces]
