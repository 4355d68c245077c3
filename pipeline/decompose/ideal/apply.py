"""Ideal geometry into a reconstructed solid: exact bosses fused, exact holes cut, faces named.

Per hole, a plug (the cylinder r + w over the axial span in which rays at
r + w/2 run through the reconstruction's material) is fused first and the
exact cylinder r is cut after (a sleeve with inner radius r put its inner face
through the polygon vertices of a faceted hole: the fuse lost the base; a plug
over the input's extent stuck out of a thinner reconstruction), so that the hole comes out as one
complete cylinder of the detected radius whether the reconstruction's hole was
narrower or wider there (``BRepAlgoAPI_Fuse/Cut``, robust on every base tried,
DESIGN §5). Full bosses (coverage ≥ 300°) are fused as exact cylinders before
any hole is cut. The named faces are found on the result by geometry (type,
radius, axis; plane and outline), not by boolean history, so the names stay
right whatever the booleans split.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from pipeline.decompose.ideal import constants as C
from pipeline.decompose.ideal.primitives import Cylinder, Plane
from pipeline.kernels.faces import FaceSurface, face_surfaces, ray_crossings
from pipeline.kernels.occ import (
    BooleanFailed,
    as_compound,
    boolean,
    count_solids,
    cylinder_solid,
    shape_volume,
)
from pipeline.kernels.occ import Shape as TopoDS_Shape

__all__ = ["apply_primitives", "name_faces"]

_FULL_BOSS_DEG = 300.0
_PLUG_RAYS = 8


def apply_primitives(shape: TopoDS_Shape, primitives: tuple[Any, ...]
                     ) -> tuple[TopoDS_Shape, dict[str, list[Any]], list[str]]:
    """``shape`` with bosses and hole plugs fused, then holes cut; {name: [faces]}; warnings.

    All fuse tools go in one boolean and all cut tools in another (one boolean per
    primitive took ~6 s each on a 3000-face faceted base); if a batched boolean
    fails, the primitives are applied one by one and the failing ones left out.
    A boolean "fails" also when OCC reports success but the result is implausible
    (:func:`_plausible`): on the michell hub's polygonal solid the batched booleans
    returned 3 solids with 58 % of the volume missing, or a 0.003 mm3 sliver.
    """
    warnings: list[str] = []
    cyls = [p for p in primitives if isinstance(p, Cylinder)]
    holes = [c for c in cyls if c.is_hole]
    fuse = [(b.name, _cylinder(b, b.radius_mm, 0.0)) for b in cyls
            if b.kind == "boss" and b.coverage_deg >= _FULL_BOSS_DEG]
    for h in holes:
        span = _material_span(shape, h, h.radius_mm + 0.5 * _wall(h))
        if span is not None:
            fuse.append((h.name, _cylinder(h, h.radius_mm + _wall(h), 0.0, span)))
    cut = [(h.name, _cylinder(h, h.radius_mm, C.HOLE_OVERCUT_MM)) for h in holes]
    left_out: set[str] = set()  # a boss whose fuse or a hole whose cut failed
    volume = _Volumes()  # the cut's part is the fuse's result: measured once
    for tools, is_fuse in ((fuse, True), (cut, False)):
        if not tools:
            continue
        together = as_compound([t for _, t in tools])
        batched = _boolean(shape, together, fuse=is_fuse)
        if batched is not None and _plausible(shape, batched, together, fuse=is_fuse,
                                              volume=volume):
            shape = batched
            continue
        for name, tool in tools:
            single = _boolean(shape, tool, fuse=is_fuse)
            if single is None or not _plausible(shape, single, tool, fuse=is_fuse,
                                                volume=volume):
                defining = not is_fuse or not any(h.name == name for h in holes)
                if defining:
                    left_out.add(name)
                warnings.append(f"{name}: the {'fuse' if is_fuse else 'cut'} failed or broke "
                                "the solid; " + ("left out (its name is on no face)" if defining
                                                 else "the hole is cut without its plug"))
            else:
                shape = single
    # a primitive left out is named nowhere: not in the STEP, not in the FEA groups
    kept = tuple(p for p in primitives if p.name not in left_out)
    return shape, name_faces(shape, kept), warnings


class _Volumes:
    """:func:`shape_volume` of each shape it is asked about, measured once per shape
    object (the exact integration took 0.6 s per call on the motor mount's B-spline solid
    at load 5; the batched cut's part is the batched fuse's result)."""

    def __init__(self) -> None:
        self._known: list[tuple[TopoDS_Shape, float]] = []

    def __call__(self, shape: TopoDS_Shape) -> float:
        for known, v in self._known:
            if known is shape:
                return v
        v = shape_volume(shape)
        self._known.append((shape, v))
        return v


def _plausible(before: TopoDS_Shape, after: TopoDS_Shape, tool: TopoDS_Shape, *,
               fuse: bool, volume: Callable[[TopoDS_Shape], float] = shape_volume) -> bool:
    """Whether a boolean's result can be right: no more solids than before (a hole or
    a boss never splits a part), and the volume changed in the boolean's direction by
    at most the tool's volume (``C.BOOLEAN_VOLUME_SLACK`` of the part's for round-off).
    ``volume``: how volumes are measured (:class:`_Volumes` measures a shape once)."""
    n_after = count_solids(after)
    if n_after > count_solids(before) or n_after == 0:
        return False
    v0, v1, vt = volume(before), volume(after), volume(tool)
    slack = C.BOOLEAN_VOLUME_SLACK * abs(v0)
    change = v1 - v0 if fuse else v0 - v1
    return -slack <= change <= vt + slack


def _wall(hole: Cylinder) -> float:
    return min(C.SLEEVE_WALL_MAX_MM, C.SLEEVE_WALL_FRACTION * hole.radius_mm)


def name_faces(shape: TopoDS_Shape, primitives: tuple[Any, ...]) -> dict[str, list[Any]]:
    """{name: [faces of ``shape``]} for every primitive that has faces on it."""
    names: dict[str, list[Any]] = {}
    for fs in face_surfaces(shape):
        matches = [p for p in primitives
                   if (fs.kind == "cylinder" and isinstance(p, Cylinder)
                       and _same_cylinder(fs, p))
                   or (fs.kind == "plane" and isinstance(p, Plane) and _on_plane(fs, p))]
        if matches:
            # coaxial holes of one radius (two bosses on one bore): the nearest extent
            names.setdefault(_nearest_extent(fs, matches).name, []).append(fs.face)
    return names


def _nearest_extent(fs: FaceSurface, matches: list[Any]) -> Any:
    if len(matches) == 1 or not all(isinstance(m, Cylinder) for m in matches):
        return matches[0]
    centre = fs.centroid

    def gap(c: Cylinder) -> float:
        t = float((centre - c.axis_point) @ c.axis_dir)
        return max(c.extent_mm[0] - t, t - c.extent_mm[1], 0.0)

    return min(matches, key=gap)


def _same_cylinder(fs: FaceSurface, prim: Cylinder) -> bool:
    if abs(fs.radius_mm - prim.radius_mm) > C.NAME_MATCH_MM:
        return False
    if np.linalg.norm(np.cross(fs.axis_dir, prim.axis_dir)) > C.NAME_MATCH_RAD:
        return False
    off = fs.axis_point - prim.axis_point
    return float(np.linalg.norm(off - (off @ prim.axis_dir) * prim.axis_dir)) <= C.NAME_MATCH_MM


def _on_plane(fs: FaceSurface, prim: Plane) -> bool:
    if np.linalg.norm(np.cross(fs.axis_dir, prim.normal)) > 1e-3:
        return False
    centre = fs.centroid
    if abs((centre - prim.point) @ prim.normal) > C.PLANE_NAME_MATCH_MM:
        return False
    return _inside_convex(centre, prim)


def _inside_convex(p: np.ndarray, prim: Plane) -> bool:
    ring = prim.outline
    if len(ring) < 3:
        return False
    edges = np.roll(ring, -1, axis=0) - ring
    cross = np.cross(edges, p - ring) @ prim.normal
    return bool(np.all(cross >= -1e-6) or np.all(cross <= 1e-6))


def _material_span(shape: TopoDS_Shape, hole: Cylinder, radius: float,
                   ) -> tuple[float, float] | None:
    """The axial range (axis parameters) in which rays parallel to the axis at ``radius``
    all run through the shape's material around the hole's middle: a plug there never
    sticks out of this reconstruction (whose faces differ from the input's)."""
    e1 = np.cross(hole.axis_dir, [1.0, 0, 0] if abs(hole.axis_dir[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(hole.axis_dir, e1)
    t_mid = 0.5 * (hole.extent_mm[0] + hole.extent_mm[1])
    lo, hi = -np.inf, np.inf
    angles = 2 * np.pi * np.arange(_PLUG_RAYS) / _PLUG_RAYS
    origins = hole.axis_point + radius * (np.cos(angles)[:, None] * e1
                                          + np.sin(angles)[:, None] * e2)
    for ts in ray_crossings(shape, origins, hole.axis_dir):
        below = ts[ts <= t_mid]
        above = ts[ts > t_mid]
        if len(below) % 2 == 0 or not len(above):  # the ray's middle is not in material
            return None
        lo, hi = max(lo, float(below[-1])), min(hi, float(above[0]))
    return (lo, hi) if hi > lo else None


def _cylinder(c: Cylinder, radius: float, overcut: float,
              span: tuple[float, float] | None = None) -> TopoDS_Shape:
    t0, t1 = c.extent_mm if span is None else span
    base = c.axis_point + (t0 - overcut) * c.axis_dir
    return cylinder_solid(base, c.axis_dir, radius, t1 - t0 + 2 * overcut)


def _boolean(a: TopoDS_Shape, b: TopoDS_Shape, *, fuse: bool) -> TopoDS_Shape | None:
    """Fuse/cut with a fuzzy value, None where OCC fails (the caller then tries the
    primitives one by one, or leaves one out): a plug's end face nearly coplanar with the
    part's face (a decimated plate top 1e-6 mm off) otherwise leaves sliver faces without
    a mesh; a plug stopped short of the ends instead left the faceted wall's vertices on
    the cut cylinder (free edges)."""
    try:
        return boolean("fuse" if fuse else "cut", a, b, what="an ideal primitive",
                       fuzzy_mm=C.BOOLEAN_FUZZY_MM)
    except BooleanFailed:
        return None
