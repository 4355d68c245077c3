"""Medial axis by Voronoi inner poles (Amenta, Choi & Kolluri's power crust, 2001).

The Voronoi vertices of a dense surface sample cluster near the medial axis.
For every sample ``p`` the *inner pole* is the farthest Voronoi vertex of its
cell on the inner side; equivalently, among the Delaunay tetrahedra incident to
``p``, the circumcentre ``c`` with the largest circumradius such that
``(c - p) · n < 0`` for the outward normal ``n`` (inside/outside decided by the
normals, as the seed paper does). The pole ball is empty (Delaunay property),
touches ``p`` and the three other tet vertices; the one farthest from ``p`` is
reported as the second feature point.

Qhull is slow (and on planar input pathologically slow) without a tiny jitter:
points are perturbed by ``MAT_QHULL_JITTER_FRACTION`` × the bbox diagonal
(DESIGN §5). Used as the normal-free reference of the shrinking ball in tests
and benchmarks and as ``mat_method="voronoi_poles"``.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import InvalidInput
from pipeline.medial.shrinking_ball import BallResult, check_oriented_points
from pipeline.tolerances import MAT_QHULL_JITTER_FRACTION

__all__ = ["voronoi_poles"]


def voronoi_poles(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    rng: np.random.Generator | None = None,
) -> BallResult:
    """Inner poles of an oriented sample.

    Parameters
    ----------
    points : (n, 3) float, mm.
    normals : (n, 3) float, outward (only their side matters).
    rng : source of the jitter (default: a fixed seed, so results are reproducible).

    Returns
    -------
    BallResult with one ball per point (``feature_index == -1`` if no incident
    tetrahedron has its circumcentre inside).
    """
    from scipy.spatial import Delaunay, QhullError

    pts, nrm = check_oriented_points(points, normals)
    rng = np.random.default_rng(0) if rng is None else rng
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    jittered = pts + (rng.random(pts.shape) - 0.5) * (2 * MAT_QHULL_JITTER_FRACTION * diag)
    try:
        tets = Delaunay(jittered, qhull_options="Qbb Qc Qz Q12").simplices.astype(np.int64)
    except QhullError as exc:
        raise InvalidInput(f"the sample is degenerate for a Delaunay tetrahedralisation: "
                           f"{str(exc).splitlines()[0]}") from exc
    centres, radii = _circumspheres(jittered[tets])
    n = len(pts)
    vert = tets.ravel()
    cc = np.repeat(centres, 4, axis=0)
    rr = np.repeat(radii, 4)
    inner = np.einsum("ij,ij->i", cc - pts[vert], nrm[vert]) < 0.0
    inside_box = np.all((cc >= lo - 1e-9 * diag) & (cc <= hi + 1e-9 * diag), axis=1)
    keep = inner & inside_box & np.isfinite(rr)
    vert, rr, tet_of = vert[keep], rr[keep], np.repeat(np.arange(len(tets)), 4)[keep]
    order = np.lexsort((rr, vert))  # by vertex, then radius: the last per vertex wins
    vert, tet_of = vert[order], tet_of[order]
    last = np.flatnonzero(np.r_[vert[1:] != vert[:-1], True])
    best_tet = np.full(n, -1, dtype=np.int64)
    best_tet[vert[last]] = tet_of[last]
    has = best_tet >= 0
    out_c = pts.copy()
    out_r = np.zeros(n)
    out_q = np.full(n, -1, dtype=np.int64)
    out_c[has] = centres[best_tet[has]]
    out_r[has] = np.linalg.norm(out_c[has] - pts[has], axis=1)
    corners = tets[best_tet[has]]
    far = np.argmax(np.linalg.norm(pts[corners] - pts[has][:, None], axis=2), axis=1)
    out_q[has] = corners[np.arange(len(corners)), far]
    return BallResult(centers=out_c, radii=out_r, feature_index=out_q, n_cold_restarts=0)


def _circumspheres(tet_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circumcentres (t, 3) and radii (t,) of (t, 4, 3) tetrahedra; inf radius if flat."""
    a = tet_points[:, 0]
    u, v, w = (tet_points[:, k] - a for k in (1, 2, 3))
    vw, wu, uv = np.cross(v, w), np.cross(w, u), np.cross(u, v)
    det = 2.0 * np.einsum("ij,ij->i", u, vw)
    num = (np.einsum("ij,ij->i", u, u)[:, None] * vw + np.einsum("ij,ij->i", v, v)[:, None] * wu
           + np.einsum("ij,ij->i", w, w)[:, None] * uv)
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = num / det[:, None]
    radii = np.linalg.norm(offset, axis=1)
    radii[~np.isfinite(radii)] = np.inf
    return a + np.nan_to_num(offset, nan=0.0, posinf=0.0, neginf=0.0), radii
