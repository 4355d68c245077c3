"""ingest → prepare → medial, without reconstruction (the ``to2cad medial`` command)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from ..errors import PipelineError, ReconstructionFailed
from ..ingest import ingest
from ..params import ReconstructParams
from ..prepare import prepare
from ..progress import reraise_if_host
from .stage import SKELETON_PLY, run_medial

__all__ = ["MedialOnly", "medial_only"]


@dataclass(frozen=True)
class MedialOnly:
    """skeleton_ply : the PLY bytes; summary : medial.json (n_points, seconds_mat,
    per-stage seconds, the medial report)."""

    skeleton_ply: bytes
    summary: dict[str, Any]


def medial_only(data: bytes, filename: str, params_kwargs: dict[str, Any]) -> MedialOnly:
    """Run the first stages and the MAT on STL ``data``; pipeline errors propagate."""
    params = ReconstructParams(**params_kwargs)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        ingested = ingest(data, filename, params)
        seconds["ingest"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        prepared = prepare(ingested.mesh, params.target_faces)
        seconds["prepare"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        stage = run_medial(prepared.reference, params.mat_method)
        seconds["medial"] = time.perf_counter() - t2
    except PipelineError:
        raise
    except Exception as exc:
        reraise_if_host(exc)
        raise ReconstructionFailed(f"The medial computation failed unexpectedly: "
                                   f"{type(exc).__name__}: {str(exc)[:300]}") from exc
    report = stage.report
    summary = {
        "input": filename,
        "mat_method": params.mat_method.value,
        "n_points": report["n_points"],
        "seconds_mat": report["seconds_mat"],
        "stages": {name: {"seconds": s} for name, s in seconds.items()},
        "medial": {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                   for k, v in report.items()},
    }
    return MedialOnly(skeleton_ply=stage.artifacts[SKELETON_PLY], summary=summary)
