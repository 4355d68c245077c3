"""Stage — verify: assemble report.json from the stage reports.

The contract fields (``strategy``, ``valid_solid``, ``n_faces``, ``volume_mm3``,
``input_volume_mm3``, ``volume_deviation_pct``, ``distance``, ``stages``,
``warnings``, ``versions``) are always present; the rest is extra detail.
All lengths are mm, volumes mm^3.
"""

from __future__ import annotations

import json
import math
from importlib import metadata
from typing import Any

import numpy as np

from pipeline.export.stage import ExportResult
from pipeline.ingest.stage import IngestResult
from pipeline.params import ReconstructParams
from pipeline.prepare import PrepareResult
from pipeline.reconstruct.stage import Reconstruction

__all__ = ["build_report", "report_json", "versions"]

REPORT_SCHEMA_VERSION = 1


def build_report(
    params: ReconstructParams,
    ingested: IngestResult,
    prepared: PrepareResult,
    recon: Reconstruction,
    exported: ExportResult,
    stages: dict[str, dict[str, float]],
    *,
    medial: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
    extra_warnings: list[str] | None = None,
    compared_against: str | None = None,
) -> dict[str, Any]:
    """The report dict (JSON-ready) of one pipeline run (``medial``: the medial stage's
    report, see :func:`pipeline.medial.stage.run_medial`).

    ``prepared.reference`` is what the volume deviation is taken against: the input,
    the repaired input, or with ``thickness_scale`` != 1 the thickness-scaled shape
    (``compared_against`` then names it, e.g. ``"thickness_scaled_input"``).
    """
    input_volume = abs(prepared.reference.volume_mm3)
    volume = recon.check.volume_mm3
    warnings = [
        *ingested.report.get("warnings", []),
        *prepared.report.get("warnings", []),
        *recon.report.get("warnings", []),
        *exported.report.get("fea", {}).get("warnings", []),
        *(extra_warnings or []),
        *(medial or {}).get("warnings", []),
    ]
    bbox = ingested.mesh.bbox
    report = {
        "schema_version": REPORT_SCHEMA_VERSION,
        "strategy": recon.strategy.value,
        "valid_solid": bool(recon.check.valid and recon.check.closed
                            and recon.check.n_solids == len(prepared.bodies)),
        "n_faces": recon.check.n_faces,
        "faces_by_type": dict(recon.check.faces_by_type),
        "n_solids": recon.check.n_solids,
        "volume_mm3": volume,
        "input_volume_mm3": input_volume,
        "compared_against": compared_against or (
            "input" if prepared.report.get("input_closed", True) else "repaired_input"),
        "volume_deviation_pct": 100.0 * (volume - input_volume) / input_volume,
        "distance": dict(recon.distance),
        "bbox_mm": {"min": bbox[0].tolist(), "max": bbox[1].tolist(),
                    "diagonal": ingested.mesh.bbox_diagonal_mm},
        "islands_dropped": ingested.report["islands_dropped"],
        "attempts": recon.report.get("attempts", []),
        "gates": recon.report.get("gates", []),
        "fea": exported.report.get("fea", {}),
        "medial": medial if medial is not None else {},
        "params": params.to_dict(),
        "stage_reports": {
            "ingest": _without(ingested.report, "warnings"),
            "prepare": _without(prepared.report, "warnings"),
            "reconstruct": _without(recon.report, "warnings", "attempts", "gates"),
        },
        "stages": stages,
        "warnings": warnings,
        "versions": versions(),
        **(extra or {}),
    }
    return _jsonable(report)


def report_json(report: dict[str, Any]) -> bytes:
    """UTF-8 JSON bytes (indented, keys in insertion order, no NaN)."""
    return json.dumps(report, indent=2, allow_nan=False).encode("utf-8") + b"\n"


def versions() -> dict[str, str]:
    """Versions of the libraries that shape the result."""
    out: dict[str, str] = {}
    for label, dist in (("to2cad", "to2cad"), ("numpy", "numpy"), ("scipy", "scipy"),
                        ("trimesh", "trimesh"), ("pymeshlab", "pymeshlab"),
                        ("OCP", "cadquery-ocp"), ("gmsh", "gmsh"), ("meshio", "meshio"),
                        ("scikit-fem", "scikit-fem"), ("pyamg", "pyamg")):
        try:
            out[label] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[label] = "unknown"
    out["OCCT"] = _occt_version()
    return out


def _occt_version() -> str:
    """OCCT version behind OCP (cadquery-ocp X.Y.Z.* wraps OCCT X.Y.Z)."""
    try:
        import OCP

        parts = str(OCP.__version__).split(".")
    except Exception:
        return "unknown"
    return ".".join(parts[:3])


def _without(d: dict[str, Any], *keys: str) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k not in keys}


def _jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays and non-finite floats to plain JSON values."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
