"""Plate members: the decomposition's sheets split at creases, merged where coplanar.

A decomposition sheet can hold several plates: a rib standing on a plate, the web of a
T-section, are joined to it across Y-junctions the labels did not close. Each sheet is
split where its medial surface creases: per medial point a normal (PCA of its
``NORMAL_NEIGHBOURS`` nearest points), medial edges kept between points whose normals
differ by less than ``CREASE_DEG`` and that are locally flat, connected components of
what is kept. Pieces that are coplanar neighbours (the two halves of a flange cut by the
web's junction) are merged again. A piece narrower than ``MIN_PLATE_WIDTH_RADII`` of its
radii is no plate (the 45° strips medial axes grow toward a voxel plate's edges).

Each plate is bounded by the faces of the part that face along its normal near its
medial points (:func:`plate_faces`): their projection is its footprint, which the
outline follows (:func:`footprint_loops`); where the plate meets a junction, the
footprint also covers half the junction balls, so neighbouring plates overlap and fuse
without a gap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.core.mesh import Mesh
from pipeline.decompose.sheets import Decomposition
from pipeline.medial.axis import MedialAxis
from pipeline.medial.classify import Label
from pipeline.reconstruct.analytical.sheet import Frame, sheet_frame, signed_area, simplify_ring

__all__ = ["Plate", "plates_of", "plate_faces", "footprint_loops", "Footprint"]

#: Points per PCA normal.
NORMAL_NEIGHBOURS = 24
#: Medial edges between normals further apart than this (degrees) are creases.
CREASE_DEG = 10.0
#: Points whose PCA least eigenvalue exceeds this fraction of the sum are not flat.
MAX_FLATNESS = 0.02
#: Pieces with fewer points are not members.
MIN_PIECE_POINTS = 30
#: Coplanar neighbours: normals within this (degrees), planes within one radius, point
#: sets within this many radii.
MERGE_NORMAL_DEG = 10.0
MERGE_GAP_RADII = 4.0
#: A plate is at least this many radii wide (see :func:`is_plate_sized`).
MIN_PLATE_WIDTH_RADII = 2.5
#: A face bounds a plate when its normal is within acos(this) of the plate's, its
#: centroid within ``FACE_REACH_RADII`` (in the plate's plane) of a medial point and
#: within ``FACE_OFFSET_RADII`` of that point's radius along the normal.
FACE_NORMAL_COS = 0.5
FACE_REACH_RADII = 2.5
FACE_OFFSET_RADII = 1.6
#: The footprint raster has about this many cells along its longer side.
FOOTPRINT_CELLS = 400
#: Junction balls next to a plate, to this fraction of their radius, extend its footprint.
JUNCTION_REACH_FRACTION = 0.5
#: Footprint loops smaller than this fraction of the outer loop's area are dropped.
MIN_LOOP_AREA_FRACTION = 1e-3


@dataclass(frozen=True, eq=False)
class Plate:
    """One plate member: its medial centres (k, 3) and radii (k,) mm, the decomposition
    sheets it comes from, its principal frame, and the junction balls beside it."""

    id: str
    sheets: tuple[int, ...]
    centers: np.ndarray
    radii: np.ndarray
    frame: Frame
    junction_centers: np.ndarray
    junction_radii: np.ndarray
    width_mm: float


@dataclass(frozen=True)
class Footprint:
    """A plate's footprint: loops (outer first, (n, 2) uv mm, counter-clockwise), area mm²,
    and the fold ratio (projected area of the faces on one side / footprint area)."""

    loops: list[np.ndarray]
    area_mm2: float
    fold_ratio: float


def plates_of(dec: Decomposition, axis: MedialAxis) -> list[Plate]:
    """The plate members of ``dec`` (every piece, plate-sized or not: see
    :attr:`Plate.width_mm`), largest first."""
    pieces: list[tuple[int, np.ndarray]] = []
    for k, sheet in enumerate(dec.sheets):
        if len(sheet.points) < MIN_PIECE_POINTS:
            continue
        pieces += [(k, sheet.points[idx]) for idx in _crease_pieces(sheet.centers, sheet.faces,
                                                                    sheet.points)]
    groups = _coplanar_groups([axis.centers[p] for _, p in pieces],
                              [axis.radii[p] for _, p in pieces])
    junction = np.flatnonzero(axis.labels == Label.JUNCTION)
    plates = []
    for group in groups:
        points = np.concatenate([pieces[i][1] for i in group])
        centers, radii = axis.centers[points], axis.radii[points]
        frame = sheet_frame(centers)
        uv = frame.uvw(centers)[:, :2]
        extent = np.percentile(uv, 98, axis=0) - np.percentile(uv, 2, axis=0)
        near = _near(axis.centers[junction], centers, 2.0 * float(np.median(radii)))
        plates.append(Plate("", tuple(sorted({pieces[i][0] for i in group})), centers, radii,
                            frame, axis.centers[junction[near]], axis.radii[junction[near]],
                            float(extent.min())))
    plates.sort(key=lambda p: -len(p.centers))
    return [Plate(f"plate_{k}", p.sheets, p.centers, p.radii, p.frame, p.junction_centers,
                  p.junction_radii, p.width_mm) for k, p in enumerate(plates)]


def is_plate_sized(plate: Plate) -> bool:
    """At least ``MIN_PLATE_WIDTH_RADII`` of its larger (90th percentile) radii wide: a
    cone of balls at a rod's flat end, whose radii fall to zero, is not a plate."""
    return plate.width_mm >= MIN_PLATE_WIDTH_RADII * float(np.percentile(plate.radii, 90))


