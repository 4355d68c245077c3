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
from collections.abc import Callable
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import compact, merge_vertices
from pipeline.core.topology import Body, split_bodies
from pipeline.errors import PipelineError, ReconstructionFailed
from pipeline.kernels.bspline import bspline_face
from pipeline.kernels.occ import as_compound
from pipeline.progress import ProgressFn, reraise_if_host
from pipeline.reconstruct.contract import ReconstructInputs, StrategyResult
from pipeline.reconstruct.gates import Judge, Judged
from pipeline.reconstruct.polygonal.constants import (
    ATTEMPT_CPU_S,
    CAVITY_MIN_DIAGONAL_PER_QUAD,
    CROSSING_REPAIR_ITERATIONS,
    CROSSING_REPAIR_RADIUS_PER_QUAD,
    MAX_ATTEMPTS,
    MAX_PATCH_QUADS_PER_SIDE,
    MAX_QUADS,
    MAX_SUBDIVISION_LEVELS,
    MIN_ATTEMPT_CPU_S,
    MIN_QUADS_PER_SHELL,
    PAIR_MAX_CORNER_DEG,
    PAIR_MAX_FOLD_DEG,
    PAIRED_QUAD_FACTOR,
    POLYGONAL_CPU_S,
    QUAD_SIZE_DEFAULT_FRACTION,
    QUAD_SIZE_MAX_FRACTION,
    QUAD_SIZE_MIN_FRACTION,
    QUAD_SIZE_PER_RADIUS,
    QUADRIFLOW_CPU_S_PER_QUAD,
    QUADRIFLOW_DENSER,
    QUADRIFLOW_SEEDS,
    QUADRIFLOW_TRIES_OVER_BUDGET,
    REFINE_FACTOR,
    SUBDIVISION_LEVELS,
    THIN_RADIUS_PERCENTILE,
)
from pipeline.reconstruct.polygonal.crossfix import (
    judged_with_repairs,
    sewn,
    smooth_near,
    uncrossed,
)
from pipeline.reconstruct.polygonal.layout import (
    Patch,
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
    paired_quads,
    quadriflow,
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
    attempts: list[dict[str, Any]] = []
    best: Judged | None = None
    best_info: dict[str, Any] = {}
    best_layout: QuadLayout | None = None
    budget = CpuBudget(POLYGONAL_CPU_S)
    pinched: set[tuple[int, float]] = set()  # shells QuadriFlow could not close
    for k in range(MAX_ATTEMPTS):
        t0 = time.perf_counter()
        reuse = layout if k == 0 else None
        params = {"quad_size_mm": size, "surface": source,
                  "quads": "parent layout" if reuse else "quadriflow"}
        if k and budget.left_s() < MIN_ATTEMPT_CPU_S:
            attempts.append({"params": params, "gates": [], "seconds": 0.0, "cpu_seconds": 0.0,
                             "error": f"not tried: {budget.left_s():.0f} CPU-s left of the "
                                      f"strategy's {POLYGONAL_CPU_S:.0f}"})
            break
        attempt = CpuBudget(min(ATTEMPT_CPU_S, budget.left_s()))
        span = (k / MAX_ATTEMPTS, (k + 1) / MAX_ATTEMPTS)
        try:
            shape, info, used, repair = _build_candidate(
                surface, bodies, size, progress, span, reuse=reuse, budget=attempt,
                pinched=pinched)
            attempt.check("judge")
            progress("judge", span[0] + 0.8 * (span[1] - span[0]))
            judged = judged_with_repairs(shape, judge, repair, budget, info,
                                          pcurves=STEP_PCURVES)
        except PipelineError as exc:
            attempts.append({"params": params, "gates": [], "error": exc.message,
                             "seconds": time.perf_counter() - t0,
                             "cpu_seconds": attempt.used_s()})
            size = _next_size(size, reuse)
            continue
        except Exception as exc:  # an OCC failure we did not anticipate
            reraise_if_host(exc)
            attempts.append({"params": params, "gates": [],
                             "error": f"{type(exc).__name__}: {exc}",
                             "seconds": time.perf_counter() - t0,
                             "cpu_seconds": attempt.used_s()})
            size = _next_size(size, reuse)
            continue
        attempts.append({"params": params, "gates": judged.gates_as_dicts(),
                         "seconds": time.perf_counter() - t0, "cpu_seconds": attempt.used_s(),
                         **info})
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
           span: tuple[float, float], *, reuse: QuadLayout | None = None,
           budget: CpuBudget | None = None,
           pinched: set[tuple[int, float]] | None = None,
           ) -> tuple[Any, dict[str, Any], QuadLayout]:
    """One candidate solid (compound for several bodies), its facts and its quads
    (:func:`_build_candidate` without the in-place repair it offers)."""
    return _build_candidate(surface, bodies, size, progress, span, reuse=reuse,
                            budget=budget, pinched=pinched)[:3]


