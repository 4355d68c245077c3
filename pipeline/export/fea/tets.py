"""Tetrahedral-mesh helpers shared by the FEA files and the stiffness check.

tets : (k, 4) int64 corner node indices (or (k, 10), of which the first four are
the corners); nodes : (n, 3) float64, mm. Pure numpy, no mesher.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.unique import unique_int_rows

__all__ = ["TET_FACES", "tet_boundary_faces", "skin_triangles", "sicn_histogram"]

#: the face opposite corner i of a tet, wound outward when the tet is positively oriented
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])


def tet_boundary_faces(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faces that belong to one tet only.

    Returns
    -------
    faces : (f, 3) int64 corner nodes, wound as :data:`TET_FACES` (outward for
        positively oriented tets), in the order of the tets.
    owners : (f,) int64 the row of ``tets`` each face belongs to.
    """
    faces = np.asarray(tets)[:, :4][:, TET_FACES].reshape(-1, 3)
    _, _, inverse, counts = unique_int_rows(np.sort(faces, axis=1))
    rows = np.flatnonzero(counts[inverse] == 1)
    return faces[rows], rows // 4


def skin_triangles(tets: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(f, 3) outward boundary triangles (corner nodes) of a tet mesh of either orientation."""
    corners = np.array(tets[:, :4])
    a, b, c, d = (nodes[corners[:, i]] for i in range(4))
    neg = np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) < 0
    corners[neg] = corners[neg][:, [0, 2, 1, 3]]
    return tet_boundary_faces(corners)[0]


def sicn_histogram(sicn: np.ndarray, bins: int = 10) -> dict[str, list]:
    """Counts of element SICN quality in ``bins`` equal bins up to 1 (from min(0, min SICN))."""
    lo = min(0.0, float(sicn.min())) if sicn.size else 0.0
    counts, edges = np.histogram(sicn, bins=bins, range=(lo, 1.0))
    return {"edges": [round(float(e), 4) for e in edges], "counts": counts.tolist()}
