"""Reconstruction parameters (the request's geometry options), validated on creation."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from enum import StrEnum
from typing import Any

from pipeline.errors import InvalidInput

__all__ = ["Strategy", "Units", "MatMethod", "ReconstructParams", "UNIT_TO_MM"]


class Strategy(StrEnum):
    """Reconstruction strategy; ``auto`` tries the implemented ones in order."""

    AUTO = "auto"
    FACETED = "faceted"
    POLYGONAL = "polygonal"
    ANALYTICAL = "analytical"


class Units(StrEnum):
    """Length unit of the input mesh; everything downstream is in mm."""

    MM = "mm"
    M = "m"
    IN = "in"


class MatMethod(StrEnum):
    """How the medial axis transform's balls are computed (DESIGN §3.3)."""

    SHRINKING_BALL = "shrinking_ball"
    VORONOI_POLES = "voronoi_poles"


#: Scale factor from each input unit to millimetres.
UNIT_TO_MM: dict[Units, float] = {Units.MM: 1.0, Units.M: 1000.0, Units.IN: 25.4}


@dataclass(frozen=True)
class ReconstructParams:
    """Geometry options of one job.

    Attributes
    ----------
    strategy : Strategy
    units : Units
        Unit of the input coordinates (converted to mm at ingest).
    thickness_scale : float in [0.1, 10]
        Scale of the local member thickness: the medial radii are multiplied by it and
        the part rebuilt from them (pipeline.reconstruct.thicken); 1.0 keeps the input.
    target_faces : int
        Triangle count the faceted strategy decimates to (>= 4).
    min_island_volume_fraction : float in [0, 1)
        Bodies with less than this fraction of the total volume are dropped.
    fea_order : int
        1 (linear tets) or 2 (quadratic, with fallback to linear if any inverts).
    fea_element_size_mm : float or None
        Target tet size in mm; None chooses it from the part's bbox diagonal.
    mat_method : MatMethod
        Medial axis by the compiled shrinking ball (default) or by Voronoi poles.
    """

    strategy: Strategy = Strategy.AUTO
    units: Units = Units.MM
    thickness_scale: float = 1.0
    target_faces: int = 3000
    min_island_volume_fraction: float = 0.005
    fea_order: int = 1
    fea_element_size_mm: float | None = None
    mat_method: MatMethod = MatMethod.SHRINKING_BALL

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "strategy", Strategy(self.strategy))
        except ValueError:
            raise _bad(f"strategy must be one of {[s.value for s in Strategy]}") from None
        try:
            object.__setattr__(self, "units", Units(self.units))
        except ValueError:
            raise _bad(f"units must be one of {[u.value for u in Units]}") from None
        if not _is_real(self.thickness_scale) or not 0.1 <= self.thickness_scale <= 10.0:
            raise _bad("thickness_scale must be a number in [0.1, 10]")
        if isinstance(self.target_faces, bool) or not isinstance(self.target_faces, int):
            raise _bad("target_faces must be an integer")
        if not 4 <= self.target_faces <= 2_000_000:
            raise _bad("target_faces must be in [4, 2000000]")
        frac = self.min_island_volume_fraction
        if not _is_real(frac) or not 0.0 <= frac < 1.0:
            raise _bad("min_island_volume_fraction must be in [0, 1)")
        if isinstance(self.fea_order, bool) or self.fea_order not in (1, 2):
            raise _bad("fea_order must be 1 or 2")
        try:
            object.__setattr__(self, "mat_method", MatMethod(self.mat_method))
        except ValueError:
            raise _bad(f"mat_method must be one of {[m.value for m in MatMethod]}") from None
        size = self.fea_element_size_mm
        if size is not None and (not _is_real(size) or size <= 0):
            raise _bad("fea_element_size_mm must be a positive number or null")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (enums as their string values)."""
        d = asdict(self)
        d["strategy"] = self.strategy.value
        d["units"] = self.units.value
        d["mat_method"] = self.mat_method.value
        return d


def _is_real(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _bad(message: str) -> InvalidInput:
    return InvalidInput(message, code="invalid_params")
