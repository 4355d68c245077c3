"""One strut: a variable-radius sweep along its smoothed medial curve.

The strut's ordered medial points are resampled at stations about two mean
radii apart (moving averages of centre and radius), and a loft
(``BRepOffsetAPI_ThruSections``, smooth, solid) passes through circles of
the local radius square to the curve at each station: a sweep whose radius
follows the medial radius field. The ends are extended by their radius
along the curve, since the medial curve of a strut stops about one radius
short of its rounded or flat end.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.errors import ReconstructionFailed
from pipeline.kernels.bspline import loft_through_circles

__all__ = ["strut_solid", "STATION_SPACING_RADII"]

#: Loft stations are about this many mean radii apart (at least 3, at most 16 stations).
STATION_SPACING_RADII = 2.0


def strut_solid(centers: np.ndarray, radii: np.ndarray) -> Any:
    """Variable-radius sweep (mm, an OCC solid) through ordered medial centres (k, 3) and
    radii (k,)."""
    stations, r = _stations(np.asarray(centers, float), np.asarray(radii, float))
    tangents = np.gradient(stations, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    try:
        return loft_through_circles(stations, tangents, r)
    except ReconstructionFailed as exc:
        raise ReconstructionFailed(f"The strut sweep failed: {exc.message}") from exc


def _stations(centers: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    seg = np.linalg.norm(np.diff(centers, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    length = float(s[-1])
    r_mean = float(np.mean(radii))
    if length <= 0 or r_mean <= 0:
        raise ReconstructionFailed("A strut has no length or no radius.")
    n = int(np.clip(round(length / (STATION_SPACING_RADII * r_mean)) + 1, 3, 16))
    at = np.linspace(0.0, length, n)
    half = 0.5 * length / max(n - 1, 1)
    pts, rs = [], []
    for a in at:
        win = np.abs(s - a) <= max(half, 1e-9)
        if not win.any():
            win = np.abs(s - a) == np.abs(s - a).min()
        pts.append(centers[win].mean(axis=0))
        rs.append(float(np.median(radii[win])))
    pts_arr, rs_arr = np.asarray(pts), np.asarray(rs)
    for end, nxt in ((0, 1), (-1, -2)):
        d = pts_arr[end] - pts_arr[nxt]
        pts_arr[end] = pts_arr[end] + d / np.linalg.norm(d) * rs_arr[end]
    return pts_arr, rs_arr
