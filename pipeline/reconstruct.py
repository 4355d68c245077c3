"""Stage — reconstruct: strategy dispatch over the quality gates of DESIGN §4.

A strategy is a function ``(ReconstructInputs, Judge, progress) -> (Judged, report)``:
it builds one or more candidate solids, has each judged (ideal geometry applied,
STEP written and re-read, gates evaluated; see :mod:`pipeline.gates`) and
returns the candidate it stands by plus its own report (variants tried, face
counts, retries). ``auto`` tries the implemented strategies in
``AUTO_ORDER``; the first whose result passes every gate wins, and every
attempt is recorded with its gates and time.

Strategies live in their own modules (contract: :mod:`pipeline.strategy`) and
are listed in ``STRATEGIES``. This module holds ``faceted``: the
prepared mesh as a planar-face solid (one face per triangle), coplanar faces
merged when that keeps the STEP valid.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .analytical import analytical
from .brep import ShapeCheck, faceted_solid, fix_orientation, sewn_solid, unify_faces
from .errors import PipelineError, ReconstructionFailed
from .gates import Judge, Judged, solid_ok
from .mesh import Mesh
from .params import Strategy
from .polygonal import polygonal
from .progress import ProgressFn, guard, reraise_if_host
from .strategy import ReconstructInputs, StrategyFn

__all__ = ["Reconstruction", "ReconstructInputs", "reconstruct",
           "STRATEGIES", "AUTO_ORDER"]


@dataclass(frozen=True)
class Reconstruction:
    """An accepted reconstruction.

    step : the STEP bytes (AP214, mm) the gates were evaluated on.
    check : facts about the re-read STEP shape.
    surface : tessellation of the re-read STEP, mm.
    distance : two-sided distance statistics (see :func:`two_sided_distance`).
    report : attempts, gates, face counts, warnings.
    quad_layout : the quads a polygonal solid was built on (``pipeline.polygonal``
        ``QuadLayout``), stored with the analysis for variants; None otherwise.
    """

    strategy: Strategy
    step: bytes
    check: ShapeCheck
    surface: Mesh
    distance: dict[str, float]
    report: dict[str, Any] = field(default_factory=dict)
    quad_layout: Any = None


def reconstruct(inputs: ReconstructInputs, *,
                on_step: ProgressFn | None = None) -> Reconstruction:
    """Try the strategies ``inputs.params`` asks for until one passes every gate.

    Raises
    ------
    ReconstructionFailed  if no strategy passes; the message lists the failed gates.
    """
    params = inputs.params
    progress = guard(on_step)
    order = [s for s in AUTO_ORDER if s in STRATEGIES] if params.strategy == Strategy.AUTO \
        else [params.strategy]
    judge = Judge(inputs.reference, len(inputs.bodies), ideal=inputs.ideal,
                  product_name="to2cad_part")
    attempts: list[dict[str, Any]] = []
    for k, strategy in enumerate(order):
        t0 = time.perf_counter()
        sub = _share(progress, k, len(order), strategy)
        try:
            judged, report = STRATEGIES[strategy](inputs, judge, sub)
            layout = report.pop("quad_layout", None)
        except PipelineError as exc:
            attempts.append({"strategy": strategy.value, "passed": False, "error": exc.message,
                             "gates": [], "seconds": time.perf_counter() - t0})
            continue
        except Exception as exc:  # an OCC/gmsh failure we did not anticipate
            reraise_if_host(exc)
            attempts.append({"strategy": strategy.value, "passed": False,
                             "error": f"{type(exc).__name__}: {exc}", "gates": [],
                             "seconds": time.perf_counter() - t0})
            continue
        attempts.append({"strategy": strategy.value, "passed": judged.passed,
                         "gates": judged.gates, "seconds": time.perf_counter() - t0,
                         "n_faces": judged.check.n_faces,
                         **({"attempts": report["attempts"]} if "attempts" in report else {})})
        if judged.passed:
            assert judged.surface is not None
            full = dict(report, n_faces=judged.check.n_faces, step_bytes=len(judged.step),
                        gates=judged.gates, face_groups=judged.face_names,
                        attempts=attempts, chosen=strategy.value,
                        warnings=[*report.get("warnings", []), *judged.warnings])
            return Reconstruction(strategy, judged.step, judged.check, judged.surface,
                                  judged.distance, full, layout)
    raise ReconstructionFailed(_failure_sentence(attempts))


def _share(progress: ProgressFn, k: int, n: int, strategy: Strategy) -> ProgressFn:
    """Progress of strategy ``k`` of ``n``, as sub-steps named ``<strategy> <step>``."""
    def call(step: str, fraction: float) -> None:
        progress(f"{strategy.value} {step}", (k + min(max(fraction, 0.0), 1.0)) / n)
    return call


def _faceted(inputs: ReconstructInputs, judge: Judge,
             progress: ProgressFn) -> tuple[Judged, dict[str, Any]]:
    """Faceted solid; candidates in order of preference, judged after a STEP round trip.

    1. the topological build with coplanar faces merged (fewest faces);
    2. the same build, one face per triangle (merging can break validity);
    3. the triangles sewn with BRepBuilderAPI_Sewing (if the direct build fails).
    """
    mesh, bodies = inputs.mesh, inputs.bodies
    warnings: list[str] = []
    progress("build", 0.0)
    built = fix_orientation(faceted_solid(mesh, bodies))
    progress("unify", 0.1)
    candidates: list[tuple[str, Callable[[], Any]]] = [
        ("merged coplanar faces", lambda: unify_faces(built)),
        ("one face per triangle", lambda: built),
        ("sewn triangles", lambda: fix_orientation(sewn_solid(mesh, bodies))),
    ]
    chosen: tuple[str, Judged] | None = None
    for k, (label, make) in enumerate(candidates):
        progress(f"judge {label}", 0.2 + 0.25 * k)
        judged = judge(make(), full=False)
        if chosen is None or solid_ok(judged.check, len(bodies)):
            chosen = (label, judged)
        if solid_ok(judged.check, len(bodies)):
            break
        warnings.append(f"{label}: the STEP did not re-read as {len(bodies)} valid closed "
                        f"solid(s) (valid={judged.check.valid}, solids={judged.check.n_solids}, "
                        f"free edges={judged.check.n_free_edges})")
    assert chosen is not None
    label, _ = chosen
    progress("gates", 0.85)
    judged = judge.finish(chosen[1])
    report = {"variant": label, "n_faces_before_merge": mesh.n_faces, "warnings": warnings}
    return judged, report


def _failure_sentence(attempts: list[dict[str, Any]]) -> str:
    parts = []
    for a in attempts:
        if a.get("error"):
            parts.append(f"{a['strategy']}: {a['error']}")
        else:
            failed = ", ".join(f"{g['name']} ({g['value']!s:.40} vs {g['limit']})"
                               for g in a["gates"] if not g["passed"])
            parts.append(f"{a['strategy']}: failed gates {failed}")
    return "No strategy produced a solid that passes the quality gates — " + "; ".join(parts) + "."


#: Implemented strategies.
STRATEGIES: dict[Strategy, StrategyFn] = {Strategy.ANALYTICAL: analytical,
                                          Strategy.FACETED: _faceted,
                                          Strategy.POLYGONAL: polygonal}
#: The order ``auto`` tries strategies in (those not implemented are passed over).
AUTO_ORDER = (Strategy.ANALYTICAL, Strategy.POLYGONAL, Strategy.FACETED)
