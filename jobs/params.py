"""The request-parameter schema of a reconstruction job (HTTP ``params`` part, CLI flags).

It mirrors ``pipeline.params.ReconstructParams`` field by field without
importing the pipeline (the API must not); the worker maps it across with
:meth:`JobParams.pipeline_kwargs`. Unknown fields are refused, so a typo is a
422 rather than a silently ignored option.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from jobs.safejson import UnsafeJson, loads


class StrategyName(StrEnum):
    AUTO = "auto"
    FACETED = "faceted"
    POLYGONAL = "polygonal"
    ANALYTICAL = "analytical"


class UnitName(StrEnum):
    MM = "mm"
    M = "m"
    IN = "in"


class MatMethodName(StrEnum):
    SHRINKING_BALL = "shrinking_ball"
    VORONOI_POLES = "voronoi_poles"


class JobParams(BaseModel):
    """Options of one reconstruction; defaults equal the pipeline's defaults."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    strategy: StrategyName = Field(
        default=StrategyName.AUTO,
        description="auto: analytical, then polygonal, then faceted, the first whose result "
                    "passes every quality gate; or one strategy alone")
    units: UnitName = Field(default=UnitName.MM, description="units of the uploaded meshes "
                                                             "(results are in mm)")
    thickness_scale: float = Field(
        default=1.0, ge=0.1, le=10.0, allow_inf_nan=False,
        description="scales every medial radius (wall thickness) before reconstruction, "
                    "e.g. 1.25 for walls +25 %")
    # below ~100 triangles a decimated TO result is no longer the part (the pipeline
    # itself takes 4 and up); the CLI's --target-faces takes this range too
    target_faces: int = Field(
        default=3000, ge=100, le=2_000_000, strict=True,
        description="triangles the input is decimated to before the medial axis")
    min_island_volume_fraction: float = Field(
        default=0.005, ge=0.0, lt=1.0, allow_inf_nan=False,
        description="bodies below this share of the total volume are dropped (reported)")
    fea_order: int = Field(default=1, ge=1, le=2, strict=True,
                           description="element order of the FEA mesh (1: linear, 2: "
                                       "quadratic tetrahedra)")
    fea_element_size_mm: float | None = Field(
        default=None, gt=0.0, le=10_000.0, allow_inf_nan=False,
        description="target tetrahedron size; null: from the thinnest wall (two elements "
                    "through it), within the tetrahedron budget")
    mat_method: MatMethodName = Field(
        default=MatMethodName.SHRINKING_BALL,
        description="how medial balls are found: shrinking balls or the Voronoi diagram's "
                    "inner poles")

    def pipeline_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``pipeline.params.ReconstructParams``."""
        return self.model_dump(mode="json")


class InvalidParams(ValueError):
    """``params`` could not be parsed or validated; ``details`` lists the field errors."""

    def __init__(self, message: str, details: list[dict[str, Any]]) -> None:
        super().__init__(message)
        self.message = message
        self.details = details


def parse_params(raw: str | bytes | None) -> JobParams:
    """Parse the JSON text of the ``params`` part (absent or blank: defaults)."""
    if raw is None or not raw.strip():
        return JobParams()
    try:
        data = loads(raw)
    except UnsafeJson as exc:
        raise InvalidParams(f"params is refused: {exc}.", [{"loc": [], "msg": str(exc)}]) from exc
    if not isinstance(data, dict):
        raise InvalidParams("params must be a JSON object.", [{"loc": [], "msg": "not an object"}])
    return validate_params(data)


def validate_params(data: dict[str, Any]) -> JobParams:
    try:
        return JobParams.model_validate(data)
    except ValidationError as exc:
        details = [
            {"loc": [str(p) for p in err["loc"]], "msg": err["msg"], "type": err["type"]}
            for err in exc.errors()
        ]
        fields = ", ".join(".".join(d["loc"]) or "(root)" for d in details)
        raise InvalidParams(f"Invalid params: {fields}.", details) from exc
