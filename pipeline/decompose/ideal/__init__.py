"""Ideal geometry (DESIGN §3.4): regions the optimiser did not touch, as exact primitives.

``detect_ideal_geometry`` finds them (from a non-design / design-space mesh, or
by robust primitive fitting on the prepared surface; :mod:`.detect`,
:mod:`.fit`); ``apply_ideal`` fuses the exact bosses and cuts the exact holes
into a reconstructed solid and names their faces (:mod:`.apply`). With no
primitives both are the identity.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.voxel import HoleCut
from pipeline.decompose.ideal.primitives import Cylinder, Plane
from pipeline.progress import ProgressFn

__all__ = ["IdealGeometry", "detect_ideal_geometry", "apply_ideal", "on_primitives",
           "grown_with_walls", "hole_cuts",
           "Cylinder", "Plane"]


@dataclass(frozen=True)
class IdealGeometry:
    """primitives : the detected primitives (:class:`Cylinder` / :class:`Plane`, each with
    a ``name``); report : the ``ideal_geometry`` section of report.json."""

    primitives: tuple[Any, ...] = ()
    report: dict[str, Any] = field(default_factory=dict)


def detect_ideal_geometry(surface: Mesh, *, design_space: Mesh | None = None,
                          non_design: Mesh | None = None, fit_surface: Mesh | None = None,
                          on_step: ProgressFn | None = None, **options: Any) -> IdealGeometry:
    """Primitives on ``surface`` (the prepared, closed mesh, mm).

    ``fit_surface`` : a decimated copy of a large ``surface`` to fit on
    (``PrepareResult.fit_surface``; without it a large surface is decimated here).

    ``options`` are the keyword arguments of :func:`.detect.detect_primitives`
    (tolerance_mm, angle_deg, min_cylinder_area_mm2, min_plane_area_mm2,
    min_coverage_deg, coincidence_mm, seed; defaults in :mod:`.constants`).
    """
    from pipeline.decompose.ideal.detect import detect_primitives

    primitives, report = detect_primitives(surface, design_space=design_space,
                                           non_design=non_design, fit_surface=fit_surface,
                                           on_step=on_step, **options)
    return IdealGeometry(primitives=primitives, report=report)


def on_primitives(points: np.ndarray, ideal: IdealGeometry) -> np.ndarray:
    """(n,) bool: which points lie on one of the exact holes or bores within
    ``PIN_RMS_FACTOR`` × its fit residual + ``PIN_MIN_MM`` and inside its axial extent.
    A thickness variant keeps these points where they are, so holes keep their
    diameter. Bosses and planes are not pinned: a plate's faces are detected as
    flanges and must still move, and a pinned hub boss made the michell hub's
    thickened spokes run into it (self-intersecting faces)."""
    from pipeline.decompose.ideal import constants as C

    p = np.asarray(points, dtype=np.float64)
    out = np.zeros(len(p), dtype=bool)
    for hole in _holes(ideal):
        tol = C.PIN_RMS_FACTOR * hole.rms_mm + C.PIN_MIN_MM
        rel = p - hole.axis_point
        t = rel @ hole.axis_dir
        radial = np.linalg.norm(rel - t[:, None] * hole.axis_dir, axis=1)
        out |= (np.abs(radial - hole.radius_mm) <= tol) & \
            (t >= hole.extent_mm[0] - tol) & (t <= hole.extent_mm[1] + tol)
    return out


def grown_with_walls(ideal: IdealGeometry, scale: float) -> IdealGeometry:
    """``ideal`` for a shape whose walls grew by ``scale``: every hole and bore keeps its
    radius, its axial extent grown by (s − 1) × half its length at each end (the wall a
    hole runs through thickens along the axis too) + ``PIN_MIN_MM``, so that its exact
    cut runs through the whole grown wall; the other primitives as they are."""
    from pipeline.decompose.ideal import constants as C

    grow_by = max(scale - 1.0, 0.0)
    primitives = []
    for prim in ideal.primitives:
        if isinstance(prim, Cylinder) and prim.is_hole:
            t0, t1 = prim.extent_mm
            grow = grow_by * 0.5 * (t1 - t0) + C.PIN_MIN_MM
            prim = replace(prim, extent_mm=(t0 - grow, t1 + grow))
        primitives.append(prim)
    return IdealGeometry(tuple(primitives), ideal.report)


def hole_cuts(ideal: IdealGeometry) -> tuple[HoleCut, ...]:
    """The exact holes and bores of ``ideal`` as cuts for :mod:`pipeline.core.voxel`."""
    return tuple(HoleCut(c.axis_point, c.axis_dir, c.radius_mm, c.extent_mm)
                 for c in _holes(ideal))


def _holes(ideal: IdealGeometry) -> list[Cylinder]:
    return [c for c in ideal.primitives if isinstance(c, Cylinder) and c.is_hole]


def apply_ideal(shape: Any, ideal: IdealGeometry
                ) -> tuple[Any, dict[str, list[Any]], list[str]]:
    """``shape`` with the primitives fused/cut in, {name: [faces]} of their faces, and a
    warning per primitive that had to be left out."""
    if not ideal.primitives:
        return shape, {}, []
    from pipeline.decompose.ideal.apply import apply_primitives

    return apply_primitives(shape, ideal.primitives)
