"""The faceted strategy: the prepared mesh as a planar-face solid, the fallback that
always closes.

One planar face per triangle, built topologically
(:func:`pipeline.kernels.occ.faceted_solid`); coplanar faces merged when that keeps the
STEP valid.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pipeline.kernels.occ import faceted_solid, fix_orientation, sewn_solid, unify_faces
from pipeline.progress import ProgressFn
from pipeline.reconstruct.contract import ReconstructInputs, StrategyResult
from pipeline.reconstruct.gates import Judge, Judged, solid_ok

__all__ = ["faceted"]


def faceted(inputs: ReconstructInputs, judge: Judge,
            progress: ProgressFn) -> StrategyResult:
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
        ok = solid_ok(judged.check, len(bodies))
        if chosen is None or ok:
            chosen = (label, judged)
        if ok:
            break
        warnings.append(f"{label}: the STEP did not re-read as {len(bodies)} valid closed "
                        f"solid(s) (valid={judged.check.valid}, solids={judged.check.n_solids}, "
                        f"free edges={judged.check.n_free_edges})")
    assert chosen is not None
    label, best = chosen
    progress("gates", 0.85)
    judged = judge.finish(best)
    return StrategyResult(judged, warnings=tuple(warnings),
                          details={"variant": label, "n_faces_before_merge": mesh.n_faces})
