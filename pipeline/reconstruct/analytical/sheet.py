"""One thickened B-spline sheet: mid-surface fit, top/bottom at mid ± r·n, trimmed to the outline.

Seed paper, strategy 1 (automated): the sheet's medial points give a height
field w(u, v) over their principal plane and the ball radii a thickness field
r(u, v); both are least-squares bicubic splines (``LSQBivariateSpline``, knots
every ``KNOT_SPACING_FRACTION`` of the outline's size) — smooth by
construction. Top and bottom are B-spline surfaces through mid ± r·n_mid on a
grid (``GeomAPI_PointsToBSplineSurface``); with four ruled side faces between
their boundary iso-curves they are sewn into a slab, which is then cut to the
member's outline (its footprint, :mod:`.plates`) by a prism (``BRepAlgoAPI_Common``),
and the result's volume checked against outline area × thickness.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import LSQBivariateSpline
from scipy.spatial import cKDTree

from pipeline.errors import ReconstructionFailed
from pipeline.kernels.bspline import interpolated_surface, prism_of_rings, slab_between
from pipeline.kernels.occ import boolean, shape_volume

__all__ = ["Frame", "sheet_frame", "thick_sheet", "simplify_ring", "signed_area"]

#: Interior spline knots about every this fraction of the outline's larger side.
KNOT_SPACING_FRACTION = 0.2
#: Grid of the top/bottom B-spline interpolation (points per side, larger side).
SURFACE_GRID = 24
#: The slab extends this fraction of the outline size beyond it (trimmed by the prism).
SLAB_MARGIN_FRACTION = 0.03
#: Outline simplification (Douglas-Peucker) tolerance, fraction of the bbox diagonal.
OUTLINE_TOLERANCE_FRACTION = 0.004
#: Radius samples more than this fraction below the thickness fit are left out of it.
RADIUS_LOW_OUTLIER = 0.05
RADIUS_REFITS = 5
#: Sewing tolerance of the slab faces (mm).
SLAB_SEWING_MM = 1e-3
#: Ghost samples of a spline fit: a lattice of this many points per knot interval (each
#: direction) over the fit's rectangle, kept where no medial point lies within
#: ``GHOST_CLEARANCE_FRACTION`` of a knot interval, valued as the nearest medial point.
#: A footprint that covers only part of its bounding rectangle (a triangle) left knot
#: cells without data: the fit was rank deficient and its minimum-norm coefficients
#: there reached 10^6 mm (the corner tetrahedron), a slab OCC's boolean never finished.
GHOST_SAMPLES_PER_KNOT = 4
GHOST_CLEARANCE_FRACTION = 0.25
#: The trimmed sheet must hold at least this fraction (and at most its inverse) of its
#: outline area x mean thickness: OCC's common returned 518 mm³ of a 23,200 mm³ box sheet.
MIN_TRIM_VOLUME_RATIO = 0.7
#: A fitted mid-surface or thickness leaving the medial points' range by more than this
#: fraction of the outline size is refused before any kernel call.
MAX_FIT_EXCURSION_FRACTION = 0.5


@dataclass(frozen=True)
class Frame:
    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    n: np.ndarray

    def uvw(self, p: np.ndarray) -> np.ndarray:
        d = p - self.origin
        return np.column_stack([d @ self.e1, d @ self.e2, d @ self.n])

    def xyz(self, u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        return (self.origin + u[..., None] * self.e1 + v[..., None] * self.e2
                + w[..., None] * self.n)


def sheet_frame(centers: np.ndarray) -> Frame:
    """Principal frame of the sheet's medial points (n: least-variance direction)."""
    origin = centers.mean(axis=0)
    _, _, vt = np.linalg.svd(centers - origin, full_matrices=False)
    e1, e2 = vt[0], vt[1]
    n = np.cross(e1, e2)
    return Frame(origin, e1, e2, n / np.linalg.norm(n))


def thick_sheet(centers: np.ndarray, radii: np.ndarray, frame: Frame,
                outline: list[np.ndarray]) -> object:
    """The solid: B-spline top/bottom at mid ± r·n over the outline (outer + holes)."""
    uvw = frame.uvw(centers)
    lo, hi = outline[0].min(axis=0), outline[0].max(axis=0)
    size = float(max(hi - lo))
    margin = SLAB_MARGIN_FRACTION * size
    lo, hi = lo - margin, hi + margin
    w_fit = _lsq_spline(uvw[:, 0], uvw[:, 1], uvw[:, 2], lo, hi, size)
    r_fit = _lsq_spline(uvw[:, 0], uvw[:, 1], radii, lo, hi, size)
    for _ in range(RADIUS_REFITS):
        # Balls near the sheet's rim and at junction feet are smaller than the wall's
        # half thickness: refit without the points well below the fit.
        keep = radii >= (1.0 - RADIUS_LOW_OUTLIER) * r_fit.ev(uvw[:, 0], uvw[:, 1])
        if keep.sum() < 16 or keep.all():
            break
        r_fit = _lsq_spline(uvw[keep, 0], uvw[keep, 1], radii[keep], lo, hi, size)
    nu = max(6, int(SURFACE_GRID * (hi[0] - lo[0]) / size))
    nv = max(6, int(SURFACE_GRID * (hi[1] - lo[1]) / size))
    u, v = np.meshgrid(np.linspace(lo[0], hi[0], nu), np.linspace(lo[1], hi[1], nv),
                       indexing="ij")
    w = w_fit.ev(u, v)
    r = np.maximum(r_fit.ev(u, v), 1e-3)
    _refuse_excursion(w, uvw[:, 2], size, "mid-surface")
    _refuse_excursion(r, radii, size, "thickness")
    wu, wv = w_fit.ev(u, v, dx=1), w_fit.ev(u, v, dy=1)
    normal = (frame.n - wu[..., None] * frame.e1 - wv[..., None] * frame.e2)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    mid = frame.xyz(u, v, w)
    top = interpolated_surface(mid + r[..., None] * normal)
    bottom = interpolated_surface(mid - r[..., None] * normal)
    slab = slab_between(top, bottom, sewing_mm=SLAB_SEWING_MM)
    depth = float(np.abs(w).max() + r.max()) * 2 + size
    trimmed = _cut_to_outline(slab, frame, outline, depth)
    expected = (signed_area(outline[0]) - sum(abs(signed_area(h)) for h in outline[1:])) \
        * 2.0 * float(np.mean(r))
    got = shape_volume(trimmed)
    if not MIN_TRIM_VOLUME_RATIO <= got / max(expected, 1e-9) <= 1.0 / MIN_TRIM_VOLUME_RATIO:
        raise ReconstructionFailed(
            f"the sheet trimmed to its outline holds {got:.0f} mm³ where its outline area x "
            f"thickness is {expected:.0f} mm³ (the outline common failed).")
    return trimmed


