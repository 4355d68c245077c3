"""Thickness scaling: the shape rebuilt from its medial axis with every radius × s.

Each surface point ``x`` of the MAT surface moves along its spoke to
``x' = c + s · (x − c)``, ``c`` the centre of the medial ball it is the source
of (:class:`pipeline.medial.axis.MedialAxis` ``source_index``). A wall of
thickness ``2 r`` becomes ``2 s r`` while the medial surface, the part's layout,
stays where it is (the seed paper's "+25 %" variant: its skeleton dilated by
scaled radii). Points without a ball (regularisation drops the balls of convex
edges and corners, the medial mesh merges close balls: on a torus only ~1 point
in 15 keeps one) move along their own outward normal by ``(s − 1) r``, with
``r`` interpolated over the surface from the points that have a ball (neighbour
rings, then harmonic relaxation) — for a ball, ``x − c`` is ``r n`` anyway.

The MAT surface is split at sharp edges (one copy of a vertex per smooth
normal); copies are welded first, so the result is one closed surface whose
coincident copies moved together. A displacement field that folds the surface
(a face flipped, or faces crossing) is smoothed over the surface and retried;
if it still folds, ``ReconstructionFailed`` says so, and :func:`scaled_shape` rebuilds
the shape volumetrically from the scaled balls instead (:mod:`pipeline.core.voxel`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import check_closed_mesh, merge_vertices, orient_outward
from pipeline.core.unique import unique_int_rows
from pipeline.core.voxel import HoleCut, ball_union_surfaces
from pipeline.errors import InvalidInput, ReconstructionFailed
from pipeline.medial.axis import MedialAxis
from pipeline.prepare import PrepareResult, prepare
from pipeline.progress import ProgressFn, guard

__all__ = ["Thickened", "SurfaceFolds", "thicken", "scale_axis", "ScaledShape", "scaled_shape"]

#: rings of neighbours a displacement is spread over to reach points without a ball
THICKEN_FILL_ITERATIONS = 200
#: relaxation passes of the interpolated radius (towards the harmonic interpolant)
THICKEN_RELAX_ITERATIONS = 20
#: half-step Laplacian passes over the displacement field before giving up on a fold
THICKEN_SMOOTH_RETRIES = 8
#: passes blending the displacement to zero towards pinned vertices (ideal geometry)
THICKEN_PIN_BLEND_PASSES = 3


@dataclass(frozen=True)
class Thickened:
    """mesh : the thickness-scaled closed surface (coincident vertices welded), mm;
    surface : the same points in the input surface's indexing (vertex ``i`` is still the
    source of the balls with ``source_index == i``; sharp edges still split);
    report : JSON-ready facts."""

    mesh: Mesh
    surface: Mesh
    report: dict[str, Any] = field(default_factory=dict)


def thicken(surface: Mesh, axis: MedialAxis, scale: float,
            pinned: np.ndarray | None = None) -> Thickened:
    """The MAT surface with every medial radius multiplied by ``scale``.

    Parameters
    ----------
    surface : (n vertices) the surface the MAT was computed on (``MedialStage.surface``),
        closed once coincident vertices are welded, outward-wound, mm.
    axis : its medial axis; ``axis.source_index`` indexes ``surface.vertices``.
    scale : the radius factor s > 0.
    pinned : (n,) bool, vertices that stay where they are (on ideal geometry: holes
        keep their diameter); the displacement is blended to zero towards them over
        ``THICKEN_PIN_BLEND_PASSES`` smoothing passes.

    Raises
    ------
    InvalidInput  for a non-positive scale or an axis that does not belong to ``surface``.
    SurfaceFolds  (a ReconstructionFailed) if the scaled surface folds even after
        smoothing the field.
    """
    if not np.isfinite(scale) or scale <= 0:
        raise InvalidInput(f"thickness_scale must be positive, got {scale}")
    if axis.n_points and int(axis.source_index.max()) >= surface.n_vertices:
        raise InvalidInput("the medial axis does not belong to this surface")
    # the sharp-edge copies are exact copies: weld only bit-for-bit equal vertices
    welded, of_split = merge_vertices(surface.vertices, surface.faces, tolerance_mm=0.0,
                                      drop_collapsed=True)
    spokes, has_ball = _spokes(welded, of_split, axis)
    if not has_ball.any():
        raise ReconstructionFailed("The medial axis has no balls on this surface; "
                                   "its thickness cannot be scaled.")
    neighbours = _vertex_neighbours(welded)
    # Without a ball, the spoke is r n: the vertex's own outward normal (smooth, unlike a
    # neighbour's spoke) and the radius interpolated from the vertices that have one.
    radius = _interpolate(np.linalg.norm(spokes, axis=1), has_ball, neighbours)
    vectors = np.where(has_ball[:, None], spokes, radius[:, None] * _vertex_normals(welded))
    displacement = (scale - 1.0) * vectors
    fixed = np.zeros(welded.n_vertices, dtype=bool)
    if pinned is not None:
        pinned = np.asarray(pinned, dtype=bool)
        fixed[of_split[pinned & (of_split >= 0)]] = True
        for _ in range(THICKEN_PIN_BLEND_PASSES if fixed.any() else 0):
            displacement[fixed] = 0.0
            displacement = _smooth(displacement, neighbours)
        displacement[fixed] = 0.0
    report: dict[str, Any] = {
        "scale": float(scale), "n_vertices": welded.n_vertices,
        "n_vertices_with_ball": int(has_ball.sum()),
        "n_vertices_interpolated": int((~has_ball).sum()), "smoothing_passes": 0,
        "n_vertices_pinned": int(fixed.sum()),
    }
    for attempt in range(THICKEN_SMOOTH_RETRIES + 1):
        moved = Mesh(welded.vertices + displacement, welded.faces)
        problem = _fold_problem(welded, moved)
        if problem is None:
            report["smoothing_passes"] = attempt
            report["volume_mm3"] = abs(moved.volume_mm3)
            report["source_volume_mm3"] = abs(welded.volume_mm3)
            moved_split = np.where((of_split >= 0)[:, None],
                                   displacement[np.maximum(of_split, 0)], 0.0)
            split = Mesh(surface.vertices + moved_split, surface.faces)
            return Thickened(orient_outward(moved), split, report)
        displacement = _smooth(displacement, neighbours)
        displacement[fixed] = 0.0
    raise SurfaceFolds(
        f"Scaling the thickness by {scale:g} folds the surface ({problem}) even after "
        f"smoothing the displacement {THICKEN_SMOOTH_RETRIES} times; try a factor closer to 1.",
        problem=str(problem))


class SurfaceFolds(ReconstructionFailed):
    """The displaced surface folds; ``problem`` says how (e.g. "5 faces flipped")."""

    def __init__(self, message: str, *, problem: str) -> None:
        super().__init__(message)
        self.problem = problem


def scale_axis(axis: MedialAxis, scale: float) -> MedialAxis:
    """The same medial axis with radii × ``scale`` (feature points moved along their spokes)."""
    centres = axis.centers
    return MedialAxis(centers=centres, radii=axis.radii * scale,
                      feature_points=centres[:, None, :]
                      + scale * (axis.feature_points - centres[:, None, :]),
                      source_index=axis.source_index, faces=axis.faces, labels=axis.labels)


def _spokes(welded: Mesh, of_split: np.ndarray, axis: MedialAxis
            ) -> tuple[np.ndarray, np.ndarray]:
    """Mean spoke vector ``x − c`` per welded vertex, and which vertices have a ball."""
    n = welded.n_vertices
    target = of_split[axis.source_index] if axis.n_points else np.zeros(0, np.int64)
    ok = target >= 0
    target = target[ok]
    vectors = welded.vertices[target] - axis.centers[ok]
    total = np.zeros((n, 3))
    count = np.zeros(n)
    np.add.at(total, target, vectors)
    np.add.at(count, target, 1.0)
    has_ball = count > 0
    total[has_ball] /= count[has_ball, None]
    return total, has_ball


def _vertex_neighbours(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges (a, b) of the mesh, both directions: (sources, targets)."""
    f = mesh.faces
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = unique_int_rows(np.sort(edges, axis=1))[0]
    return (np.concatenate([edges[:, 0], edges[:, 1]]),
            np.concatenate([edges[:, 1], edges[:, 0]]))


