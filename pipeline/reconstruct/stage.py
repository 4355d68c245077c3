"""Stage — reconstruct: strategy dispatch over the quality gates of DESIGN §4.

A strategy is a function ``(ReconstructInputs, Judge, progress) -> StrategyResult``:
it builds one or more candidate solids, has each judged (ideal geometry applied,
STEP written and re-read, gates evaluated; see :mod:`pipeline.reconstruct.gates`) and
returns the candidate it stands by plus its own report (variants tried, face
counts, retries). ``auto`` tries the implemented strategies in
``AUTO_ORDER`` (faceted first for a polyhedron of few planar faces: its faceted solid is
exact); the first whose result passes every gate wins, and every attempt is recorded
with its gates and time.

Strategies live in their own modules (contract: :mod:`pipeline.reconstruct.contract`;
``analytical/``, ``polygonal/``, ``faceted``) and are listed in ``STRATEGIES``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from pipeline.core.mesh import Mesh
from pipeline.core.topology import planar_regions
from pipeline.errors import PipelineError, ReconstructionFailed
from pipeline.kernels.occ import ShapeCheck
from pipeline.params import Strategy
from pipeline.progress import ProgressFn, guard, reraise_if_host
from pipeline.reconstruct.analytical.build import analytical
from pipeline.reconstruct.contract import ReconstructInputs, StrategyFn, StrategyRefused
from pipeline.reconstruct.faceted import faceted
from pipeline.reconstruct.gates import Judge
from pipeline.reconstruct.polygonal.build import polygonal
from pipeline.reconstruct.polygonal.quadmesh import QuadLayout
from pipeline.tolerances import AUTO_FACETED_FIRST_MAX_REGIONS, AUTO_FACETED_FIRST_TURN_DEG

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
    quad_layout : the quads a polygonal solid was built on, stored with the analysis
        for variants; None otherwise.
    """

    strategy: Strategy
    step: bytes
    check: ShapeCheck
    surface: Mesh
    distance: dict[str, float]
    report: dict[str, Any] = field(default_factory=dict)
    quad_layout: QuadLayout | None = None


def reconstruct(inputs: ReconstructInputs, *,
                on_step: ProgressFn | None = None) -> Reconstruction:
    """Try the strategies ``inputs.params`` asks for until one passes every gate.

    Raises
    ------
    ReconstructionFailed  if no strategy passes; the message lists the failed gates.
    """
    progress = guard(on_step)
    order, why = _order(inputs)
    judge = Judge(inputs.reference, len(inputs.bodies), ideal=inputs.ideal,
                  product_name="to2cad_part")
    attempts: list[dict[str, Any]] = []
    for k, strategy in enumerate(order):
        t0, cpu0 = time.perf_counter(), time.process_time()
        sub = _share(progress, k, len(order), strategy)
        try:
            result = STRATEGIES[strategy](inputs, judge, sub)
        except PipelineError as exc:
            attempts.append({"strategy": strategy.value, "passed": False, "error": exc.message,
                             "gates": [], "seconds": time.perf_counter() - t0,
                             "cpu_seconds": time.process_time() - cpu0,
                             **(exc.details if isinstance(exc, StrategyRefused) else {})})
            continue
        except Exception as exc:  # an OCC/gmsh failure we did not anticipate
            reraise_if_host(exc)
            attempts.append({"strategy": strategy.value, "passed": False,
                             "error": f"{type(exc).__name__}: {exc}", "gates": [],
                             "seconds": time.perf_counter() - t0,
                             "cpu_seconds": time.process_time() - cpu0})
            continue
        judged = result.judged
        attempts.append({"strategy": strategy.value, "passed": judged.passed,
                         "gates": judged.gates_as_dicts(), "seconds": time.perf_counter() - t0,
                         "cpu_seconds": time.process_time() - cpu0, "n_faces": judged.check.n_faces,
                         **({"attempts": [dict(a) for a in result.attempts]}
                            if result.attempts else {})})
        if judged.passed:
            assert judged.surface is not None
            full = dict(result.details, n_faces=judged.check.n_faces,
                        step_bytes=len(judged.step), gates=judged.gates_as_dicts(),
                        face_groups=judged.face_names, attempts=attempts, chosen=strategy.value,
                        warnings=[*result.warnings, *judged.warnings],
                        **({"order_reason": why} if why else {}))
            return Reconstruction(strategy, judged.step, judged.check, judged.surface,
                                  judged.distance, full, result.quad_layout)
    raise ReconstructionFailed(_failure_sentence(attempts))


def _order(inputs: ReconstructInputs) -> tuple[list[Strategy], str | None]:
    """The strategies to try, and why ``auto`` changed ``AUTO_ORDER`` (None if not)."""
    if inputs.params.strategy != Strategy.AUTO:
        return [inputs.params.strategy], None
    order = [s for s in AUTO_ORDER if s in STRATEGIES]
    n_regions = planar_regions(inputs.mesh, max_turn_deg=AUTO_FACETED_FIRST_TURN_DEG)
    if n_regions > AUTO_FACETED_FIRST_MAX_REGIONS:
        return order, None
    order.remove(Strategy.FACETED)
    return [Strategy.FACETED, *order], (
        f"faceted first: the input is a polyhedron of {n_regions} planar faces, whose "
        "faceted solid is exact")


def _share(progress: ProgressFn, k: int, n: int, strategy: Strategy) -> ProgressFn:
    """Progress of strategy ``k`` of ``n``, as sub-steps named ``<strategy> <step>``."""
    def call(step: str, fraction: float) -> None:
        progress(f"{strategy.value} {step}", (k + min(max(fraction, 0.0), 1.0)) / n)
    return call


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
                                          Strategy.FACETED: faceted,
                                          Strategy.POLYGONAL: polygonal}
#: The order ``auto`` tries strategies in (those not implemented are passed over).
AUTO_ORDER = (Strategy.ANALYTICAL, Strategy.POLYGONAL, Strategy.FACETED)
