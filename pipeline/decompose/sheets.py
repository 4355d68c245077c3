"""Stage — decompose: the medial surface split into sheets and struts (DESIGN §3.5).

Input: a :class:`pipeline.medial.axis.MedialAxis` (points labelled SHEET /
JUNCTION / BOUNDARY / CURVE by contact groups, seed thesis §2.2.2; medial
faces from the input triangulation).

- *Sheets*: connected sets of medial faces none of whose corners lies on a
  Y-junction curve (so junction curves cut sheets apart) or is a curve point, joined across shared
  edges; each with its boundary loops (chains of edges used by one sheet face),
  every loop marked ``junction`` where it runs along a Y-junction curve or
  ``boundary`` where it is a free sheet rim, and its radius field (the balls'
  radii at its points).
- *Struts*: connected sets of CURVE points (linked by medial edges or by
  proximity), ordered along their principal direction, with their radii.

All indices refer to the medial axis's points. The result is serialisable
(:meth:`Decomposition.to_npz_bytes` / :meth:`Decomposition.from_npz_bytes`).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.core.topology import boundary_loops
from pipeline.core.unique import unique_int_rows, unique_ints
from pipeline.errors import InvalidInput
from pipeline.medial.axis import MedialAxis
from pipeline.medial.classify import Label

__all__ = ["Sheet", "Strut", "Decomposition", "decompose", "MIN_SHEET_FACES",
           "MIN_STRUT_POINTS"]

#: Sheets with fewer medial faces, struts with fewer points, are dropped (reported).
MIN_SHEET_FACES = 10
MIN_STRUT_POINTS = 5
#: Curve points closer than this × their median spacing belong to one strut.
STRUT_LINK_SPACING = 2.5
#: ... or closer than this × their median radius.
STRUT_LINK_RADIUS = 0.75
_SCHEMA = 1


def _ro(a: Any, dtype: Any) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class Sheet:
    """points : (k,) medial point indices; faces : (f, 3) medial point indices;
    centers : (k, 3) mm; radii : (k,) mm (the radius field, half the local thickness);
    loops : boundary loops, each (n,) point indices in order; loop_kinds : per loop
    ``junction`` or ``boundary``; loop_closed : per loop, whether the chain closes."""

    points: np.ndarray
    faces: np.ndarray
    centers: np.ndarray
    radii: np.ndarray
    loops: tuple[np.ndarray, ...] = ()
    loop_kinds: tuple[str, ...] = ()
    loop_closed: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        for name, dt in (("points", np.int64), ("faces", np.int64), ("centers", np.float64),
                         ("radii", np.float64)):
            object.__setattr__(self, name, _ro(getattr(self, name), dt))
        object.__setattr__(self, "loops", tuple(_ro(lp, np.int64) for lp in self.loops))

    @property
    def area_mm2(self) -> float:
        """Footprint area on the sheet's principal plane (mm^2): cells of 1.5 median
        medial edges holding a point. (The medial faces of a plate's two sides overlap
        after merging, so their summed area counts the sheet about twice.)"""
        return _footprint_area(self.centers, self.points, self.faces)


@dataclass(frozen=True, eq=False)
class Strut:
    """points : (k,) medial point indices ordered along the strut; centers (k, 3);
    radii (k,) mm."""

    points: np.ndarray
    centers: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        for name, dt in (("points", np.int64), ("centers", np.float64), ("radii", np.float64)):
            object.__setattr__(self, name, _ro(getattr(self, name), dt))

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(np.diff(self.centers, axis=0), axis=1).sum())


@dataclass(frozen=True, eq=False)
class Decomposition:
    """Sheets and struts of a medial axis, and the stage report."""

    sheets: tuple[Sheet, ...] = ()
    struts: tuple[Strut, ...] = ()
    report: dict[str, Any] = field(default_factory=dict)

    def radii_scaled(self, scale: float) -> Decomposition:
        """The same sheets and struts with every radius × ``scale`` (a thickness variant:
        the balls keep their centres, so the decomposition keeps its members)."""
        sheets = tuple(replace(s, radii=s.radii * scale) for s in self.sheets)
        struts = tuple(replace(t, radii=t.radii * scale) for t in self.struts)
        return Decomposition(sheets, struts, dict(self.report, radii_scaled_by=scale))

    def to_npz_bytes(self) -> bytes:
        """Compressed npz of every array plus a JSON header (schema, loop kinds, report)."""
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {"schema": _SCHEMA, "sheets": [], "n_struts": len(self.struts),
                                "report": self.report}
        for k, s in enumerate(self.sheets):
            for name in ("points", "faces", "centers", "radii"):
                arrays[f"sheet{k}.{name}"] = getattr(s, name)
            for j, loop in enumerate(s.loops):
                arrays[f"sheet{k}.loop{j}"] = loop
            meta["sheets"].append({"kinds": list(s.loop_kinds), "closed": list(s.loop_closed)})
        for k, t in enumerate(self.struts):
            for name in ("points", "centers", "radii"):
                arrays[f"strut{k}.{name}"] = getattr(t, name)
        buf = io.BytesIO()
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
        np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
        return buf.getvalue()

    @classmethod
    def from_npz_bytes(cls, data: bytes) -> Decomposition:
        """Inverse of :meth:`to_npz_bytes`; ``InvalidInput`` on foreign bytes."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                meta = json.loads(npz["meta"].tobytes().decode())
                if meta.get("schema") != _SCHEMA:
                    raise InvalidInput(f"decomposition schema {meta.get('schema')} unknown")
                sheets = []
                for k, sm in enumerate(meta["sheets"]):
                    loops = tuple(npz[f"sheet{k}.loop{j}"] for j in range(len(sm["kinds"])))
                    sheets.append(Sheet(
                        points=npz[f"sheet{k}.points"], faces=npz[f"sheet{k}.faces"],
                        centers=npz[f"sheet{k}.centers"], radii=npz[f"sheet{k}.radii"],
                        loops=loops, loop_kinds=tuple(sm["kinds"]),
                        loop_closed=tuple(bool(c) for c in sm["closed"])))
                struts = tuple(Strut(*(npz[f"strut{k}.{n}"] for n in
                                       ("points", "centers", "radii")))
                               for k in range(meta["n_struts"]))
        except (OSError, KeyError, ValueError) as exc:
            raise InvalidInput(f"not a decomposition npz: {exc}") from exc
        return cls(tuple(sheets), struts, meta["report"])


