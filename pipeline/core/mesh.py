"""The pipeline's triangle mesh: a frozen, read-only pair of arrays."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Mesh", "triangle_areas", "triangle_normals", "signed_volume"]


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh in millimetres.

    Attributes
    ----------
    vertices : (n, 3) float64
        Vertex positions, mm. Read-only.
    faces : (m, 3) int64
        Vertex indices per triangle, counter-clockwise seen from outside. Read-only.

    The constructor copies the arrays only when their dtype/layout differs and
    always marks the stored arrays read-only, so a Mesh never changes.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        # Wrong shapes, dtypes or indices are the caller's bug, not the user's input:
        # stages check what the user gave them (ingest's load_triangles) before building.
        vertices = _as_array(self.vertices, "vertices", np.float64)
        faces = _as_array(self.faces, "faces", np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (n, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"faces must be (m, 3), got {faces.shape}")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError("faces reference vertices that do not exist")
        if vertices is self.vertices:
            vertices = vertices.copy()
        if faces is self.faces:
            faces = faces.copy()
        vertices.flags.writeable = False
        faces.flags.writeable = False
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)

    @classmethod
    def from_triangles(cls, triangles: np.ndarray) -> Mesh:
        """Unwelded mesh from (m, 3, 3) corners: 3m vertices, faces = arange."""
        tris = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
        return cls(tris.reshape(-1, 3), np.arange(3 * len(tris), dtype=np.int64).reshape(-1, 3))

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @cached_property
    def triangles(self) -> np.ndarray:
        """(m, 3, 3) float64 corners, read-only."""
        tris = self.vertices[self.faces]
        tris.flags.writeable = False
        return tris

    @cached_property
    def bbox(self) -> np.ndarray:
        """(2, 3) float64 [min, max] corners, mm."""
        box = np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])
        box.flags.writeable = False
        return box

    @property
    def bbox_diagonal_mm(self) -> float:
        return float(np.linalg.norm(self.bbox[1] - self.bbox[0]))

    @property
    def edge_lengths(self) -> np.ndarray:
        """(m, 3) float64 length of each face's edge from corner k - 1 to corner k, mm
        (computed on each call, not kept)."""
        tris = self.triangles
        return np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2)

    @property
    def median_edge_mm(self) -> float:
        """Median edge length (each edge counted once per face using it), mm."""
        return float(np.median(self.edge_lengths))

    @cached_property
    def area_mm2(self) -> float:
        return float(triangle_areas(self.triangles).sum())

    @cached_property
    def volume_mm3(self) -> float:
        """Signed enclosed volume (divergence theorem); positive when outward-oriented."""
        return signed_volume(self.triangles)

    def to_trimesh(self):  # noqa: ANN201 - trimesh is imported lazily
        """A ``trimesh.Trimesh`` copy (process=False, nothing merged)."""
        import trimesh

        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)


def _as_array(value: object, name: str, dtype: type) -> np.ndarray:
    """``value`` as a C-contiguous ``dtype`` array. TypeError for a non-numeric dtype, and
    for float indices that are not whole numbers (casting would silently truncate them)."""
    array = np.asarray(value)
    if array.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be numeric, got dtype {array.dtype}")
    if (np.issubdtype(dtype, np.integer) and array.dtype.kind == "f"
            and not np.array_equal(array, np.trunc(array))):
        raise TypeError(f"{name} must be integer indices, got non-integral {array.dtype}")
    return np.ascontiguousarray(array, dtype=dtype)


def triangle_areas(triangles: np.ndarray) -> np.ndarray:
    """(m,) areas in mm^2 of (m, 3, 3) triangles."""
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    return 0.5 * np.linalg.norm(cross, axis=1)


def triangle_normals(triangles: np.ndarray) -> np.ndarray:
    """(m, 3) unit normals of (m, 3, 3) triangles, by the right-hand rule over their
    corners (zero for a degenerate triangle)."""
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    return cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)[:, None]


def signed_volume(triangles: np.ndarray) -> float:
    """Signed volume (mm^3) enclosed by (m, 3, 3) triangles; exact for closed meshes.

    Summed about the mean corner (reduces cancellation far from 0), compensated
    (Neumaier), in a compiled loop (:mod:`pipeline.core.meshkernels`).
    """
    if len(triangles) == 0:
        return 0.0
    from pipeline.core.meshkernels import frozen, triangles_volume  # numba: loaded on use

    return float(triangles_volume(frozen(triangles, np.float64).reshape(-1, 3, 3)))
