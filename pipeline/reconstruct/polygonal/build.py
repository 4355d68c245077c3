"""``strategy=polygonal``: MAT-sized closed quad mesh → limit-point grids → merged
rectangular B-spline patches → sewn solid, judged with a refining retry loop.

The seed paper's strategy 2, automated (DESIGN §3.6): the shape is covered by a
pure-quad mesh whose quad size is bounded by the thin-member medial radius
(:mod:`.quadmesh`), Catmull-Clark subdivided with the samples kept on the
surface (:mod:`.subdivide`, :mod:`.project`), its regular regions merged into
rectangular patches (:mod:`.layout`), one B-spline per patch
(:mod:`pipeline.kernels.bspline`), each body's shells sewn into one solid. A failed gate
retries with quads ``REFINE_FACTOR`` smaller; every attempt is reported.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import compact, merge_vertices
from pipeline.core.topology import Body, split_bodies
from pipeline.errors import PipelineError, ReconstructionFailed
from pipeline.kernels.bspline import bspline_face, sew_solid
from pipeline.kernels.occ import as_compound
from pipeline.params import Strategy
from pipeline.progress import ProgressFn, reraise_if_host
from pipeline.reconstruct.contract import ReconstructInputs, StrategyResult
from pipeline.reconstruct.gates import Judge, Judged
from pipeline.reconstruct.polygonal.constants import (
    CAVITY_MIN_DIAGONAL_PER_QUAD,
    MAX_ATTEMPTS,
    MAX_PATCH_QUADS_PER_SIDE,
    MAX_QUADS,
    MIN_QUADS_PER_SHELL,
    QUAD_SIZE_DEFAULT_FRACTION,
    QUAD_SIZE_MAX_FRACTION,
    QUAD_SIZE_MIN_FRACTION,
    QUAD_SIZE_PER_RADIUS,
    QUADRIFLOW_DENSER,
    QUADRIFLOW_SEEDS,
    QUADRIFLOW_TRIES_OVER_BUDGET,
    REFINE_FACTOR,
    SEWING_FRACTION_OF_QUAD,
    SEWING_RETRY_FRACTION_OF_QUAD,
    SUBDIVISION_LEVELS,
    THIN_RADIUS_PERCENTILE,
)
from pipeline.reconstruct.polygonal.layout import (
    layout_corners,
    patch_grid,
    rectangular_patches,
    side_breaks,
)
from pipeline.reconstruct.polygonal.project import SurfaceProjector
from pipeline.reconstruct.polygonal.quadmesh import (
    QuadLayout,
    QuadMesh,
    check_quads,
    decimate,
    euler_characteristic,
    quadriflow,
    split_triangles,
)
from pipeline.reconstruct.polygonal.subdivide import limit_grids
from pipeline.tolerances import SPLIT_COPY_TOLERANCE_MM

__all__ = ["polygonal", "quad_size_mm"]

#: STEP p-curves for the B-spline faces: measured on the motor mount (92 faces) both
#: round trips pass every gate; without them the judge took 7.0 s instead of 9.0 s and
#: the STEP is 4.9 instead of 5.2 MB.
STEP_PCURVES = False


def polygonal(inputs: ReconstructInputs, judge: Judge,
              progress: ProgressFn) -> StrategyResult:
    """Build, judge and refine the polygonal solid (see the module docstring)."""
    progress("surface", 0.0)
    surface, source = _surface(inputs)
    bodies = split_bodies(surface)
    if len(bodies) != len(inputs.bodies):
        surface, source = _welded(inputs.mesh), "mesh"
        bodies = split_bodies(surface)
    # A variant starts from its parent's quads, carried onto the scaled shape: no
    # QuadriFlow run on the first attempt, and the parent's patch structure.
    layout = inputs.quad_layout
    size = layout.quad_size_mm if layout is not None else quad_size_mm(inputs, surface)
    # Under ``auto`` the faceted strategy follows: where QuadriFlow cannot close a
    # shell, its triangle-split fallback (thousands of small patches, minutes) is
    # worse than faceted on both faces and time, so polygonal gives way instead.
    allow_split = inputs.params.strategy != Strategy.AUTO
    attempts: list[dict[str, Any]] = []
    best: Judged | None = None
    best_info: dict[str, Any] = {}
    best_layout: QuadLayout | None = None
    for k in range(MAX_ATTEMPTS):
        t0 = time.perf_counter()
        reuse = layout if k == 0 else None
        params = {"quad_size_mm": size, "subdivision_levels": SUBDIVISION_LEVELS,
                  "surface": source, "quads": "parent layout" if reuse else "quadriflow"}
        span = (k / MAX_ATTEMPTS, (k + 1) / MAX_ATTEMPTS)
        try:
            shape, info, used = _build(surface, bodies, size, progress, span, allow_split,
                                       reuse)
            progress("judge", span[0] + 0.8 * (span[1] - span[0]))
            judged = judge(shape, pcurves=STEP_PCURVES)
        except QuadMeshNotClosed as exc:
            attempts.append({"params": params, "gates": [], "error": exc.message,
                             "seconds": time.perf_counter() - t0})
            if not allow_split and reuse is None:
                break  # a smaller size pinches more, not less: give way to faceted
            size = _next_size(size, reuse)
            continue
        except PipelineError as exc:
            attempts.append({"params": params, "gates": [], "error": exc.message,
                             "seconds": time.perf_counter() - t0})
            size = _next_size(size, reuse)
            continue
        except Exception as exc:  # an OCC failure we did not anticipate
            reraise_if_host(exc)
            attempts.append({"params": params, "gates": [],
                             "error": f"{type(exc).__name__}: {exc}",
                             "seconds": time.perf_counter() - t0})
            size = _next_size(size, reuse)
            continue
        attempts.append({"params": params, "gates": judged.gates_as_dicts(),
                         "seconds": time.perf_counter() - t0, **info})
        if best is None or _score(judged) > _score(best):
            best, best_info, best_layout = judged, info, used
        if judged.passed:
            break
        size = _next_size(size, reuse)
    progress("done", 1.0)
    if best is None:
        raise ReconstructionFailed("polygonal: no attempt built a solid — "
                                   + "; ".join(a.get("error", "") for a in attempts))
    details = {"n_faces_before_merge": best_info.get("n_quads"),
               "n_faces_after_merge": best_info.get("n_patches"), "surface": source}
    warnings: tuple[str, ...] = ()
    if dropped := best_info.get("dropped_cavities"):
        warnings = (
            f"polygonal: {len(dropped)} internal void(s) smaller than one quad "
            f"({max(d['diagonal_mm'] for d in dropped):.2g} mm across at most, "
            f"{sum(d['volume_mm3'] for d in dropped):.2g} mm³ in all) left out of the solid.",)
    return StrategyResult(best, attempts=tuple(attempts), warnings=warnings, details=details,
                          quad_layout=best_layout)


def quad_size_mm(inputs: ReconstructInputs, surface: Mesh) -> float:
    """Quad edge (mm): the thin-member medial radius, bounded by the diagonal and budget."""
    diag = surface.bbox_diagonal_mm
    if inputs.medial is not None and inputs.medial.n_points:
        r = float(np.percentile(inputs.medial.radii, THIN_RADIUS_PERCENTILE))
        size = QUAD_SIZE_PER_RADIUS * r
    else:
        size = QUAD_SIZE_DEFAULT_FRACTION * diag
    size = min(max(size, QUAD_SIZE_MIN_FRACTION * diag), QUAD_SIZE_MAX_FRACTION * diag)
    return max(size, float(np.sqrt(surface.area_mm2 / MAX_QUADS)))


def _surface(inputs: ReconstructInputs) -> tuple[Mesh, str]:
    """The surface to cover: the smooth isotropic MAT surface when it is the shape
    itself (no thickness scale), else the prepared mesh."""
    if inputs.mat_surface is not None and inputs.params.thickness_scale == 1.0:
        return _welded(inputs.mat_surface), "mat_surface"
    return _welded(inputs.mesh), "mesh"


def _welded(mesh: Mesh) -> Mesh:
    """``mesh`` with the copies of its vertices at sharp edges (the MAT surface is split
    there) merged, and unused vertices dropped."""
    return merge_vertices(mesh.vertices, mesh.faces, tolerance_mm=SPLIT_COPY_TOLERANCE_MM)[0]


def _next_size(size: float, reused: QuadLayout | None) -> float:
    """The next attempt's quad size: the same after a failed parent layout (QuadriFlow
    at the parent's size may well pass: the nacelle hinge's 1.25 variant built one
    untriangulable face from its carried layout), else ``REFINE_FACTOR`` × smaller."""
    return size if reused is not None else size * REFINE_FACTOR


def _score(judged: Judged) -> tuple[int, int]:
    return (judged.n_passed, -judged.check.n_faces)


def _build(surface: Mesh, bodies: list[Body], size: float, progress: ProgressFn,
           span: tuple[float, float], allow_split: bool = True,
           reuse: QuadLayout | None = None) -> tuple[Any, dict[str, Any], QuadLayout]:
    """One candidate solid (compound for several bodies), its facts and its quads.

    With ``reuse``, each shell takes the layout's quads matched to it (when they pass
    the closed-quad checks); the others are remeshed.
    """
    t = {"quad_remesh": 0.0, "limit_points": 0.0, "layout": 0.0, "patches": 0.0, "sew": 0.0}
    solids, shells_info, used = [], [], []
    n_quads = n_patches = 0
    width = span[1] - span[0]
    shells, dropped = _shells_at_size(surface, bodies, size)
    given = _match_shells(reuse, [s for body in shells for s in body])
    for b, body_shells in enumerate(shells):
        progress(f"quad remesh body {b + 1}/{len(bodies)}", span[0] + 0.6 * width * b /
                 len(bodies))
        shell_faces = []
        for shell in body_shells:
            t0 = time.perf_counter()
            quads, check, method = _closed_quads(shell, size, allow_split, given.pop(0))
            used.append(quads)
            t1 = time.perf_counter()
            projector = SurfaceProjector(shell.triangles)
            points, grids = limit_grids(quads.vertices, quads.quads, SUBDIVISION_LEVELS,
                                        projector.closest)
            t2 = time.perf_counter()
            patches = rectangular_patches(quads.quads, max_side=MAX_PATCH_QUADS_PER_SIDE)
            index_grids = [patch_grid(p, grids) for p in patches]
            corners = layout_corners(index_grids, quads.quads)
            t3 = time.perf_counter()
            k = 2 ** SUBDIVISION_LEVELS
            shell_faces.append([bspline_face(points[g], k, side_breaks(g, corners, k))
                                for g in index_grids])
            t4 = time.perf_counter()
            for key, a, z in (("quad_remesh", t0, t1), ("limit_points", t1, t2),
                              ("layout", t2, t3), ("patches", t3, t4)):
                t[key] += z - a
            n_quads += check.n_quads
            n_patches += len(patches)
            shells_info.append({"n_quads": check.n_quads, "n_patches": len(patches),
                                "euler": check.euler, "quad_method": method})
        progress(f"sew body {b + 1}/{len(bodies)}", span[0] + 0.7 * width)
        t0 = time.perf_counter()
        solids.append(sew_solid(shell_faces, SEWING_FRACTION_OF_QUAD * size,
                                retry_tolerance_mm=SEWING_RETRY_FRACTION_OF_QUAD * size))
        t["sew"] += time.perf_counter() - t0
    info = {"n_quads": n_quads, "n_patches": n_patches, "shells": shells_info,
            "seconds_by_step": t, **({"dropped_cavities": dropped} if dropped else {})}
    return as_compound(solids), info, QuadLayout(tuple(used), size)


def _shells_at_size(surface: Mesh, bodies: list[Body],
                    size: float) -> tuple[list[list[Mesh]], list[dict[str, float | int]]]:
    """Each body's shells (outer first, then cavities) and the cavities left out.

    A cavity whose bounding-box diagonal is below ``CAVITY_MIN_DIAGONAL_PER_QUAD`` × the
    quad size (mm) fits inside one quad: the layout cannot resolve it, QuadriFlow gives
    up on it (an empty mesh), and patches on it would be smaller than the sewing
    tolerance. Such voids are left out of the solid and reported (n_triangles,
    diagonal_mm, volume_mm3); an outer shell is always kept.
    """
    shells: list[list[Mesh]] = []
    dropped: list[dict[str, float | int]] = []
    for body in bodies:
        outer = compact(surface.vertices, surface.faces[body.outer])
        kept = [outer]
        for face_ids in body.cavities:
            cavity = compact(surface.vertices, surface.faces[face_ids])
            if cavity.bbox_diagonal_mm < CAVITY_MIN_DIAGONAL_PER_QUAD * size:
                dropped.append({"n_triangles": len(cavity.faces),
                                "diagonal_mm": cavity.bbox_diagonal_mm,
                                "volume_mm3": abs(cavity.volume_mm3)})
            else:
                kept.append(cavity)
        shells.append(kept)
    return shells, dropped


def _match_shells(layout: QuadLayout | None, shells: list[Mesh]) -> list[QuadMesh | None]:
    """The layout's quad mesh for each shell (None where there is none): the assignment
    with the least mean distance of the quads' vertices to the shell."""
    if layout is None or len(layout.shells) != len(shells):
        return [None] * len(shells)
    if len(shells) == 1:
        return [layout.shells[0]]
    from scipy.optimize import linear_sum_assignment

    cost = np.empty((len(shells), len(shells)))
    for i, shell in enumerate(shells):
        projector = SurfaceProjector(shell.triangles)
        for j, quads in enumerate(layout.shells):
            sample = quads.vertices[:: max(1, len(quads.vertices) // 256)]
            cost[i, j] = float(np.linalg.norm(projector.closest(sample) - sample, axis=1).mean())
    rows, cols = linear_sum_assignment(cost)
    out: list[QuadMesh | None] = [None] * len(shells)
    for i, j in zip(rows, cols, strict=True):
        out[i] = layout.shells[j]
    return out


class QuadMeshNotClosed(ReconstructionFailed):
    """No closed quad mesh with the shell's Euler characteristic was found."""


def _closed_quads(shell: Mesh, size: float, allow_split: bool = True,
                  given: QuadMesh | None = None) -> tuple[QuadMesh, Any, str]:
    """A closed, manifold quad mesh of ``shell`` with its Euler characteristic.

    ``given`` quads (a parent's layout, carried onto this shell) first, if they pass
    the checks; then QuadriFlow, with a denser target and another seed on a failed check
    (QuadriFlow can pinch thin handles shut: Euler characteristic off); else the
    shell decimated to the quad size with every triangle split into three quads,
    which keeps the topology by construction but merges into far more patches
    (only if ``allow_split``). Returns (quads, check, method).
    """
    euler = euler_characteristic(shell.n_vertices, shell.faces)
    failures: list[dict[str, Any]] = []
    if given is not None:
        check = check_quads(given)
        if check.ok(euler):
            return given, check, "parent_layout"
        failures.append({"parent_layout": check.as_dict()})
    target = min(MAX_QUADS, max(MIN_QUADS_PER_SHELL, int(round(shell.area_mm2 / size**2))))
    for attempt, seed in enumerate(QUADRIFLOW_SEEDS):
        n_quads = int(target * QUADRIFLOW_DENSER**attempt)
        if attempt >= QUADRIFLOW_TRIES_OVER_BUDGET and n_quads > MAX_QUADS:
            break
        try:
            quads = quadriflow(shell.vertices, shell.faces, n_quads, seed=seed)
        except ReconstructionFailed as exc:  # no quads at all: a failed try like the others
            failures.append({"quadriflow_error": exc.message, "n_quads": n_quads,
                             "seed": seed})
            continue
        check = check_quads(quads)
        if check.ok(euler):
            return quads, check, "quadriflow"
        failures.append(check.as_dict())
    if not allow_split:
        raise QuadMeshNotClosed(f"QuadriFlow gave no closed quad mesh with Euler "
                                f"characteristic {euler} (checks: {failures}); the "
                                "triangle-split fallback is left to strategy=polygonal")
    # Fallback, closed by construction: the shell decimated so that its triangles
    # (edge ≈ 2·size) split into quads of about ``size``: area / (√3 size²) triangles.
    n_tris = max(MIN_QUADS_PER_SHELL, int(shell.area_mm2 / (1.732 * size**2)))
    for v, f in (decimate(shell.vertices, shell.faces, n_tris), (shell.vertices, shell.faces)):
        if euler_characteristic(len(v), f) != euler:
            continue
        quads = split_triangles(v, f)
        check = check_quads(quads)
        if check.ok(euler):
            return quads, check, "split_triangles"
        failures.append(check.as_dict())
    raise QuadMeshNotClosed(f"No closed quad mesh with Euler characteristic {euler}: "
                               f"{failures}")
