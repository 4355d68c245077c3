"""Regularisation of a sampled medial axis: which balls to keep.

A faceted or noisy surface grows a spurious medial sheet toward every mesh
edge and bump: balls whose two spokes (p - c, q - c) are nearly parallel. The
*separation angle* between the spokes removes them (masbcpp, Peters 2016:
about 20–32 degrees). Balls smaller than ``min_radius_mm`` (the convex-edge
fringe, a fraction of the sample spacing) are removed as well; their
thickness is below what the sample resolves.

A global importance measure (the collapsed-boundary / medial geodesic
measure of the seed thesis chapter §2.3.4) is not implemented: on the test
shapes and the corpus the separation angle alone left no spurious sheets
that it would have removed (see the report's counts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tolerances import MAT_MIN_SEPARATION_DEG
from .shrinking_ball import BallResult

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
) -> Regularised:
    """Mask of balls to keep: found, separation angle ≥ ``min_separation_deg``,
    radius ≥ ``min_radius_mm``.

    points : (n, 3) the samples the balls came from (the first feature points).
    """
    valid = balls.valid
    q = np.where(valid, balls.feature_index, 0)
    angle = separation_angle_deg(balls.centers, points, points[q])
    small_angle = valid & (angle < min_separation_deg)
    small_radius = valid & ~small_angle & (balls.radii < min_radius_mm)
    keep = valid & ~small_angle & ~small_radius
    removed = {"no_ball": int((~valid).sum()), "separation_angle": int(small_angle.sum()),
               "min_radius": int(small_radius.sum())}
    return Regularised(keep=keep, removed=removed,
                       params={"min_separation_deg": float(min_separation_deg),
                               "min_radius_mm": float(min_radius_mm)})
