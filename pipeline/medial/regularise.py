"""Regularisation of a sampled medial axis: which balls to keep.

A faceted or noisy surface grows a spurious medial sheet toward every mesh
edge and bump: balls whose two spokes (p - c, q - c) are nearly parallel. The
*separation angle* between the spokes removes them (masbcpp, Peters 2016:
about 20–32 degrees). Balls smaller than ``min_radius_mm`` (the convex-edge
fringe, a fraction of the sample spacing) are removed as well; their
thickness is below what the sample resolves.

The separation angle is local and keeps the fringe a voxel staircase grows
toward every convex step edge (tread and riser are 90 degrees apart). A global
importance measure — the geodesic spread of the ball's contacts on the surface,
the collapsed-boundary / medial geodesic measure of the seed thesis chapter
§2.3.4, see :mod:`pipeline.medial.importance` — removes those when the mesh's
faces are given: a ball goes if all its contacts lie within
``min(min_importance_ratio · r, importance_cap_mm)`` of its own sample along
the surface.

The report counts each criterion's removals separately, in this order (a ball
is counted by the first criterion that removes it): ``no_ball``,
``separation_angle``, ``min_radius``, ``importance``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.medial.importance import unimportant_balls
from pipeline.medial.shrinking_ball import BallResult
from pipeline.tolerances import MAT_IMPORTANCE_MIN_RATIO, MAT_MIN_SEPARATION_DEG

__all__ = ["Regularised", "separation_angle_deg", "regularise"]


@dataclass(frozen=True)
class Regularised:
    """keep : (n,) bool mask over the balls; removed : counts per reason."""

    keep: np.ndarray
    removed: dict[str, int]
    params: dict[str, float]


def separation_angle_deg(centers: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """(n,) angle in degrees between the spokes first - c and second - c."""
    a, b = first - centers, second - centers
    cos = np.einsum("ij,ij->i", a, b) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def regularise(
    points: np.ndarray,
    balls: BallResult,
    *,
    min_separation_deg: float = MAT_MIN_SEPARATION_DEG,
    min_radius_mm: float = 0.0,
    faces: np.ndarray | None = None,
    min_importance_ratio: float = MAT_IMPORTANCE_MIN_RATIO,
    importance_cap_mm: float = 0.0,
    contact_mm: float = 0.0,
    tree: tuple | None = None,
) -> Regularised:
    """Mask of balls to keep: found, separation angle ≥ ``min_separation_deg``,
    radius ≥ ``min_radius_mm`` and, with ``faces`` and ``importance_cap_mm`` > 0,
    important (contacts — samples within r + ``contact_mm`` of the centre — not all
    within geodesic min(``min_importance_ratio`` r, ``importance_cap_mm``) of p).

    points : (n, 3) the samples the balls came from (the first feature points), mm.
    faces : (m, 3) triangles over ``points`` (the surface the geodesics run on).
    tree : :func:`.kdtree.build_tree` of ``points``, passed on to the importance test.
    """
    valid = balls.valid
    q = np.where(valid, balls.feature_index, 0)
    angle = separation_angle_deg(balls.centers, points, points[q])
    small_angle = valid & (angle < min_separation_deg)
    small_radius = valid & ~small_angle & (balls.radii < min_radius_mm)
    keep = valid & ~small_angle & ~small_radius
    unimportant = np.zeros(len(keep), bool)
    if faces is not None and importance_cap_mm > 0 and min_importance_ratio > 0:
        which = np.flatnonzero(keep)
        unimportant[which] = unimportant_balls(
            points, faces, which, balls.centers[which], balls.radii[which],
            min_ratio=min_importance_ratio, cap_mm=importance_cap_mm, contact_mm=contact_mm,
            tree=tree)
        keep &= ~unimportant
    removed = {"no_ball": int((~valid).sum()), "separation_angle": int(small_angle.sum()),
               "min_radius": int(small_radius.sum()), "importance": int(unimportant.sum())}
    return Regularised(keep=keep, removed=removed,
                       params={"min_separation_deg": float(min_separation_deg),
                               "min_radius_mm": float(min_radius_mm),
                               "min_importance_ratio": float(min_importance_ratio),
                               "importance_cap_mm": float(importance_cap_mm),
                               "importance_contact_mm": float(contact_mm)})