def _lsq_spline(x: np.ndarray, y: np.ndarray, z: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                size: float) -> LSQBivariateSpline:
    """Least-squares bicubic spline z(x, y) over the rectangle [lo, hi] (mm), knots about
    every ``KNOT_SPACING_FRACTION * size``; the parts of the rectangle without samples are
    filled by ghost samples (:func:`_ghost_samples`), so the fit is not rank deficient."""
    spacing = KNOT_SPACING_FRACTION * size
    tx = np.linspace(lo[0], hi[0], max(2, int((hi[0] - lo[0]) / spacing) + 1))[1:-1]
    ty = np.linspace(lo[1], hi[1], max(2, int((hi[1] - lo[1]) / spacing) + 1))[1:-1]
    # Ghosts weigh as much as a medial point: at a hundredth they left the empty cells
    # nearly free, and the fit still swung to 40 mm over 5 mm of data.
    gx, gy, gz = _ghost_samples(x, y, z, lo, hi, spacing)
    try:
        return LSQBivariateSpline(np.r_[x, gx], np.r_[y, gy], np.r_[z, gz], tx, ty,
                                  bbox=[lo[0], hi[0], lo[1], hi[1]], kx=3, ky=3)
    except ValueError as exc:
        raise ReconstructionFailed(f"The sheet's spline fit failed: {exc}") from exc


def _ghost_samples(x: np.ndarray, y: np.ndarray, z: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lattice points of [lo, hi] farther than ``GHOST_CLEARANCE_FRACTION * spacing`` from
    every sample (x, y), each with the z of its nearest sample: the fit extends the
    data by its nearest value where there is none."""
    step = spacing / GHOST_SAMPLES_PER_KNOT
    nu = max(2, int(np.ceil((hi[0] - lo[0]) / step)) + 1)
    nv = max(2, int(np.ceil((hi[1] - lo[1]) / step)) + 1)
    gu, gv = np.meshgrid(np.linspace(lo[0], hi[0], nu), np.linspace(lo[1], hi[1], nv),
                         indexing="ij")
    lattice = np.column_stack([gu.ravel(), gv.ravel()])
    distance, nearest = cKDTree(np.column_stack([x, y])).query(lattice)
    far = distance > GHOST_CLEARANCE_FRACTION * spacing
    return lattice[far, 0], lattice[far, 1], z[nearest[far]]


def _refuse_excursion(values: np.ndarray, data: np.ndarray, size: float, what: str) -> None:
    """Raise ReconstructionFailed when a fitted field leaves the range of its data by more
    than ``MAX_FIT_EXCURSION_FRACTION * size`` mm (a fit that went wild)."""
    slack = MAX_FIT_EXCURSION_FRACTION * size
    if not np.isfinite(values).all() or values.min() < data.min() - slack \
            or values.max() > data.max() + slack:
        raise ReconstructionFailed(
            f"The sheet's {what} fit is unstable: it spans {values.min():.3g} to "
            f"{values.max():.3g} mm where the medial points span {data.min():.3g} to "
            f"{data.max():.3g} mm.")


def _cut_to_outline(slab: Any, frame: Frame, outline: list[np.ndarray], depth: float) -> Any:
    """``slab`` trimmed by the prism of the outline rings (outer first), ``depth`` mm deep
    along the sheet normal and centred on the sheet's plane."""
    base = -0.5 * depth
    rings = [frame.xyz(ring[:, 0], ring[:, 1], np.full(len(ring), base)) for ring in outline]
    prism = prism_of_rings(rings, frame.n * depth)
    return boolean("common", slab, prism, what="the sheet and its outline prism")


def simplify_ring(ring: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker on a closed ring (split at its two farthest-apart points)."""
    if len(ring) < 4:
        return ring
    i = 0
    j = int(np.argmax(np.linalg.norm(ring - ring[i], axis=1)))
    a = _dp(ring[i:j + 1], tol)
    b = _dp(np.r_[ring[j:], ring[:1]], tol)
    return np.r_[a[:-1], b[:-1]]


def _dp(pts: np.ndarray, tol: float) -> np.ndarray:
    if len(pts) < 3:
        return pts
    a, b = pts[0], pts[-1]
    ab = b - a
    length = np.linalg.norm(ab)
    if length < 1e-12:
        d = np.linalg.norm(pts - a, axis=1)
    else:
        d = np.abs(ab[0] * (pts[:, 1] - a[1]) - ab[1] * (pts[:, 0] - a[0])) / length
    k = int(np.argmax(d))
    if d[k] <= tol:
        return np.array([a, b])
    return np.r_[_dp(pts[:k + 1], tol)[:-1], _dp(pts[k:], tol)]


def signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