def _crease_pieces(centers: np.ndarray, faces: np.ndarray, points: np.ndarray) -> list[np.ndarray]:
    """Index arrays (into ``centers``) of the flat, crease-free pieces of one sheet."""
    k = min(NORMAL_NEIGHBOURS, len(centers))
    _, nb = cKDTree(centers).query(centers, k=k)
    q = centers[nb] - centers[nb].mean(axis=1, keepdims=True)
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))
    normal = v[:, :, 0]
    flat = w[:, 0] / np.maximum(w.sum(axis=1), 1e-300) < MAX_FLATNESS
    lookup = np.full(int(points.max()) + 1, -1, np.int64)
    lookup[points] = np.arange(len(points))
    f = lookup[faces]
    e = np.r_[f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]
    keep = (np.abs((normal[e[:, 0]] * normal[e[:, 1]]).sum(axis=1))
            > np.cos(np.radians(CREASE_DEG))) & flat[e[:, 0]] & flat[e[:, 1]]
    graph = coo_matrix((np.ones(int(keep.sum())), (e[keep, 0], e[keep, 1])),
                       shape=(len(centers), len(centers)))
    _, label = connected_components(graph, directed=False)
    sizes = np.bincount(label)
    return [np.flatnonzero(label == c) for c in np.flatnonzero(sizes >= MIN_PIECE_POINTS)]


