"""The primitives ideal-geometry detection outputs (frozen, JSON-ready)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Cylinder", "Plane"]


@dataclass(frozen=True, eq=False)
class Cylinder:
    """An exact cylinder on the surface, mm.

    name : ``bolt_hole_1`` / ``pin_bore_1`` / ``bore_1`` / ``boss_1``.
    kind : ``hole`` (material outside, normals towards the axis) or ``boss``.
    axis_point : (3,) the axis point at parameter 0; axis_dir : (3,) unit.
    radius_mm : radius. extent_mm : (t0, t1) axial range of the covered faces.
    coverage_deg : arc of the circle the covered faces span.
    faces : (k,) indices of the surface faces it covers. rms_mm : fit residual.
    """

    name: str
    kind: str
    axis_point: np.ndarray
    axis_dir: np.ndarray
    radius_mm: float
    extent_mm: tuple[float, float]
    coverage_deg: float
    faces: np.ndarray
    rms_mm: float
    area_mm2: float
    source: str = "fit"

    @property
    def start(self) -> np.ndarray:
        return self.axis_point + self.extent_mm[0] * self.axis_dir

    @property
    def is_hole(self) -> bool:
        """A hole or a bore (material outside): cut exactly, kept at its diameter."""
        return self.kind in ("hole", "bore")

    def report(self) -> dict[str, Any]:
        return {"name": self.name, "type": "cylinder", "kind": self.kind,
                "axis_point_mm": _r(self.start), "axis_dir": _r(self.axis_dir, 6),
                "radius_mm": round(self.radius_mm, 4), "diameter_mm": round(2 * self.radius_mm, 4),
                "length_mm": round(self.extent_mm[1] - self.extent_mm[0], 3),
                "coverage_deg": round(self.coverage_deg, 1), "area_mm2": round(self.area_mm2, 2),
                "rms_mm": round(self.rms_mm, 4), "n_faces": int(len(self.faces)),
                "source": self.source}


@dataclass(frozen=True, eq=False)
class Plane:
    """An exact plane region, mm.

    name : ``flange_1``. point : (3,) on the plane; normal : (3,) unit, outward.
    outline : (n, 3) convex outline of the covered faces on the plane.
    faces : (k,) surface face indices covered.
    """

    name: str
    point: np.ndarray
    normal: np.ndarray
    outline: np.ndarray
    faces: np.ndarray
    rms_mm: float
    area_mm2: float
    source: str = "fit"

    def report(self) -> dict[str, Any]:
        return {"name": self.name, "type": "plane", "point_mm": _r(self.point),
                "normal": _r(self.normal, 6), "outline_mm": [_r(p) for p in self.outline],
                "area_mm2": round(self.area_mm2, 2), "rms_mm": round(self.rms_mm, 4),
                "n_faces": int(len(self.faces)), "source": self.source}


def _r(v: np.ndarray, nd: int = 4) -> list[float]:
    return [round(float(x), nd) for x in v]