def decompose(axis: MedialAxis) -> Decomposition:
    """Sheets and struts of ``axis`` (see the module docstring)."""
    labels = axis.labels
    faces = axis.faces
    # Junction curves cut sheets apart; curve (strut core) points belong to struts.
    off_sheet = (labels == Label.JUNCTION) | (labels == Label.CURVE)
    ok = ~np.any(off_sheet[faces], axis=1) if len(faces) else np.zeros(0, bool)
    sheet_faces = faces[ok]
    neighbours_junction = _touches_junction(axis)
    sheets, dropped_sheets = [], 0
    for comp in _face_components(sheet_faces, axis.n_points):
        if len(comp) < MIN_SHEET_FACES:
            dropped_sheets += 1
            continue
        f = sheet_faces[comp]
        pts = unique_ints(f)[0]
        loops, closed = boundary_loops(f)
        kinds = tuple("junction" if neighbours_junction[lp].mean() > 0.5 else "boundary"
                      for lp in loops)
        sheets.append(Sheet(pts, f, axis.centers[pts], axis.radii[pts], tuple(loops), kinds,
                            tuple(closed)))
    sheets.sort(key=lambda s: -s.area_mm2)
    struts, dropped_struts = _struts(axis)
    total = _area(axis.centers, np.arange(axis.n_points), faces) if len(faces) else 0.0
    sheet_face_area = [_area(s.centers, s.points, s.faces) for s in sheets]
    report = {
        "n_sheets": len(sheets), "n_struts": len(struts),
        "dropped_small_sheets": dropped_sheets, "dropped_small_struts": dropped_struts,
        "sheet_area_mm2": [round(s.area_mm2, 2) for s in sheets],
        "largest_sheet_area_fraction": round(sheet_face_area[0] / total, 4)
        if sheets and total > 0 else 0.0,
        "sheet_points_fraction": round(sum(len(s.points) for s in sheets)
                                       / max(axis.n_points, 1), 4),
        "strut_points_fraction": round(sum(len(t.points) for t in struts)
                                       / max(axis.n_points, 1), 4),
        "strut_length_mm": [round(t.length_mm, 2) for t in struts],
        "sheet_thickness_mm": [[round(2 * float(s.radii.min()), 3),
                                round(2 * float(np.median(s.radii)), 3),
                                round(2 * float(s.radii.max()), 3)] for s in sheets],
    }
    return Decomposition(tuple(sheets), tuple(struts), report)