def _build_candidate(surface: Mesh, bodies: list[Body], size: float, progress: ProgressFn,
                     span: tuple[float, float], *, reuse: QuadLayout | None = None,
                     budget: CpuBudget | None = None,
                     pinched: set[tuple[int, float]] | None = None,
                     ) -> tuple[Any, dict[str, Any], QuadLayout, Callable[[np.ndarray], Any]]:
    """One candidate solid (compound for several bodies), its facts, its quads, and a
    repair: ``repair(points)`` smooths the samples within one quad of ``points`` (mm,
    where the judge found faces crossing), rebuilds and re-sews what changed and returns
    the new candidate.

    Every shell's quad layout is found and checked (closed, manifold, the shell's Euler
    characteristic) before any patch is built, so a layout that cannot pass costs no
    OCC work. With ``reuse``, each shell takes the layout's quads matched to it (when
    they pass those checks); the others are remeshed. ``budget`` is checked between
    steps: an attempt over its CPU budget stops there (:class:`AttemptOverBudget`).
    ``pinched`` holds the shells (faces, area) QuadriFlow could not close in an earlier
    attempt: they go straight to the paired layout (a smaller size pinches as much,
    and the voxel-soup bracket's two failed tries cost 52 CPU-s); new ones are added.
    """
    budget = budget if budget is not None else CpuBudget(float("inf"))
    pinched = pinched if pinched is not None else set()
    t = {"quad_remesh": 0.0, "limit_points": 0.0, "layout": 0.0, "patches": 0.0, "sew": 0.0,
         "crossing_repair": 0.0}
    width = span[1] - span[0]
    shells, dropped = _shells_at_size(surface, bodies, size)
    flat = [shell for body in shells for shell in body]
    given = _match_shells(reuse, flat)
    layouts = []
    for i, shell in enumerate(flat):
        progress(f"quad remesh shell {i + 1}/{len(flat)}", span[0] + 0.3 * width * i / len(flat))
        t0 = time.perf_counter()
        key = (shell.n_faces, round(shell.area_mm2, 6))
        layouts.append(_closed_quads(shell, size, given[i], budget=budget,
                                     quadriflow_first=key not in pinched))
        if layouts[-1][2] == "paired_triangles":
            pinched.add(key)
        t["quad_remesh"] += time.perf_counter() - t0
    solids, shells_info, body_shells_built = [], [], []
    crossing_repairs: list[list[dict[str, Any]]] = []
    n_quads = n_patches = n_repaired = 0
    i = 0
    for b, body_shells in enumerate(shells):
        progress(f"patches body {b + 1}/{len(bodies)}", span[0] + (0.3 + 0.4 * b / len(bodies))
                 * width)
        built = []
        for shell in body_shells:
            (quads, check, method), i = layouts[i], i + 1
            budget.check("limit points")
            t1 = time.perf_counter()
            levels = subdivision_levels(quads, size)
            points, grids = limit_grids(quads.vertices, quads.quads, levels,
                                        SurfaceProjector(shell.triangles).closest)
            t2 = time.perf_counter()
            patches = rectangular_patches(quads.quads, max_side=MAX_PATCH_QUADS_PER_SIDE)
            t3 = time.perf_counter()
            budget.check("patches")
            built.append(_ShellPatches(quads, points, grids, 2 ** levels, patches))
            t["limit_points"] += t2 - t1
            t["layout"] += t3 - t2
            t["patches"] += time.perf_counter() - t3
            shells_info.append({"n_quads": check.n_quads, "euler": check.euler,
                                "quad_method": method, "subdivision_levels": levels})
        budget.check("sewing")
        progress(f"sew body {b + 1}/{len(bodies)}", span[0] + 0.7 * width)
        t0 = time.perf_counter()
        solid, n_split = sewn(built, size, budget)
        n_repaired += n_split
        t["sew"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        solid, rounds = uncrossed(solid, built, size, budget,
                                  diag_mm=surface.bbox_diagonal_mm)
        crossing_repairs.append(rounds)
        t["crossing_repair"] += time.perf_counter() - t0
        solids.append(solid)
        body_shells_built.append(built)
        for shell_info, s in zip(shells_info[len(shells_info) - len(built):], built, strict=True):
            shell_info["n_patches"] = len(s.patches)
        n_quads += sum(len(s.quads.quads) for s in built)
        n_patches += sum(len(s.patches) for s in built)
    info = {"n_quads": n_quads, "n_patches": n_patches, "shells": shells_info,
            **({"patches_split_to_sew": n_repaired} if n_repaired else {}),
            "crossing_repair": crossing_repairs,
            "seconds_by_step": t, **({"dropped_cavities": dropped} if dropped else {})}

    def repair(points: np.ndarray) -> Any:
        radius = CROSSING_REPAIR_RADIUS_PER_QUAD * size
        for b, built in enumerate(body_shells_built):
            if sum(s.smooth_near(points, radius) for s in built):
                solids[b] = sewn(built, size, budget)[0]
        return as_compound(solids)

    return (as_compound(solids), info, QuadLayout(tuple(q for q, _, _ in layouts), size),
            repair)


class _ShellPatches:
    """One shell's quads, limit points, patches and their B-spline faces, which an
    in-place repair can change (:meth:`split_near`)."""

    def __init__(self, quads: QuadMesh, points: np.ndarray, grids: np.ndarray, k: int,
                 patches: list[Patch]) -> None:
        self.quads, self.points, self.grids, self.k = quads, points, grids, k
        self.patches = patches
        self.faces: list[Any] = []
        self._built: dict[tuple[bytes, str], Any] = {}
        self._build()

    def _build(self, moved: np.ndarray | None = None) -> None:
        """(Re)build the faces whose patch or side breaks changed, or one of whose samples
        ``moved`` ((p,) bool) marks."""
        index_grids = [patch_grid(p, self.grids) for p in self.patches]
        corners = layout_corners(index_grids, self.quads.quads)
        built: dict[tuple[bytes, str], Any] = {}
        for p, g in zip(self.patches, index_grids, strict=True):
            breaks = side_breaks(g, corners, self.k)
            key = (p.cells.tobytes(), str(breaks))
            stale = moved is not None and bool(moved[g].any())
            face = None if stale else self._built.get(key)
            built[key] = face if face is not None else bspline_face(self.points[g], self.k,
                                                                    breaks)
        self._built = built
        self.faces = list(built.values())

    def smooth_near(self, points: np.ndarray, radius_mm: float) -> int:
        """Smooth the samples of the quads within ``radius_mm`` of ``points`` (where faces
        cross, :func:`.crossfix.smooth_near`) and rebuild the faces they belong to; returns
        the number of samples moved."""
        new, moved = smooth_near(self.points, self.grids, points, radius_mm=radius_mm,
                                 iterations=CROSSING_REPAIR_ITERATIONS)
        if moved.any():
            self.points = new
            self._build(moved)
        return int(moved.sum())

    def split_near(self, points: np.ndarray, radius_mm: float) -> int:
        """Split every patch with a sample within ``radius_mm`` of ``points`` (free edges
        of the sewing) into one patch per quad, rebuild the faces that changed; returns the
        number of patches split. Measured on the voxel-soup bracket: two coincident
        free edges where a merged patch ran straight past a valence-3 corner of its
        neighbour were sewn once the patches there were single quads."""
        from scipy.spatial import cKDTree

        tree = cKDTree(np.asarray(points, dtype=np.float64))
        out, n_split = [], 0
        for p in self.patches:
            grid = patch_grid(p, self.grids)
            near = p.shape != (1, 1) and bool(
                np.isfinite(tree.query(self.points[grid.ravel()],
                                       distance_upper_bound=radius_mm)[0]).any())
            if near:
                n_split += 1
                out += [Patch(p.cells[x:x + 1, y:y + 1].copy())
                        for x in range(p.shape[0]) for y in range(p.shape[1])]
            else:
                out.append(p)
        if n_split == 0:
            raise ReconstructionFailed("Sewing left free edges away from every merged patch.")
        self.patches = out
        self._build()
        return n_split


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


class AttemptOverBudget(ReconstructionFailed):
    """An attempt ran out of CPU time before a step; it stops there."""


class CpuBudget:
    """CPU seconds of this process (OCC, QuadriFlow and numpy included) since creation,
    against ``limit_s``."""

    def __init__(self, limit_s: float) -> None:
        self.limit_s = limit_s
        self._start = time.process_time()

    def used_s(self) -> float:
        return time.process_time() - self._start

    def left_s(self) -> float:
        return self.limit_s - self.used_s()

    def check(self, step: str) -> None:
        """Raise :class:`AttemptOverBudget` if the budget is spent before ``step``."""
        if self.used_s() > self.limit_s:
            raise AttemptOverBudget(f"stopped before {step}: {self.used_s():.0f} CPU-s used "
                                    f"of {self.limit_s:.0f}")


class QuadMeshNotClosed(ReconstructionFailed):
    """No closed quad mesh with the shell's Euler characteristic was found."""


def _closed_quads(shell: Mesh, size: float, given: QuadMesh | None = None, *,
                  fallback: bool = True, quadriflow_first: bool = True,
                  budget: CpuBudget | None = None) -> tuple[QuadMesh, Any, str]:
    """A closed, manifold quad mesh of ``shell`` with its Euler characteristic.

    ``given`` quads (a parent's layout, carried onto this shell) first, if they pass
    the checks; then (if ``quadriflow_first``) QuadriFlow, with a denser target and
    another seed on a failed check (QuadriFlow can pinch thin handles shut: Euler
    characteristic off), each try
    refused that would not fit in ``budget``; else (if ``fallback``) the shell
    decimated with its topology kept, its triangles paired into quads and split
    (:func:`paired_quads`), closed with the shell's topology by construction.
    Returns (quads, check, method).
    """
    euler = euler_characteristic(shell.n_vertices, shell.faces)
    failures: list[dict[str, Any]] = []
    if given is not None:
        check = check_quads(given)
        if check.ok(euler):
            return given, check, "parent_layout"
        failures.append({"parent_layout": check.as_dict()})
    target = min(MAX_QUADS, max(MIN_QUADS_PER_SHELL, int(round(shell.area_mm2 / size**2))))
    for attempt, seed in enumerate(QUADRIFLOW_SEEDS if quadriflow_first else ()):
        n_quads = int(target * QUADRIFLOW_DENSER**attempt)
        if attempt >= QUADRIFLOW_TRIES_OVER_BUDGET and n_quads > MAX_QUADS:
            break
        if budget is not None and QUADRIFLOW_CPU_S_PER_QUAD * n_quads > budget.left_s():
            failures.append({"quadriflow_refused": f"{n_quads} quads would take about "
                             f"{QUADRIFLOW_CPU_S_PER_QUAD * n_quads:.0f} CPU-s, "
                             f"{budget.left_s():.0f} left"})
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
    if not fallback:
        raise QuadMeshNotClosed(f"QuadriFlow gave no closed quad mesh with Euler "
                                f"characteristic {euler} (checks: {failures})")
    # Fallback, closed by construction: the shell decimated (topology kept) so that its
    # triangles, paired into quads and split, give quads of PAIRED_QUAD_FACTOR × size:
    # about area / (√3 (2 · factor · size)²) · 4 triangles of edge 2 · factor · size.
    edge = 2.0 * PAIRED_QUAD_FACTOR * size
    n_tris = max(MIN_QUADS_PER_SHELL, int(shell.area_mm2 / (0.433 * edge**2)))
    for v, f in (decimate(shell.vertices, shell.faces, n_tris), (shell.vertices, shell.faces)):
        if euler_characteristic(len(v), f) != euler:
            failures.append({"decimated_euler": euler_characteristic(len(v), f)})
            continue
        quads = paired_quads(v, f, max_fold_deg=PAIR_MAX_FOLD_DEG,
                             max_corner_deg=PAIR_MAX_CORNER_DEG)
        check = check_quads(quads)
        if check.volume_mm3 < 0:  # a cavity's shell winds inward: quads go outward
            quads = QuadMesh(quads.vertices, quads.quads[:, ::-1].copy())
            check = check_quads(quads)
        if check.ok(euler):
            return quads, check, "paired_triangles"
        failures.append(check.as_dict())
    raise QuadMeshNotClosed(f"No closed quad mesh with Euler characteristic {euler}: "
                            f"{failures}")


def subdivision_levels(quads: QuadMesh, size: float) -> int:
    """Catmull-Clark levels for a quad mesh meant for quads of ``size`` mm: one more per
    doubling of its median edge over ``size`` (a paired layout's quads are coarser, so
    that it merges into fewer patches), so the samples stay about size / 2 apart."""
    q = quads.quads
    edges = quads.vertices[q] - quads.vertices[np.roll(q, -1, axis=1)]
    median = float(np.median(np.linalg.norm(edges, axis=-1)))
    extra = int(np.clip(np.round(np.log2(max(median, 1e-12) / size)), 0,
                        MAX_SUBDIVISION_LEVELS - SUBDIVISION_LEVELS))
    return SUBDIVISION_LEVELS + extra
