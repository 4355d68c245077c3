"""In-place repair of patch faces that cut through each other: the limit-point samples
near the crossings smoothed over the sample grid, the faces there rebuilt.

Why the faces cross (measured on the corpus, ``notes``: issue 15): the patches
interpolate the samples exactly, with a C0 knot line per quad, so a merged patch has the
same geometry as its quads would have one by one — splitting patches changes nothing.
The crossings are in the samples themselves:

- where a quad is about as wide as a member is thick (the voxel-soup bracket's paired
  layout: quads 1.1-1.7 mm on members 1.2-1.3 mm thick), moving the Catmull-Clark points
  to the closest surface point folds the sample grid (consecutive samples land out of
  order, or on the other wall), and two neighbouring patches fold back over their shared
  edge (normals of the crossing triangles opposite);
- where QuadriFlow's quads fold over themselves (the nacelle hinge: 13 quads of 5,378
  cross each other before any subdivision), the samples fold with them.

Uniform Laplacian smoothing of the samples within a radius of the crossings (the region's
boundary samples fixed, so the faces outside it do not change) unfolds both; a fold wider
than the radius needs a wider one, so each round widens it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sps
from scipy.spatial import cKDTree

from pipeline.errors import PipelineError, ReconstructionFailed
from pipeline.kernels.bspline import FreeEdges, sew_solid
from pipeline.reconstruct.gates import Judge, Judged, crossing_faults
from pipeline.reconstruct.polygonal.constants import (
    CROSSING_REPAIR_RADIUS_PER_QUAD,
    MAX_CROSSING_REPAIRS,
    MAX_JUDGED_CROSSING_REPAIRS,
    MAX_SEWING_REPAIRS,
    SEWING_FRACTION_OF_QUAD,
    SEWING_RETRY_FRACTION_OF_QUAD,
)

__all__ = ["smooth_near", "sewn", "uncrossed", "judged_with_repairs", "FacesCross"]


class ShellFaces(Protocol):
    """One shell's patch faces that in-place repairs can change (build._ShellPatches)."""

    faces: list[Any]

    def smooth_near(self, points: np.ndarray, radius_mm: float) -> int: ...

    def split_near(self, points: np.ndarray, radius_mm: float) -> int: ...


class Budget(Protocol):
    """A CPU budget (build.CpuBudget)."""

    def check(self, step: str) -> None: ...

    def left_s(self) -> float: ...


def smooth_near(points: np.ndarray, grids: np.ndarray, near: np.ndarray, *, radius_mm: float,
                iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the quads within ``radius_mm`` of ``near`` smoothed.

    Parameters
    ----------
    points : (p, 3) float mm, the samples; grids : (q, k+1, k+1) int, each quad's samples
        (:func:`pipeline.reconstruct.polygonal.subdivide.limit_grids`).
    near : (n, 3) float mm, where the faces cross.
    radius_mm : a quad with a sample this close to a point of ``near`` is smoothed.
    iterations : Laplacian steps (each sample to the mean of its grid neighbours).

    Returns
    -------
    (p, 3) the new samples (the input is not modified) and (p,) bool, the samples moved.
    Samples the region shares with quads outside it stay, so only the faces of the
    region's quads change.
    """
    points = np.asarray(points, dtype=np.float64)
    per_quad = grids.reshape(len(grids), -1)
    region = _quads_near(points, per_quad, near, radius_mm)
    inside = np.zeros(len(points), dtype=bool)
    inside[per_quad[region].ravel()] = True
    kept = np.ones(len(grids), dtype=bool)
    kept[region] = False
    inside[per_quad[kept].ravel()] = False
    out = points.copy()
    if not inside.any():
        return out, inside
    adjacency = _grid_adjacency(grids, len(points))
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    for _ in range(iterations):
        mean = (adjacency @ out) / degree[:, None]
        out[inside] = mean[inside]
    return out, inside


def _quads_near(points: np.ndarray, per_quad: np.ndarray, near: np.ndarray,
                radius_mm: float) -> np.ndarray:
    """Indices of the quads with a sample within ``radius_mm`` of a point of ``near``."""
    near = np.asarray(near, dtype=np.float64).reshape(-1, 3)
    if not len(near):
        return np.empty(0, dtype=np.int64)
    distance = cKDTree(near).query(points, distance_upper_bound=radius_mm)[0]
    close = np.isfinite(distance)
    return np.flatnonzero(close[per_quad].any(axis=1))


def _grid_adjacency(grids: np.ndarray, n_points: int) -> sps.csr_matrix:
    """(p, p) 0/1 matrix of the sample grid's edges (every grid line of every quad)."""
    along_i = np.stack([grids[:, :-1, :], grids[:, 1:, :]], axis=-1).reshape(-1, 2)
    along_j = np.stack([grids[:, :, :-1], grids[:, :, 1:]], axis=-1).reshape(-1, 2)
    edges = np.unique(np.sort(np.concatenate([along_i, along_j]), axis=1), axis=0)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return sps.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_points, n_points))


