"""Ideal-geometry detection: which faces of the prepared surface are exact primitives.

With a non-design (and/or design-space) mesh, the candidate faces are those of
the proposal that coincide with the non-design surface (every vertex within
``REFERENCE_COINCIDENCE_MM`` of it): material the optimiser was not allowed to
touch. The design-space mesh alone marks the faces on the design-space
boundary (machined envelope faces). Primitives are then fitted to those faces
only, with tolerances loose enough for a voxel-mask reference. Without either
mesh every face is a candidate and the tight defaults apply.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from pipeline.core.distance import point_mesh_distance
from pipeline.core.mesh import Mesh
from pipeline.decompose.ideal import constants as C
from pipeline.decompose.ideal.fit import (
    SurfaceData,
    coverage_deg,
    fit_circle_on_axis,
    search_cylinder,
    search_plane,
)
from pipeline.decompose.ideal.primitives import Cylinder, Plane
from pipeline.progress import ProgressFn, guard

__all__ = ["detect_primitives", "coinciding_faces"]


def coinciding_faces(surface: Mesh, reference: Mesh, tol_mm: float) -> np.ndarray:
    """(m,) bool: faces of ``surface`` whose three vertices are within ``tol_mm`` of
    ``reference``'s surface."""
    d = point_mesh_distance(np.asarray(surface.vertices), reference)
    return np.all(d[surface.faces] <= tol_mm, axis=1)