def _coplanar_groups(centers: list[np.ndarray], radii: list[np.ndarray]) -> list[list[int]]:
    """Groups of piece indices: pieces joined when coplanar and neighbouring."""
    frames = [sheet_frame(c) for c in centers]
    r = [float(np.median(x)) for x in radii]
    trees = [cKDTree(c) for c in centers]
    parent = list(range(len(centers)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    cos_merge = np.cos(np.radians(MERGE_NORMAL_DEG))
    for a in range(len(centers)):
        for b in range(a + 1, len(centers)):
            fa, fb = frames[a], frames[b]
            if abs(fa.n @ fb.n) < cos_merge:
                continue
            if abs((fb.origin - fa.origin) @ fa.n) > max(r[a], r[b]):
                continue
            gap, _ = trees[a].query(centers[b], k=1, distance_upper_bound=np.inf)
            if gap.min() <= MERGE_GAP_RADII * max(r[a], r[b]):
                parent[root(b)] = root(a)
    groups: dict[int, list[int]] = {}
    for i in range(len(centers)):
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def _near(points: np.ndarray, centers: np.ndarray, reach: float) -> np.ndarray:
    if len(points) == 0:
        return np.zeros(0, bool)
    d, _ = cKDTree(centers).query(points, k=1)
    return d <= reach


def plate_faces(mesh: Mesh, plate: Plate) -> np.ndarray:
    """Indices of ``mesh``'s faces that bound ``plate`` on either side (see the module
    docstring)."""
    tri = mesh.triangles
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    unit = cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)[:, None]
    frame = plate.frame
    facing = np.abs(unit @ frame.n) >= FACE_NORMAL_COS
    cand = np.flatnonzero(facing)
    uvw = frame.uvw(tri[cand].mean(axis=1))
    own = frame.uvw(plate.centers)
    d, nearest = cKDTree(own[:, :2]).query(uvw[:, :2], k=1)
    r = plate.radii[nearest]
    r_med = float(np.median(plate.radii))
    ok = (d <= FACE_REACH_RADII * r_med) & \
        (np.abs(uvw[:, 2] - own[nearest, 2]) <= FACE_OFFSET_RADII * r)
    return cand[ok]


def footprint_loops(mesh: Mesh, plate: Plate, faces: np.ndarray, tol_mm: float) -> Footprint:
    """The footprint of ``faces`` (and of the plate's junction balls) on the plate's
    plane: its largest connected part as simplified closed loops, its area and fold
    ratio. An empty footprint has no loops."""
    frame = plate.frame
    tri_uv = frame.uvw(mesh.vertices)[:, :2][mesh.faces[faces]]
    if len(faces) == 0:
        return Footprint([], 0.0, 0.0)
    lo, hi = tri_uv.reshape(-1, 2).min(axis=0), tri_uv.reshape(-1, 2).max(axis=0)
    if len(plate.junction_centers):
        j_uv = frame.uvw(plate.junction_centers)[:, :2]
        j_r = JUNCTION_REACH_FRACTION * plate.junction_radii
        lo, hi = np.minimum(lo, (j_uv - j_r[:, None]).min(axis=0)), \
            np.maximum(hi, (j_uv + j_r[:, None]).max(axis=0))
    cell = float(max(hi - lo)) / FOOTPRINT_CELLS
    origin = lo - 2 * cell
    shape = np.ceil((hi - origin) / cell).astype(int) + 3
    covered = np.zeros(tuple(shape), bool)
    _mark_triangles(covered, (tri_uv - origin) / cell - 0.5)
    if len(plate.junction_centers):
        _mark_discs(covered, (j_uv - origin) / cell - 0.5, j_r / cell)
    covered = ndimage.binary_closing(covered, iterations=1, border_value=0)
    label, n = ndimage.label(covered)
    if n == 0:
        return Footprint([], 0.0, 0.0)
    biggest = 1 + int(np.argmax(np.bincount(label.ravel())[1:]))
    part = label == biggest
    loops = _contours(part, origin, cell, tol_mm)
    area = float(part.sum()) * cell * cell
    cross = np.cross(tri_uv[:, 1] - tri_uv[:, 0], tri_uv[:, 2] - tri_uv[:, 0])
    one_side = 0.5 * max(float(cross.clip(min=0).sum()), float((-cross).clip(min=0).sum()))
    return Footprint(loops, area, one_side / max(area, 1e-9))


def _cells_of_boxes(lo: np.ndarray, hi: np.ndarray,
                    shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(owner, i, j): every cell centre of the boxes [lo, hi] (cell coordinates, (m, 2))
    inside the raster, with the index of its box."""
    first = np.clip(np.ceil(lo).astype(np.int64), 0, np.array(shape) - 1)
    last = np.clip(np.floor(hi).astype(np.int64), 0, np.array(shape) - 1)
    n = (last - first + 1).clip(min=0)
    count = n[:, 0] * n[:, 1]
    owner = np.repeat(np.arange(len(lo)), count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    width = np.maximum(n[owner, 1], 1)
    return owner, first[owner, 0] + local // width, first[owner, 1] + local % width


def _mark_triangles(covered: np.ndarray, tri: np.ndarray) -> None:
    """Set the cells whose centres lie in the triangles (m, 3, 2) (cell coordinates, cell
    centres at integers). Slivers that cover no centre leave gaps the caller's closing
    fills; marking their corners too grew the outline by half a cell (+0.6 % volume).

    Only the cells within one of each triangle's cross-section on each raster row are
    tested (:func:`_row_spans`): testing every cell of the bounding boxes took 8 s on a
    CAD box's 20,000 triangles, whose long slivers each span most of the raster."""
    owner, i, j = _row_spans(tri, covered.shape)
    p = np.column_stack([i, j]).astype(np.float64)
    t = tri[owner]
    side = [(t[:, (k + 1) % 3, 0] - t[:, k, 0]) * (p[:, 1] - t[:, k, 1])
            - (t[:, (k + 1) % 3, 1] - t[:, k, 1]) * (p[:, 0] - t[:, k, 0]) for k in range(3)]
    eps = 1e-9
    inside = ((side[0] >= -eps) & (side[1] >= -eps) & (side[2] >= -eps)) | \
        ((side[0] <= eps) & (side[1] <= eps) & (side[2] <= eps))
    covered[i[inside], j[inside]] = True


def _row_spans(tri: np.ndarray,
               shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(owner, i, j): the cells of each triangle's (m, 3, 2) (cell coordinates) bounding
    box within one column of its cross-section on their row: a superset of the cells whose
    centres it holds (the test's tolerance reaches ~1e-5 cells past a sliver's tip; a
    zero-area triangle is held to its box, as by the box-wide test), of size about its
    area + 3 x its rows."""
    y, x = tri[:, :, 0], tri[:, :, 1]
    top = np.array(shape) - 1
    first = np.clip(np.ceil(tri.min(axis=1)), 0, top).astype(np.int64)
    last = np.clip(np.floor(tri.max(axis=1)), 0, top).astype(np.int64)
    n = (last[:, 0] - first[:, 0] + 1).clip(min=0)
    owner = np.repeat(np.arange(len(tri)), n)
    row = first[owner, 0] + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    at = np.clip(row, y.min(axis=1)[owner], y.max(axis=1)[owner])
    lo, hi = np.full(len(row), np.inf), np.full(len(row), -np.inf)
    for k in range(3):
        ya, yb, xa, xb = (c[owner] for c in (y[:, k], y[:, (k + 1) % 3], x[:, k],
                                             x[:, (k + 1) % 3]))
        spans = (np.minimum(ya, yb) <= at) & (at <= np.maximum(ya, yb))
        flat = ya == yb
        cut = xa + (at - ya) * (xb - xa) / np.where(flat, 1.0, yb - ya)
        lo = np.where(spans, np.minimum(lo, np.where(flat, np.minimum(xa, xb), cut)), lo)
        hi = np.where(spans, np.maximum(hi, np.where(flat, np.maximum(xa, xb), cut)), hi)
    j0 = np.maximum(np.floor(np.clip(lo, -2.0, top[1] + 2.0)) - 1, first[owner, 1])
    j1 = np.minimum(np.ceil(np.clip(hi, -2.0, top[1] + 2.0)) + 1, last[owner, 1])
    m = (j1 - j0 + 1).clip(min=0).astype(np.int64)
    pair = np.repeat(np.arange(len(row)), m)
    col = j0.astype(np.int64)[pair] + np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)
    return owner[pair], row[pair], col


def _mark_discs(covered: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> None:
    """Set the cells whose centres lie in the discs (cell coordinates)."""
    owner, i, j = _cells_of_boxes(centers - radii[:, None], centers + radii[:, None],
                                  covered.shape)
    inside = (i - centers[owner, 0]) ** 2 + (j - centers[owner, 1]) ** 2 <= radii[owner] ** 2
    covered[i[inside], j[inside]] = True


def _contours(part: np.ndarray, origin: np.ndarray, cell: float, tol_mm: float) -> list[np.ndarray]:
    from skimage.measure import find_contours

    rings = []
    for c in find_contours(np.pad(part, 1).astype(float), 0.5):
        ring = (c[:-1] - 1 + 0.5) * cell + origin
        ring = simplify_ring(ring, tol_mm)
        if len(ring) >= 3:
            rings.append(ring)
    if not rings:
        return []
    areas = np.array([signed_area(r) for r in rings])
    outer = float(np.abs(areas).max())
    order = [i for i in np.argsort(-np.abs(areas))
             if abs(areas[i]) >= MIN_LOOP_AREA_FRACTION * outer]
    return [rings[i] if areas[i] > 0 else rings[i][::-1] for i in order]