def _interpolate(values: np.ndarray, known: np.ndarray,
                 neighbours: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(n,) values at the unknown vertices: rings of neighbour means grown from the known
    ones, then relaxed towards the harmonic interpolant (known values fixed); vertices no
    ring reaches (a shell without any ball) stay zero."""
    out = np.where(known, values, 0.0)
    filled = known.copy()
    src, dst = neighbours
    for _ in range(THICKEN_FILL_ITERATIONS):
        use = filled[src] & ~filled[dst]
        if not use.any():
            break
        total = np.zeros(len(out))
        count = np.zeros(len(out))
        np.add.at(total, dst[use], out[src[use]])
        np.add.at(count, dst[use], 1.0)
        new = count > 0
        out[new] = total[new] / count[new]
        filled |= new
    free = filled & ~known
    for _ in range(THICKEN_RELAX_ITERATIONS):
        total = np.zeros(len(out))
        count = np.zeros(len(out))
        use = filled[src]
        np.add.at(total, dst[use], out[src[use]])
        np.add.at(count, dst[use], 1.0)
        out[free] = total[free] / np.maximum(count[free], 1.0)
    return out


def _vertex_normals(mesh: Mesh) -> np.ndarray:
    """(n, 3) area-weighted outward unit vertex normals."""
    tris = mesh.triangles
    face_normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    if mesh.volume_mm3 < 0:
        face_normals = -face_normals
    normals = np.zeros((mesh.n_vertices, 3))
    for corner in range(3):
        np.add.at(normals, mesh.faces[:, corner], face_normals)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)


def _smooth(values: np.ndarray, neighbours: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """One pass of uniform Laplacian smoothing (half-step) of a per-vertex field."""
    src, dst = neighbours
    total = np.zeros_like(values)
    count = np.zeros(len(values))
    np.add.at(total, dst, values[src])
    np.add.at(count, dst, 1.0)
    mean = total / np.maximum(count, 1.0)[:, None]
    return 0.5 * values + 0.5 * mean


def _fold_problem(before: Mesh, after: Mesh) -> str | None:
    """Why ``after`` is not a clean closed surface (flipped or crossing faces), else None."""
    n0 = np.cross(before.triangles[:, 1] - before.triangles[:, 0],
                  before.triangles[:, 2] - before.triangles[:, 0])
    n1 = np.cross(after.triangles[:, 1] - after.triangles[:, 0],
                  after.triangles[:, 2] - after.triangles[:, 0])
    flipped = int((np.einsum("ij,ij->i", n0, n1) <= 0).sum())
    if flipped:
        return f"{flipped} faces flipped"
    return check_closed_mesh(after)


@dataclass(frozen=True)
class ScaledShape:
    """What a thickness-scaled reconstruction builds from and is judged against.

    prepared : the scaled shape prepared like the input (``mesh``/``bodies``: repaired and
        decimated; ``reference``: the scaled shape itself).
    axis : the medial axis with radii × s; surface : the scaled MAT surface (its vertex
        ``i`` is the source of ``axis`` ball ``i``), None when the shape was rebuilt from
        the balls; report : JSON-ready facts (``method``: "displacement" or
        "union_of_balls").
    """

    prepared: PrepareResult
    axis: MedialAxis
    surface: Mesh | None
    report: dict[str, Any] = field(default_factory=dict)


def scaled_shape(surface: Mesh, axis: MedialAxis, scale: float, target_faces: int, *,
                 pinned: np.ndarray | None = None, holes: tuple[HoleCut, ...] = (),
                 on_step: ProgressFn | None = None) -> ScaledShape:
    """Thicken the MAT surface by ``scale`` (:func:`thicken`, ``pinned`` vertices kept)
    and prepare the result (:func:`pipeline.prepare.prepare`, ``target_faces`` as for
    the input). Where the displaced surface folds, the shape is the union of the scaled
    balls minus ``holes`` instead (:func:`pipeline.core.voxel.ball_union_surfaces`)."""
    progress = guard(on_step)
    progress("thicken", 0.0)
    t0 = time.perf_counter()
    scaled_axis = scale_axis(axis, scale)
    thick_surface: Mesh | None
    reference: Mesh | None = None
    try:
        thick = thicken(surface, axis, scale, pinned)
        mesh, thick_surface = thick.mesh, thick.surface
        report: dict[str, Any] = {"method": "displacement", **thick.report}
    except SurfaceFolds as fold:
        progress("thicken: union of balls", 0.1)
        # Built from the union with its holes grown shut by the walls around them, judged
        # against the union minus the exact holes: the reconstruction's hole is then cut
        # in material by the exact cylinder (ideal geometry), not matched to a B-spline
        # hole wall a fraction of a millimetre away (OCC's booleans failed on that).
        surfaces = ball_union_surfaces(scaled_axis.centers, scaled_axis.radii,
                                       ((), holes) if holes else ((),))
        mesh, union = surfaces[0]
        if holes:
            cut = surfaces[1][0]
            reference = cut if check_closed_mesh(cut) is None else None
        thick_surface = None
        report = {"method": "union_of_balls", "scale": float(scale),
                  "displacement_folds": fold.problem, "union_of_balls": union,
                  "n_holes_cut_in_reference": len(holes) if reference is not None else 0,
                  "volume_mm3": abs((mesh if reference is None else reference).volume_mm3)}
    report["seconds"] = time.perf_counter() - t0
    # a variant detects no ideal geometry, so no intermediate fit copy (fit_faces = all)
    prepared = prepare(mesh, target_faces, fit_faces=mesh.n_faces,
                       on_step=lambda step, f: progress(f"thicken {step}", 0.3 + 0.7 * f))
    if reference is not None:
        prepared = replace(prepared, reference=reference)
    report["prepare"] = {k: v for k, v in prepared.report.items() if k != "warnings"}
    warnings = [f"thickness scaling: {w}" for w in prepared.report.get("warnings", ())]
    if thick_surface is None:
        warnings.insert(0, "thickness scaling: moving the surface along the medial spokes "
                        f"folds it ({report['displacement_folds']}), so the shape was rebuilt "
                        "from the scaled medial balls (walls that meet merge; sharp convex "
                        "edges come out rounded).")
    if warnings:
        report["warnings"] = warnings
    return ScaledShape(prepared, scaled_axis, thick_surface, report)
