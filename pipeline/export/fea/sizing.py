"""Tet sizing: local wall thickness and the FEA element (tet) size it implies.

:func:`fea_sizing` is what the export stage calls (report.json's ``thickness`` and
``fea_sizing`` sections). Without the medial axis, thickness is estimated by casting
a ray from surface points along the inward normal and taking the distance to the
first surface it meets (the "shape diameter" idea, Shapira, Shamir & Cohen-Or 2008,
with one ray). With medial radii ``r`` the thickness is ``2 r``. The tet size is the
thin-wall thickness (a low percentile, robust to rays through staircase corners)
divided by the number of elements wanted through it, raised if that would exceed
the tet budget.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh, triangle_normals
from pipeline.tolerances import (
    FEA_ELEMENT_SIZE_FRACTION,
    FEA_ELEMENTS_THROUGH_WALL,
    FEA_MAX_TETS,
    FEA_TET_VOLUME_FRACTION,
    FEA_THICKNESS_SAMPLES,
    FEA_THIN_WALL_PERCENTILE,
)

__all__ = ["fea_sizing", "ray_thickness_mm", "thickness_summary", "fea_element_size",
           "default_element_size_mm"]

_MAX_PAIR_TESTS = 40_000_000
_CHUNK = 256


def ray_thickness_mm(mesh: Mesh, *, n_samples: int = FEA_THICKNESS_SAMPLES,
                     rng: np.random.Generator | None = None) -> np.ndarray:
    """(s,) inward-ray wall thickness (mm) at up to ``n_samples`` face centroids.

    ``mesh`` must be closed and outward-wound. Rays that leave without a hit are dropped.
    """
    rng = rng or np.random.default_rng(0)
    tris = mesh.triangles
    n_faces = len(tris)
    n = int(min(n_samples, n_faces, max(1, _MAX_PAIR_TESTS // max(n_faces, 1))))
    pick = rng.choice(n_faces, size=n, replace=False) if n < n_faces else np.arange(n_faces)
    origins = tris[pick].mean(axis=1)
    dirs = -triangle_normals(tris[pick])
    out = np.full(n, np.inf)
    for start in range(0, n, _CHUNK):
        sl = slice(start, start + _CHUNK)
        out[sl] = _first_hit(origins[sl], dirs[sl], tris, pick[sl])
    return out[np.isfinite(out)]


def _first_hit(orig: np.ndarray, dirs: np.ndarray, tris: np.ndarray,
               own: np.ndarray) -> np.ndarray:
    """Möller–Trumbore: nearest positive hit distance per ray, own face excluded."""
    e1 = tris[:, 1] - tris[:, 0]
    e2 = tris[:, 2] - tris[:, 0]
    p = np.cross(dirs[:, None, :], e2[None, :, :])
    det = np.einsum("fk,rfk->rf", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = orig[:, None, :] - tris[None, :, 0]
    u = np.einsum("rfk,rfk->rf", s, p) * inv
    q = np.cross(s, e1[None, :, :])
    v = np.einsum("rk,rfk->rf", dirs, q) * inv
    t = np.einsum("fk,rfk->rf", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    hit[np.arange(len(own)), own] = False
    return np.where(hit, t, np.inf).min(axis=1)


def thickness_summary(thickness_mm: np.ndarray, *, source: str,
                      bins: int = 12) -> dict[str, Any]:
    """Percentiles and a histogram (mm) of thickness samples, for report.json."""
    t = np.asarray(thickness_mm, dtype=np.float64)
    if t.size == 0:
        return {"source": source, "n_samples": 0}
    counts, edges = np.histogram(t, bins=bins, range=(0.0, float(np.percentile(t, 99))))
    return {"source": source, "n_samples": int(t.size),
            "min_mm": float(t.min()), "p05_mm": float(np.percentile(t, 5)),
            "median_mm": float(np.median(t)), "p95_mm": float(np.percentile(t, 95)),
            "max_mm": float(t.max()),
            "histogram": {"edges_mm": edges.tolist(), "counts": counts.tolist()}}


def default_element_size_mm(mesh: Mesh) -> float:
    """Tet size from the part alone: ``FEA_ELEMENT_SIZE_FRACTION`` × bbox diagonal (mm)."""
    return FEA_ELEMENT_SIZE_FRACTION * mesh.bbox_diagonal_mm


def fea_element_size(mesh: Mesh, thickness_mm: np.ndarray,
                     user_size_mm: float | None = None) -> dict[str, Any]:
    """Tet size (mm) and why: the user's, else thin wall / elements-through-wall.

    The wall-based size is capped above at the old default (a fraction of the bbox
    diagonal) and raised if the tet budget would be exceeded (a warning says so).
    """
    if user_size_mm is not None:
        return {"element_size_mm": float(user_size_mm), "basis": "user", "warnings": []}
    default = default_element_size_mm(mesh)
    t = np.asarray(thickness_mm)
    if t.size == 0:
        return {"element_size_mm": default, "basis": "bbox_diagonal",
                "warnings": ["no thickness estimate; tet size from the bbox diagonal"]}
    wall = float(np.percentile(t, FEA_THIN_WALL_PERCENTILE))
    size = min(wall / FEA_ELEMENTS_THROUGH_WALL, default)
    budget = (abs(mesh.volume_mm3) / (FEA_TET_VOLUME_FRACTION * FEA_MAX_TETS)) ** (1.0 / 3.0)
    out: dict[str, Any] = {"thin_wall_mm": wall, "basis": "thickness", "warnings": []}
    if size < budget:
        out["warnings"].append(
            f"{FEA_ELEMENTS_THROUGH_WALL} elements through the {wall:.2f} mm thin wall would "
            f"need more than {FEA_MAX_TETS} tetrahedra; tet size raised to {budget:.2f} mm")
        size, out["basis"] = budget, "tet_budget"
    out["element_size_mm"] = size
    return out


def fea_sizing(prepared: Mesh, user_size_mm: float | None, *,
               medial_radii: np.ndarray | None = None) -> dict[str, Any]:
    """Thickness statistics and the tet size they imply: ``{"thickness", "sizing"}``.

    The tet size comes from the inward-ray thickness of the prepared surface: the
    medial balls' 2 r has a long tail of tiny radii at convex edges and corners (a
    20 x 10 x 5 mm box gave p05 = 0.22 mm), which would size every part by its
    corners. The reported thickness histogram is the medial one when it exists.
    """
    rays = ray_thickness_mm(prepared)
    if medial_radii is not None and len(medial_radii):
        thickness = thickness_summary(2.0 * np.asarray(medial_radii, np.float64),
                                      source="medial_2r")
    else:
        thickness = thickness_summary(rays, source="inward_ray")
    sizing = fea_element_size(prepared, rays, user_size_mm)
    sizing["thickness_p05_inward_ray_mm"] = thickness_summary(rays, source="inward_ray").get(
        "p05_mm")
    return {"thickness": thickness, "sizing": sizing}
