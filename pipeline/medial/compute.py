"""The medial stage: prepared mesh (+ normals) in, :class:`MedialAxis` and a report out.

Balls (shrinking ball or Voronoi poles) → regularisation → medial mesh
(connectivity, filtering, merging, smoothing) → classification. All lengths
in mm; tolerances from :mod:`pipeline.tolerances`, scaled by the median edge of
the input (the sample spacing).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.errors import InvalidInput
from pipeline.medial.axis import MedialAxis, thickness_histogram
from pipeline.medial.classify import Label, classify
from pipeline.medial.kdtree import build_tree
from pipeline.medial.medial_mesh import medial_faces, merge_close, smooth
from pipeline.medial.regularise import regularise
from pipeline.medial.shrinking_ball import BallResult, check_oriented_points, shrinking_ball
from pipeline.medial.voronoi_poles import voronoi_poles
from pipeline.params import MatMethod
from pipeline.progress import ProgressFn, guard
from pipeline.tolerances import (
    CLASSIFY_CONTACT_EDGE_FRACTION,
    CLASSIFY_LINK_EDGE_FRACTION,
    MAT_IMPORTANCE_CAP_EDGE_FRACTION,
    MAT_MIN_RADIUS_EDGE_FRACTION,
    MAT_MIN_SEPARATION_DEG,
    MEDIAL_MERGE_EDGE_FRACTION,
    MEDIAL_SMOOTH_ITERATIONS,
    MIN_VOLUME_MM3,
)

__all__ = ["MatMethod", "MedialResult", "medial_axis", "compute_balls"]


@dataclass(frozen=True)
class MedialResult:
    axis: MedialAxis
    report: dict[str, Any] = field(default_factory=dict)


def compute_balls(points: np.ndarray, normals: np.ndarray, method: MatMethod, *,
                  tree: tuple | None = None) -> BallResult:
    """One ball per oriented sample by ``method`` (``tree``: the samples' kd-tree, if built)."""
    if MatMethod(method) is MatMethod.VORONOI_POLES:
        return voronoi_poles(points, normals)
    return shrinking_ball(points, normals, tree=tree)


def medial_axis(
    mesh: Mesh,
    normals: np.ndarray,
    *,
    method: MatMethod = MatMethod.SHRINKING_BALL,
    min_separation_deg: float = MAT_MIN_SEPARATION_DEG,
    on_step: ProgressFn | None = None,
) -> MedialResult:
    """Regularised, classified medial axis of a closed mesh's vertices.

    mesh : closed, outward-oriented triangle mesh (the remeshed MAT input), mm.
    normals : (n_vertices, 3) outward vertex normals.
    Raises InvalidInput for an empty or degenerate mesh.
    """
    progress = guard(on_step)
    if mesh.n_vertices < 4 or mesh.n_faces < 4:
        raise InvalidInput("the medial axis needs a mesh with at least 4 vertices and faces")
    if abs(mesh.volume_mm3) < MIN_VOLUME_MM3:
        raise InvalidInput("the mesh encloses no volume; it has no medial axis")
    points = np.asarray(mesh.vertices)
    edge = mesh.median_edge_mm  # the sample spacing of the MAT
    progress("balls", 0.0)
    t0 = time.perf_counter()
    # one kd-tree of the samples for the balls, the importance test and the labels
    # (built after the samples are validated: NaN coordinates raise InvalidInput)
    tree = build_tree(check_oriented_points(points, normals)[0])
    balls = compute_balls(points, normals, MatMethod(method), tree=tree)
    seconds_balls = time.perf_counter() - t0
    progress("regularise", 0.6)
    reg = regularise(points, balls, min_separation_deg=min_separation_deg,
                     min_radius_mm=MAT_MIN_RADIUS_EDGE_FRACTION * edge, faces=mesh.faces,
                     importance_cap_mm=MAT_IMPORTANCE_CAP_EDGE_FRACTION * edge,
                     contact_mm=CLASSIFY_CONTACT_EDGE_FRACTION * edge, tree=tree)
    progress("medial mesh", 0.7)
    kept = np.flatnonzero(reg.keep)
    if len(kept) == 0:
        raise InvalidInput("no medial ball was found (are the normals outward?)")
    faces = medial_faces(mesh.faces, points, balls.centers, reg.keep)
    index = np.full(len(points), -1, np.int64)
    index[kept] = np.arange(len(kept))
    centers, radii, rep, mfaces = merge_close(balls.centers[kept], balls.radii[kept],
                                              index[faces], MEDIAL_MERGE_EDGE_FRACTION * edge)
    centers = smooth(centers, mfaces, MEDIAL_SMOOTH_ITERATIONS)
    source = kept[rep]
    feature = np.stack([points[source], points[balls.feature_index[source]]], axis=1)
    progress("classify", 0.85)
    labels = classify(points, centers, radii, contact_mm=CLASSIFY_CONTACT_EDGE_FRACTION * edge,
                      link_mm=CLASSIFY_LINK_EDGE_FRACTION * edge, tree=tree)
    axis = MedialAxis(centers=centers, radii=radii, feature_points=feature,
                      source_index=source, faces=mfaces, labels=labels)
    report = _report(axis, balls, reg.removed, reg.params, edge, method, len(kept))
    report["seconds_balls"] = seconds_balls
    report["seconds_mat"] = time.perf_counter() - t0
    return MedialResult(axis=axis, report=report)


def _report(axis: MedialAxis, balls: BallResult, removed: dict[str, int],
            params: dict[str, float], edge: float, method: MatMethod,
            n_kept: int) -> dict[str, Any]:
    r = axis.radii
    counts = np.bincount(axis.labels.astype(np.int64) if axis.n_points else np.zeros(0, int),
                         minlength=len(Label))
    return {
        "method": MatMethod(method).value,
        "n_samples": int(len(balls.radii)),
        "n_balls_kept": int(n_kept),
        "n_points": axis.n_points,
        "n_faces": int(len(axis.faces)),
        "radius_min_mm": float(r.min()) if r.size else None,
        "radius_median_mm": float(np.median(r)) if r.size else None,
        "radius_max_mm": float(r.max()) if r.size else None,
        "thickness_histogram": thickness_histogram(r),
        "removed_by_regularisation": removed,
        "regularisation": params,
        "labels": {label.name.lower(): int(counts[label.value]) for label in Label},
        "sample_spacing_mm": edge,
        "n_cold_restarts": balls.n_cold_restarts,
    }
