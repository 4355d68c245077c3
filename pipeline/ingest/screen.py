"""Cheap checks of a parsed triangle soup, numpy only: what can be refused at the door.

The CLI runs them before it imports the pipeline's stages (seconds of numba, OCC and
SciPy imports), so a flat or all-degenerate mesh is refused within a second; the API
can run them beside :func:`pipeline.ingest.stl.read_stl`. The ingest stage checks the
same things again, exactly, after welding (``degenerate_mesh``); these checks only
refuse what the stage would refuse too.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import InvalidInput
from pipeline.tolerances import DEGENERATE_AREA_MM2, MIN_VOLUME_MM3

__all__ = ["SoupScreen", "screen_triangles"]

#: triangles per block (bounds the temporaries to ~100 MB at any triangle count)
_BLOCK = 1_000_000


def screen_triangles(triangles: np.ndarray, *, scale_to_mm: float = 1.0) -> None:
    """Refuse a soup none of whose triangles has an area, or that encloses no volume.

    Parameters
    ----------
    triangles : (m, 3, 3) float
        Corners in file units (what ``read_stl`` returns); not modified.
    scale_to_mm : float
        File unit in mm (the ``units`` parameter).

    Raises
    ------
    InvalidInput
        ``degenerate_mesh`` when every triangle's area is below
        ``DEGENERATE_AREA_MM2``, or when the sum of the unsigned volumes of the
        tetrahedra from the corners' centroid to each triangle — an upper bound of the
        volume any orientation or welding of the soup can enclose — is below
        ``MIN_VOLUME_MM3`` (a flat mesh: every triangle in one plane).
    """
    if triangles.ndim != 3 or triangles.shape[1:] != (3, 3) or len(triangles) == 0:
        raise ValueError("triangles must be a non-empty (m, 3, 3) array")
    screen = SoupScreen(scale_to_mm=scale_to_mm,
                        reference=triangles.reshape(-1, 3).mean(axis=0))
    for start in range(0, len(triangles), _BLOCK):
        screen.add(triangles[start:start + _BLOCK])
    screen.finish()


class SoupScreen:
    """:func:`screen_triangles` over blocks of triangles as they stream in (the API's
    upload check): ``add`` each block, then ``finish`` raises what it would.

    The volume bound holds from any reference point (the signed volume of a closed
    surface does not depend on it, and no sum of signed terms exceeds the sum of their
    sizes); without one the first corner is used, which lies in the plane of a flat
    mesh, so a flat mesh still bounds to zero.
    """

    def __init__(self, *, scale_to_mm: float = 1.0, reference: np.ndarray | None = None
                 ) -> None:
        self.scale_to_mm = scale_to_mm
        self.reference = None if reference is None else np.asarray(reference, np.float64)
        self.largest_area2 = 0.0  # (2 x area)^2 in file units
        self.volume_bound = 0.0  # 6 x volume in file units
        self.n = 0

    def add(self, block: np.ndarray) -> None:
        """``block`` : (k, 3, 3) corners in file units (finite)."""
        if len(block) == 0:
            return
        if self.reference is None:
            self.reference = np.asarray(block[0, 0], dtype=np.float64).copy()
        local = np.asarray(block, dtype=np.float64) - self.reference
        a, b, c = local[:, 0], local[:, 1], local[:, 2]
        normals = np.cross(b - a, c - a)
        self.largest_area2 = max(self.largest_area2,
                                 float(np.einsum("ij,ij->i", normals, normals).max()))
        self.volume_bound += float(np.abs(np.einsum("ij,ij->i", a, np.cross(b, c))).sum())
        self.n += len(block)

    def finish(self) -> None:
        """Raise ``degenerate_mesh`` if what was added can enclose no volume."""
        largest_area_mm2 = 0.5 * np.sqrt(self.largest_area2) * self.scale_to_mm ** 2
        if largest_area_mm2 <= DEGENERATE_AREA_MM2:
            raise InvalidInput(f"Every face of the mesh is degenerate (the largest has an "
                               f"area of {largest_area_mm2:.3g} mm^2).", code="degenerate_mesh")
        bound_mm3 = self.volume_bound / 6.0 * self.scale_to_mm ** 3
        if bound_mm3 <= MIN_VOLUME_MM3:
            raise InvalidInput(f"The mesh encloses no volume (at most {bound_mm3:.3g} mm^3): "
                               "it is flat or collapsed to a point.", code="degenerate_mesh")