def _touches_junction(axis: MedialAxis) -> np.ndarray:
    """(k,) bool: point is a junction point or shares a medial edge with one."""
    out = axis.labels == Label.JUNCTION
    if len(axis.faces):
        f = axis.faces
        jf = np.any(out[f], axis=1)
        hit = np.zeros(axis.n_points, bool)
        hit[f[jf].ravel()] = True
        out = out | hit
    return out


def _face_components(faces: np.ndarray, n_points: int) -> list[np.ndarray]:
    """Face index arrays of the edge-connected components of ``faces`` (not
    :func:`pipeline.core.topology.face_components`, which joins faces through a shared
    vertex: sheets that meet at one point stay separate sheets here)."""
    if len(faces) == 0:
        return []
    m = len(faces)
    edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(m), 3)
    key = edges[:, 0] * n_points + edges[:, 1]
    order = np.argsort(key, kind="stable")
    same = key[order][1:] == key[order][:-1]
    a, b = owner[order][:-1][same], owner[order][1:][same]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    n, comp = connected_components(graph, directed=False)
    order = np.argsort(comp, kind="stable")
    splits = np.flatnonzero(np.diff(comp[order])) + 1
    return [np.sort(c) for c in np.split(order, splits)]


def _struts(axis: MedialAxis) -> tuple[list[Strut], int]:
    idx = np.flatnonzero(axis.labels == Label.CURVE)
    if len(idx) < MIN_STRUT_POINTS:
        return [], int(len(idx) > 0)
    pts = axis.centers[idx]
    tree = cKDTree(pts)
    d, _ = tree.query(pts, k=2)
    spacing = float(np.median(d[:, 1])) if len(pts) > 1 else 0.0
    # Curve points cluster (a tube's ring of samples merges into one core point), so the
    # nearest-neighbour spacing alone under-links them: also link within a radius fraction.
    link = max(STRUT_LINK_SPACING * spacing, STRUT_LINK_RADIUS * float(np.median(axis.radii[idx])))
    pairs = tree.query_pairs(max(link, 1e-9), output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(idx), len(idx)))
    _, comp = connected_components(graph, directed=False)
    struts, dropped = [], 0
    for c in unique_ints(comp)[0]:
        members = np.flatnonzero(comp == c)
        if len(members) < MIN_STRUT_POINTS:
            dropped += 1
            continue
        p = pts[members]
        centre = p.mean(axis=0)
        direction = np.linalg.svd(p - centre, full_matrices=False)[2][0]
        order = members[np.argsort((p - centre) @ direction)]
        struts.append(Strut(idx[order], axis.centers[idx[order]], axis.radii[idx[order]]))
    return struts, dropped


def _footprint_area(centers: np.ndarray, points: np.ndarray, faces: np.ndarray) -> float:
    if len(centers) < 3 or len(faces) == 0:
        return 0.0
    lookup = np.full(int(max(points.max(), faces.max())) + 1, -1, np.int64)
    lookup[points] = np.arange(len(points))
    tri = centers[lookup[faces]]
    edge = float(np.median(np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1)))
    cell = 1.5 * max(edge, 1e-9)
    origin = centers.mean(axis=0)
    _, _, vt = np.linalg.svd(centers - origin, full_matrices=False)
    samples = np.r_[centers, tri.mean(axis=1)] - origin
    uv = np.floor(np.column_stack([samples @ vt[0], samples @ vt[1]]) / cell).astype(np.int64)
    return float(len(unique_int_rows(uv)[0]) * cell * cell)


def _area(centers: np.ndarray, points: np.ndarray, faces: np.ndarray) -> float:
    if len(faces) == 0:
        return 0.0
    lookup = np.full(int(max(points.max(), faces.max())) + 1, -1, np.int64)
    lookup[points] = np.arange(len(points))
    tri = centers[lookup[faces]]
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                      axis=1).sum())