def detect_primitives(
    surface: Mesh, *, design_space: Mesh | None = None, non_design: Mesh | None = None,
    fit_surface: Mesh | None = None,
    on_step: ProgressFn | None = None, tolerance_mm: float | None = None,
    angle_deg: float | None = None, min_cylinder_area_mm2: float = C.MIN_CYLINDER_AREA_MM2,
    min_plane_area_mm2: float = C.MIN_PLANE_AREA_MM2,
    min_coverage_deg: float = C.MIN_CYLINDER_COVERAGE_DEG,
    coincidence_mm: float = C.REFERENCE_COINCIDENCE_MM, seed: int = C.RANSAC_SEED,
) -> tuple[tuple[Any, ...], dict[str, Any]]:
    """Cylinders (holes, bosses) and planes on ``surface`` (closed, outward, mm).

    Returns the named primitives and the ``ideal_geometry`` report section.
    Tolerances default to the tight ones without a reference mesh, the loose
    ones on a coinciding region. A surface over ``MAX_FIT_FACES`` faces is fitted on
    ``fit_surface`` (a decimated copy of it, e.g. ``PrepareResult.fit_surface``), or on
    a copy decimated here when that is not given; face indices refer to ``surface``.
    """
    progress = guard(on_step)
    t0, cpu0 = time.perf_counter(), time.process_time()
    full = surface
    if surface.n_faces > C.MAX_FIT_FACES:
        # RANSAC cost grows with the face count; a 3x up-sampled corpus part (172k faces)
        # spent the whole time budget without finding its bore. Fit on a decimated copy,
        # then map the covered faces back to the input by nearest centroid.
        if fit_surface is not None and fit_surface.n_faces < full.n_faces:
            surface = fit_surface
        else:
            from pipeline.core.meshops import decimate

            surface = decimate(full, C.MAX_FIT_FACES)
    data = SurfaceData(surface)
    free = np.ones(surface.n_faces, bool)
    mode = "fit"
    refs = {"non_design": non_design, "design_space": design_space}
    if non_design is not None or design_space is not None:
        progress("ideal: coincidence", 0.05)
        mode = "non_design" if non_design is not None else "design_space"
        free = coinciding_faces(surface, refs[mode], coincidence_mm)  # type: ignore[arg-type]
    tol, ang = _tolerances(data, mode, tolerance_mm, angle_deg)
    n_candidate_faces = int(free.sum())
    rng = np.random.default_rng(seed)
    cos_tol = float(np.cos(np.radians(ang)))
    r_max = min(C.MAX_CYLINDER_RADIUS_MM, 0.25 * surface.bbox_diagonal_mm)
    cylinders: list[tuple[str, Any, float]] = []
    rejected = 0
    seedable = np.ones(surface.n_faces, bool)
    progress("ideal: cylinders", 0.2)
    # CPU seconds, not wall: on a loaded machine a wall-clock budget cut the search short
    # and made the result depend on the load
    deadline = time.process_time() + C.DETECTION_CPU_BUDGET_S
    while (len(cylinders) < C.RANSAC_MAX_PRIMITIVES and rejected < C.RANSAC_MAX_REJECTED
           and (free & seedable).any() and time.process_time() < deadline):
        fit = search_cylinder(data, free, rng, n_candidates=C.RANSAC_CANDIDATES, tol=tol,
                              cos_tol=cos_tol, r_min=C.MIN_CYLINDER_RADIUS_MM, r_max=r_max,
                              seedable=seedable, min_arc=0.9 * min_coverage_deg / 360.0)
        if fit is None:
            rejected += 1
            continue
        area = float(data.areas[fit.faces].sum())
        cover = coverage_deg(data, fit.faces, fit.point, fit.axis)
        if area < min_cylinder_area_mm2 or cover < min_coverage_deg:
            rejected += 1
            seedable[fit.faces] = False  # a rim or a partial arc: seed elsewhere next
            continue
        free[fit.faces] = False
        kind = "boss" if not fit.hole else (
            "bore" if fit.radius > C.BOLT_HOLE_MAX_RADIUS_MM else "hole")
        cylinders.append((kind, fit, cover))
    progress("ideal: planes", 0.6)
    planes: list[Any] = []
    rejected = 0
    # A gently curved surface is planar within the tolerance over small patches.
    plane_area = max(min_plane_area_mm2, C.MIN_PLANE_AREA_FRACTION * surface.area_mm2)
    while (len(planes) < C.RANSAC_MAX_PRIMITIVES and rejected < 3 and free.any()
           and time.process_time() < deadline + C.DETECTION_CPU_BUDGET_S / 2):
        pfit = search_plane(data, free, rng, n_candidates=C.RANSAC_CANDIDATES // 2, tol=tol,
                            cos_tol=cos_tol)
        if pfit is None or data.areas[pfit.faces].sum() < plane_area:
            rejected += 1
            continue
        free[pfit.faces] = False
        planes.append(pfit)
    cylinders = [(kind, _square_to_plane(data, fit, planes, tol), cover)
                 for kind, fit, cover in cylinders]
    unconfirmed: list[dict[str, Any]] = []
    if mode == "non_design" and any(kind == "boss" for kind, _, _ in cylinders):
        progress("ideal: bosses against the non-design region", 0.8)
        cylinders, unconfirmed = _confirmed_bosses(cylinders, non_design)  # type: ignore[arg-type]
    primitives = _named(data, cylinders, planes, mode)
    members: list[dict[str, Any]] = []
    if mode == "fit":
        primitives, members = _without_members(primitives)
    if surface is not full:
        primitives = _faces_on(full, surface, primitives)
    report = {"mode": mode, "staircase": data.staircase_fraction >= C.STAIRCASE_FRACTION,
              "tolerance_mm": tol, "angle_deg": ang,
              "min_cylinder_area_mm2": min_cylinder_area_mm2,
              "min_plane_area_mm2": plane_area, "min_coverage_deg": min_coverage_deg,
              "coincidence_mm": coincidence_mm if mode != "fit" else None,
              "n_candidate_faces": n_candidate_faces, "n_surface_faces": full.n_faces,
              "n_fit_faces": surface.n_faces,
              "primitives": [p.report() for p in primitives],
              "unconfirmed_bosses": unconfirmed, "members_not_bosses": members,
              "time_budget_exhausted": time.process_time() > deadline,
              "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - cpu0}
    return tuple(primitives), report


def _without_members(primitives: list[Any]) -> tuple[list[Any], list[dict[str, Any]]]:
    """The primitives without the "bosses" that are members of the optimised part: a
    round bar longer than ``MEMBER_LENGTH_PER_RADIUS`` radii found without a
    non-design region (a marching-cubes strut is an octagon close enough to a cylinder;
    fusing it as one added 7 % to the thin frame bridge and 19 % to a voxel frame of
    3 mm bars, where a real boss is a few radii long). Returns (kept, dropped ones' facts)."""
    kept, members = [], []
    for p in primitives:
        if isinstance(p, Cylinder) and p.kind == "boss" and \
                p.extent_mm[1] - p.extent_mm[0] > C.MEMBER_LENGTH_PER_RADIUS * p.radius_mm:
            members.append({"radius_mm": p.radius_mm,
                            "length_mm": p.extent_mm[1] - p.extent_mm[0]})
        else:
            kept.append(p)
    if members:  # names stay consecutive
        bosses = [p for p in kept if isinstance(p, Cylinder) and p.kind == "boss"]
        renamed = {id(p): f"boss_{k + 1}" for k, p in enumerate(bosses)}
        kept = [replace(p, name=renamed[id(p)]) if id(p) in renamed else p for p in kept]
    return kept, members


def _confirmed_bosses(cylinders: list[tuple[str, Any, float]], non_design: Mesh
                      ) -> tuple[list[tuple[str, Any, float]], list[dict[str, Any]]]:
    """The cylinders without the bosses the non-design region does not have: a boss is
    kept when the non-design mesh, fitted on its own, has a boss of the same axis
    (``COAXIAL_DEG``, axis lines within ``BOSS_MATCH_FRACTION`` r) and radius (within
    ``BOSS_MATCH_FRACTION``); the others are reported, not named."""
    reference, _ = detect_primitives(non_design)
    truth = [c for c in reference if isinstance(c, Cylinder) and c.kind == "boss"]
    kept, dropped = [], []
    for kind, fit, cover in cylinders:
        if kind != "boss" or any(_matches(fit, t) for t in truth):
            kept.append((kind, fit, cover))
            continue
        dropped.append({"radius_mm": round(float(fit.radius), 3),
                        "axis_dir": [round(float(v), 4) for v in fit.axis],
                        "point_mm": [round(float(v), 3) for v in fit.point],
                        "reason": "no boss of this axis and radius in the non-design region"})
    return kept, dropped


def _matches(fit: Any, boss: Cylinder) -> bool:
    if abs(float(np.asarray(fit.axis) @ boss.axis_dir)) < np.cos(np.radians(C.COAXIAL_DEG)):
        return False
    if abs(fit.radius - boss.radius_mm) > C.BOSS_MATCH_FRACTION * boss.radius_mm:
        return False
    offset = np.asarray(fit.point) - boss.axis_point
    off_axis = offset - (offset @ boss.axis_dir) * boss.axis_dir
    return bool(np.linalg.norm(off_axis) <= C.BOSS_MATCH_FRACTION * boss.radius_mm)


def _faces_on(full: Mesh, fitted: Mesh, primitives: list[Any]) -> list[Any]:
    """Primitives with ``faces`` re-indexed into ``full`` (nearest fitted face centroid)."""
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(fitted.triangles.mean(axis=1)).query(full.triangles.mean(axis=1))
    out = []
    for p in primitives:
        member = np.zeros(fitted.n_faces, bool)
        member[p.faces] = True
        out.append(replace(p, faces=np.flatnonzero(member[nearest])))
    return out


def _square_to_plane(data: SurfaceData, fit: Any, planes: list[Any], tol: float) -> Any:
    """A hole through a plate is square to it: the axis of a cylinder within
    ``SQUARE_TO_PLANE_DEG`` of a detected plane's normal, with an end on that plane, is
    set to the normal (a short hole's fitted axis tilts by several degrees on a rough
    surface), then centre and radius are refitted."""
    verts = data.mesh.vertices[np.unique(data.mesh.faces[fit.faces])]
    t = (verts - fit.point) @ fit.axis
    ends = [fit.point + t.min() * fit.axis, fit.point + t.max() * fit.axis]
    for plane in planes:
        if abs(plane.normal @ fit.axis) < np.cos(np.radians(C.SQUARE_TO_PLANE_DEG)):
            continue
        if min(abs((e - plane.point) @ plane.normal) for e in ends) > C.SQUARE_TO_PLANE_MM:
            continue
        axis = plane.normal if plane.normal @ fit.axis > 0 else -plane.normal
        point, radius, rms = fit_circle_on_axis(verts, fit.point, axis, fit.radius, tol)
        return replace(fit, point=point, axis=axis, radius=radius, rms=rms)
    return fit


def _tolerances(data: SurfaceData, mode: str, tolerance_mm: float | None,
                angle_deg: float | None) -> tuple[float, float]:
    """Fit tolerances: the tight defaults, loosened on a reference region and on a voxel
    staircase (whose corners lie up to ~0.7 voxel off the true surface)."""
    tol = C.FIT_TOLERANCE_MM if mode == "fit" else C.REFERENCE_FIT_TOLERANCE_MM
    ang = C.FIT_ANGLE_DEG if mode == "fit" else C.REFERENCE_FIT_ANGLE_DEG
    if data.staircase_fraction >= C.STAIRCASE_FRACTION:
        tol = max(tol, C.STAIRCASE_TOLERANCE_EDGES * data.median_edge)
        ang = max(ang, C.REFERENCE_FIT_ANGLE_DEG)
    return (tolerance_mm if tolerance_mm is not None else tol,
            angle_deg if angle_deg is not None else ang)


def _named(data: SurfaceData, cylinders: list[tuple[str, Any, float]], planes: list[Any],
           source: str) -> list[Any]:
    out: list[Any] = []
    by_kind: dict[str, list[Cylinder]] = {"hole": [], "bore": [], "boss": []}
    for kind, fit, cover in cylinders:
        axis = fit.axis if fit.axis[np.argmax(np.abs(fit.axis))] > 0 else -fit.axis
        verts = data.mesh.vertices[np.unique(data.mesh.faces[fit.faces])]
        t = (verts - fit.point) @ axis
        base = fit.point + t.min() * axis
        by_kind[kind].append(Cylinder(
            name="", kind=kind, axis_point=base, axis_dir=axis, radius_mm=fit.radius,
            extent_mm=(0.0, float(t.max() - t.min())), coverage_deg=cover, faces=fit.faces,
            rms_mm=fit.rms, area_mm2=float(data.areas[fit.faces].sum()), source=source))
    # a small hole on the axis of another hole or of a boss is a pin bore (lugs of a
    # clevis, a bore through a boss), any other a bolt hole; larger ones are bores
    pins = [c for c in by_kind["hole"]
            if _split_along_axis(data, c)
            or any(_coaxial(c, o) for o in by_kind["hole"] + by_kind["boss"] if o is not c)]
    by_name = {"bolt_hole": [c for c in by_kind["hole"] if not any(c is q for q in pins)],
               "pin_bore": pins, "bore": by_kind["bore"], "boss": by_kind["boss"]}
    for prefix, items in by_name.items():
        items.sort(key=lambda c: tuple(np.round(c.axis_point, 3)))
        for k, c in enumerate(items, 1):
            out.append(_renamed(c, f"{prefix}_{k}"))
    planes = sorted(planes, key=lambda p: tuple(np.round(p.point, 3)))
    for k, fit in enumerate(planes, 1):
        out.append(Plane(name=f"flange_{k}", point=fit.point, normal=fit.normal,
                         outline=_outline(data, fit.faces, fit.point, fit.normal),
                         faces=fit.faces, rms_mm=fit.rms,
                         area_mm2=float(data.areas[fit.faces].sum()), source=source))
    return out


def _split_along_axis(data: SurfaceData, c: Cylinder) -> bool:
    """Whether the hole's faces lie in two or more separate axial runs (one bore through
    the lugs of a clevis): a gap along the axis wider than ``PIN_GAP_FRACTION`` r."""
    t = (data.mesh.triangles[c.faces] - c.axis_point) @ c.axis_dir  # (k, 3) per corner
    lo, hi = t.min(axis=1), t.max(axis=1)
    order = np.argsort(lo)
    reach = np.maximum.accumulate(hi[order])  # the union of the faces' axial intervals
    gaps = lo[order][1:] - reach[:-1]
    return bool(len(gaps) and gaps.max() > C.PIN_GAP_FRACTION * c.radius_mm)


def _coaxial(a: Cylinder, b: Cylinder) -> bool:
    """Whether two cylinders share an axis line (within ``COAXIAL_DEG`` and
    ``COAXIAL_FRACTION`` of the smaller radius)."""
    if abs(float(a.axis_dir @ b.axis_dir)) < np.cos(np.radians(C.COAXIAL_DEG)):
        return False
    offset = b.axis_point - a.axis_point
    off_axis = offset - (offset @ a.axis_dir) * a.axis_dir
    return bool(np.linalg.norm(off_axis)
                <= C.COAXIAL_FRACTION * min(a.radius_mm, b.radius_mm))


def _renamed(c: Cylinder, name: str) -> Cylinder:
    return Cylinder(name, c.kind, c.axis_point, c.axis_dir, c.radius_mm, c.extent_mm,
                    c.coverage_deg, c.faces, c.rms_mm, c.area_mm2, c.source)


def _outline(data: SurfaceData, faces: np.ndarray, point: np.ndarray,
             normal: np.ndarray) -> np.ndarray:
    """(n, 3) convex outline of the faces' vertices projected on the plane."""
    verts = data.mesh.vertices[np.unique(data.mesh.faces[faces])]
    helper = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    uv = np.column_stack([(verts - point) @ e1, (verts - point) @ e2])
    try:
        hull = ConvexHull(uv)
    except Exception:  # noqa: BLE001 - collinear points: no outline
        return np.zeros((0, 3))
    ring = uv[hull.vertices]
    return point + ring[:, :1] * e1 + ring[:, 1:] * e2