def sewn(built: Sequence[ShellFaces], size: float, budget: Budget) -> tuple[Any, int]:
    """One body's shells sewn into a solid; where sewing leaves free edges, the merged
    patches near them are split into single quads and the body sewn again (at most
    ``MAX_SEWING_REPAIRS`` times). Returns the solid and the number of patches split."""
    n_split = 0
    for repair in range(MAX_SEWING_REPAIRS + 1):
        try:
            return sew_solid([s.faces for s in built], SEWING_FRACTION_OF_QUAD * size,
                             retry_tolerance_mm=SEWING_RETRY_FRACTION_OF_QUAD * size), n_split
        except FreeEdges as exc:
            if repair == MAX_SEWING_REPAIRS:
                raise
            budget.check("re-sewing")
            n_split += built[exc.shell].split_near(exc.midpoints, 2.0 * size)
    raise AssertionError("unreachable")


class FacesCross(ReconstructionFailed):
    """The candidate's faces still cut through each other after the in-place repairs."""


def uncrossed(solid: Any, built: Sequence[ShellFaces], size: float, budget: Budget, *,
              diag_mm: float) -> tuple[Any, list[dict[str, Any]]]:
    """``solid`` with no two faces cutting through each other, repaired in place.

    The judge's crossing test runs on the sewn solid (:func:`crossing_faults`); where
    faces cross, the samples around the crossings are smoothed (:mod:`.crossfix`,
    within (round + 1) × ``CROSSING_REPAIR_RADIUS_PER_QUAD`` quads), only the faces
    there rebuilt and the body sewn again. Every round smooths near every suspect pair,
    not only those BOPAlgo confirms: the judge tests the STEP's re-read faces, and on
    the voxel-soup bracket it confirmed a pair (reach 0.016 mm) that the in-memory faces'
    check had let pass. BOPAlgo is asked only after the last round: a candidate whose
    faces still cross is refused (:class:`FacesCross`) before the judge, whose gate it
    would fail. Returns the solid and one record per round.
    """
    rounds: list[dict[str, Any]] = []
    for r in range(MAX_CROSSING_REPAIRS + 1):
        budget.check("crossing check")
        last = r == MAX_CROSSING_REPAIRS
        faults = crossing_faults(solid, diag_mm=diag_mm, confirm=last)
        rounds.append({"n_suspects": faults.n_suspects, "seconds": round(faults.seconds, 2),
                       **({"n_crossing": len(faults.pairs)} if last else {})})
        if not faults.n_suspects or last:
            break
        budget.check("crossing repair")
        radius = (r + 1) * CROSSING_REPAIR_RADIUS_PER_QUAD * size
        rounds[-1]["n_samples_smoothed"] = sum(s.smooth_near(faults.points, radius)
                                               for s in built)
        solid = sewn(built, size, budget)[0]
    if faults:
        raise FacesCross(f"{len(faults.pairs)} face pair(s) still cut through each other "
                         f"after {MAX_CROSSING_REPAIRS} in-place repairs (rounds: {rounds})")
    return solid, rounds


def judged_with_repairs(shape: Any, judge: Judge, repair: Callable[[np.ndarray], Any],
                        budget: Budget, info: dict[str, Any], *,
                        pcurves: bool | None = None) -> Judged:
    """``judge(shape)``; where it fails only for faces that cross (on the STEP's re-read
    faces, after the ideal geometry: the voxel-soup bracket's judge confirmed a pair the
    candidate's own check had passed), the candidate is repaired in place near the
    crossings and judged again, at most ``MAX_JUDGED_CROSSING_REPAIRS`` times, while the
    strategy's budget holds another judge of the last one's CPU time. The judges' CPU
    seconds and repairs go to ``info``; a repair that fails or passes fewer gates leaves
    the first verdict."""
    cpu0 = time.process_time()
    judged = judge(shape, pcurves=pcurves)
    last_s = time.process_time() - cpu0
    n_repairs = 0
    while (not judged.passed and judged.failed_gates == ["no_face_crossings"]
           and len(judged.crossing_points)
           and n_repairs < MAX_JUDGED_CROSSING_REPAIRS and budget.left_s() > 2.0 * last_s):
        n_repairs += 1
        t0 = time.process_time()
        try:
            again = judge(repair(judged.crossing_points), pcurves=pcurves)
        except PipelineError:  # the repair did not sew: the judged candidate stays
            break
        last_s = time.process_time() - t0
        if again.n_passed < judged.n_passed:
            break
        judged = again
    info["judge_cpu_seconds"] = time.process_time() - cpu0
    if n_repairs:
        info["judged_crossing_repairs"] = n_repairs
    return judged
