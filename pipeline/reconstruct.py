"""Stage — reconstruct: strategy dispatch and the quality gates of DESIGN §4.

Only the ``faceted`` strategy exists in this release: the prepared mesh as a
planar-face solid (one face per triangle), coplanar faces merged when that
keeps the STEP valid. ``auto`` tries the implemented strategies in order and
records every attempt with its gates and time. A strategy's result is
accepted only if all gates hold on the *re-read STEP*:

- one valid (BRepCheck) closed solid per body, no free edges;
- positive volume, |volume − input volume| ≤ 3 %;
- p95 two-sided distance ≤ 1 % of the input bbox diagonal;
- gmsh can mesh every surface of the STEP.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .brep import (
    ShapeCheck,
    check_shape,
    faceted_solid,
    fix_orientation,
    read_step,
    sewn_solid,
    tessellate,
    unify_faces,
    write_step,
)
from .distance import two_sided_distance
from .errors import NotYetSupported, PipelineError, ReconstructionFailed
from .fea import surface_mesh_ok
from .mesh import Mesh
from .params import ReconstructParams, Strategy
from .progress import ProgressFn, guard, reraise_if_host
from .tolerances import (
    FEA_ELEMENT_SIZE_FRACTION,
    GATE_MAX_P95_PCT_DIAG,
    GATE_MAX_VOLUME_DEVIATION_PCT,
    TESSELLATION_DEFLECTION_FRACTION,
)
from .topology import Body

__all__ = ["Reconstruction", "reconstruct", "check_supported", "IMPLEMENTED", "AUTO_ORDER"]

#: Strategies this release implements, and the order ``auto`` tries them in.
IMPLEMENTED = (Strategy.FACETED,)
AUTO_ORDER = (Strategy.FACETED,)


@dataclass(frozen=True)
class Reconstruction:
    """An accepted reconstruction.

    step : the STEP bytes (AP214, mm) the gates were evaluated on.
    check : facts about the re-read STEP shape.
    surface : tessellation of the re-read STEP, mm.
    distance : two-sided distance statistics (see :func:`two_sided_distance`).
    report : attempts, gates, face counts, warnings.
    """

    strategy: Strategy
    step: bytes
    check: ShapeCheck
    surface: Mesh
    distance: dict[str, float]
    report: dict[str, Any] = field(default_factory=dict)


def check_supported(params: ReconstructParams) -> None:
    """Raise NotYetSupported for options a later release implements."""
    if params.strategy not in (Strategy.AUTO, *IMPLEMENTED):
        raise NotYetSupported(
            f"The '{params.strategy.value}' strategy is not yet supported; "
            "use 'auto' or 'faceted'.", code="not_yet_supported")
    if params.thickness_scale != 1.0:
        raise NotYetSupported("thickness_scale other than 1 is not yet supported.",
                              code="not_yet_supported")


def reconstruct(
    mesh: Mesh,
    bodies: Sequence[Body],
    input_mesh: Mesh,
    params: ReconstructParams,
    *,
    on_step: ProgressFn | None = None,
) -> Reconstruction:
    """Try the strategies ``params`` asks for until one passes every gate.

    Parameters
    ----------
    mesh, bodies : the prepared (closed, outward) mesh and its bodies.
    input_mesh : the ingested mesh the result is compared against (mm).

    Raises
    ------
    NotYetSupported  for unimplemented options (before any work).
    ReconstructionFailed  if no strategy passes; the message lists the failed gates.
    """
    check_supported(params)
    progress = guard(on_step)
    order = AUTO_ORDER if params.strategy == Strategy.AUTO else (params.strategy,)
    attempts: list[dict[str, Any]] = []
    for strategy in order:
        t0 = time.perf_counter()
        try:
            result = _STRATEGIES[strategy](mesh, bodies, input_mesh, progress)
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
        passed = all(g["passed"] for g in result.report["gates"])
        attempts.append({"strategy": strategy.value, "passed": passed,
                         "gates": result.report["gates"], "seconds": time.perf_counter() - t0})
        if passed:
            report = dict(result.report, attempts=attempts, chosen=strategy.value)
            return Reconstruction(result.strategy, result.step, result.check, result.surface,
                                  result.distance, report)
    raise ReconstructionFailed(_failure_sentence(attempts))


def _faceted(mesh: Mesh, bodies: Sequence[Body], input_mesh: Mesh,
             progress: ProgressFn) -> Reconstruction:
    """Faceted solid; candidates in order of preference, judged after a STEP round trip.

    1. the topological build with coplanar faces merged (fewest faces);
    2. the same build, one face per triangle (merging can break validity);
    3. the triangles sewn with BRepBuilderAPI_Sewing (if the direct build fails).
    """
    warnings: list[str] = []
    progress("build", 0.0)
    built = fix_orientation(faceted_solid(mesh, bodies))
    n_built = mesh.n_faces
    progress("unify", 0.1)
    candidates: list[tuple[str, Callable[[], Any]]] = [
        ("merged coplanar faces", lambda: unify_faces(built)),
        ("one face per triangle", lambda: built),
        ("sewn triangles", lambda: fix_orientation(sewn_solid(mesh, bodies))),
    ]
    chosen = None
    for k, (label, make) in enumerate(candidates):
        shape = make()
        progress("step write", 0.2 + 0.2 * k)
        step = write_step(shape, product_name="to2cad_faceted")
        progress("re-read", 0.3 + 0.2 * k)
        reread = read_step(step)
        progress("check", 0.35 + 0.2 * k)
        check = check_shape(reread)
        if chosen is None or _solid_ok(check, len(bodies)):
            chosen = (label, step, reread, check)
        if _solid_ok(check, len(bodies)):
            break
        warnings.append(f"{label}: the STEP did not re-read as {len(bodies)} valid closed "
                        f"solid(s) (valid={check.valid}, solids={check.n_solids}, "
                        f"free edges={check.n_free_edges})")
    assert chosen is not None
    label, step, reread, check = chosen
    progress("tessellate", 0.8)
    diag = input_mesh.bbox_diagonal_mm
    surface = tessellate(reread, TESSELLATION_DEFLECTION_FRACTION * diag)
    progress("distance", 0.83)
    distance = two_sided_distance(input_mesh, surface)
    progress("gmsh surface gate", 0.9)
    gmsh_ok, gmsh_msg = surface_mesh_ok(step, FEA_ELEMENT_SIZE_FRACTION * diag)
    gates = _gates(check, len(bodies), input_mesh, distance, gmsh_ok, gmsh_msg)
    report = {
        "variant": label,
        "n_faces_before_merge": n_built,
        "n_faces": check.n_faces,
        "step_bytes": len(step),
        "gates": gates,
        "warnings": warnings,
    }
    return Reconstruction(Strategy.FACETED, step, check, surface, distance, report)


def _solid_ok(check: ShapeCheck, n_bodies: int) -> bool:
    return check.valid and check.closed and check.n_solids == n_bodies


def _gates(check: ShapeCheck, n_bodies: int, input_mesh: Mesh, distance: dict[str, float],
           gmsh_ok: bool, gmsh_msg: str) -> list[dict[str, Any]]:
    v_in = abs(input_mesh.volume_mm3)
    dev = 100.0 * (check.volume_mm3 - v_in) / v_in
    return [
        _gate("valid_solid", check.valid, check.valid, True),
        _gate("solids_per_body", check.n_solids == n_bodies, check.n_solids, n_bodies),
        _gate("no_free_edges", check.closed, check.n_free_edges, 0),
        _gate("positive_volume", check.volume_mm3 > 0, check.volume_mm3, "> 0"),
        _gate("volume_deviation_pct", abs(dev) <= GATE_MAX_VOLUME_DEVIATION_PCT, dev,
              GATE_MAX_VOLUME_DEVIATION_PCT),
        _gate("p95_pct_diag", distance["p95_pct_diag"] <= GATE_MAX_P95_PCT_DIAG,
              distance["p95_pct_diag"], GATE_MAX_P95_PCT_DIAG),
        _gate("gmsh_surface_mesh", gmsh_ok, gmsh_msg, True),
    ]


def _gate(name: str, passed: bool, value: Any, limit: Any) -> dict[str, Any]:
    return {"name": name, "passed": bool(passed), "value": value, "limit": limit}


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


_STRATEGIES: dict[Strategy, Callable[..., Reconstruction]] = {Strategy.FACETED: _faceted}
