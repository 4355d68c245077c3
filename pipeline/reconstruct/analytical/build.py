"""The analytical strategy (seed paper, strategy 1, automated): thickened B-spline sheets.

Built for plate-like ("non-beam-like") parts. Every plate-sized member of the
decomposition (:mod:`.plates`: sheets split at creases, coplanar neighbours merged)
becomes one B-spline mid-surface, the solid between mid ± r(u, v)·n trimmed to the
member's footprint, which reaches half-way into the junction balls beside it so that
neighbours overlap (:mod:`.sheet`); struts become variable-radius sweeps (:mod:`.strut`).
The members are fused one by one (each fuse checked: one solid, a volume between the
larger part and the sum; a failure names the member), faces on the same surface are
unified, and the judge fuses/cuts the ideal geometry. A handful of faces, each an
editable feature.

It refuses quickly (milliseconds after the decomposition) and says why: several
bodies; no plate-sized member and too few strut points; members whose volume estimate
cannot land within the volume gate (:mod:`.members`). It stops once it has spent its
CPU budget (:class:`.members.CpuBudget`), and a member whose surface folds over its
plane, or whose trimmed slab OCC gets wrong, is refused with its id.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from pipeline.decompose.ideal import Cylinder
from pipeline.errors import ReconstructionFailed
from pipeline.kernels.occ import boolean, count_solids, shape_volume, unify_faces
from pipeline.progress import ProgressFn
from pipeline.reconstruct.analytical.members import (
    CpuBudget,
    Member,
    refuse_by_volume,
    strut_member,
)
from pipeline.reconstruct.analytical.plates import (
    Footprint,
    Plate,
    footprint_loops,
    is_plate_sized,
    plate_faces,
    plates_of,
)
from pipeline.reconstruct.analytical.sheet import OUTLINE_TOLERANCE_FRACTION, thick_sheet
from pipeline.reconstruct.analytical.strut import strut_solid
from pipeline.reconstruct.contract import ReconstructInputs, StrategyRefused, StrategyResult
from pipeline.reconstruct.gates import Judge

__all__ = ["analytical", "MAX_STRUT_POINT_FRACTION", "MAX_FOLD_RATIO"]

#: Struts are swept and united with the plates when they carry more than this fraction.
MAX_STRUT_POINT_FRACTION = 0.05
#: Without a plate-sized member, struts alone are built when they carry at least this.
MIN_STRUT_ONLY_FRACTION = 0.3
#: Struts shorter than this many mean radii are not swept (a knot, not a member).
MIN_STRUT_LENGTH_RADII = 3.0
#: ... or whose path is longer than this many times its extent (curve points spread over a
#: thin perforated shell: the curved shell panel's "strut" ran 37,640 mm over 64 mm).
MAX_STRUT_PATH_RATIO = 3.0
#: ... or carrying less than this fraction of the medial points (a stray few).
MIN_STRUT_POINT_SHARE = 0.02
#: A plate whose faces on one side project to more than this × its footprint folds.
MAX_FOLD_RATIO = 1.15
#: Plates estimated to hold less than this fraction of the input are not built (the
#: disc a rod's flat end grows: its slab was 93 mm³, and OCC's common lost it).
MIN_PLATE_VOLUME_FRACTION = 0.01
#: Medial points within this many radii of a detected hole's wall are left out of the
#: plate's fit (see :func:`_away_from_holes`).
HOLE_CLEARANCE_RADII = 1.5
#: Samples per hole rim of a thickness variant's fit (see :func:`_pinned_hole_rims`).
RIM_SAMPLES = 24
#: A fuse's volume must lie within this relative slack of [larger part, sum of parts].
FUSE_VOLUME_SLACK = 0.01


def analytical(inputs: ReconstructInputs, judge: Judge,
               progress: ProgressFn) -> StrategyResult:
    """Build, judge and return the members' solid (raises :class:`StrategyRefused` with
    the reason and the members when the part is not plate-like, the members' volume
    estimate misses the input's, the CPU budget is spent or a member's build fails)."""
    t0 = time.perf_counter()
    progress("check", 0.0)
    plan = _plan_or_refuse(inputs)
    details = plan.details
    budget = CpuBudget(inputs.mesh.n_faces, details)
    parts: list[tuple[str, Any]] = []
    for k, (plate, footprint) in enumerate(plan.plates):
        progress(f"build sheet {plate.id}", 0.1 + 0.3 * k / max(len(plan.plates), 1))
        budget.check(f"the members before {plate.id}")
        outline = [footprint.loops[0], *_not_ideal_holes(footprint.loops[1:], plate, inputs)]
        keep = _away_from_holes(plate, inputs)
        centers, radii = _pinned_hole_rims(plate, keep, inputs)
        parts.append((plate.id, _refused_with(details, plate.id, thick_sheet, centers, radii,
                                              plate.frame, outline)))
    progress("build struts", 0.4)
    for member, strut in plan.struts:
        budget.check(f"the members before {member.id}")
        parts.append((member.id, _refused_with(details, member.id, strut_solid,
                                               strut.centers, strut.radii)))
    budget.check("the members' build")
    solid = unify_faces(_fused(parts, details, budget))
    report: dict[str, Any] = {"n_sheets_built": len(plan.plates),
                              "n_struts_built": len(plan.struts),
                              "seconds_build": time.perf_counter() - t0, **details}
    progress("judge", 0.5)
    budget.check("the build, before the judge")
    judged = judge(solid, pcurves=True, full=False)
    budget.check("the judge's solid gates")
    judged = judge.finish(judged)
    report["cpu_seconds"] = round(budget.spent_s, 2)
    attempt = {"params": {"plates": len(plan.plates), "struts": len(plan.struts)},
               "gates": judged.gates_as_dicts(), "seconds": judged.seconds, **details}
    return StrategyResult(judged, attempts=(attempt,), details=report)


class _Plan:
    """What the strategy builds: plates with their footprints, struts with their members,
    and the JSON-ready details (every member, built or not and why)."""

    def __init__(self, plates: list[tuple[Plate, Footprint]], struts: list[tuple[Member, Any]],
                 members: list[Member]) -> None:
        self.plates = plates
        self.struts = struts
        self.details: dict[str, Any] = {"members": [m.as_dict() for m in members]}


def _plan_or_refuse(inputs: ReconstructInputs) -> _Plan:
    """The members to build; refuses, in milliseconds, a part that is not one body, has no
    member to build, or whose built members' volume estimate cannot land within the
    volume gate (:func:`.members.refuse_by_volume`)."""
    dec = inputs.decomposition
    if len(inputs.bodies) != 1:
        raise ReconstructionFailed(f"not sheet-like: {len(inputs.bodies)} bodies (the analytical "
                                   "strategy builds one part).")
    if dec is None or inputs.medial is None or (not dec.sheets and not dec.struts):
        raise ReconstructionFailed("not sheet-like: the medial axis has neither sheet nor strut.")
    n_points = inputs.medial.n_points
    tol = OUTLINE_TOLERANCE_FRACTION * inputs.reference.bbox_diagonal_mm
    plates, plate_members = [], []
    for plate in plates_of(dec, inputs.medial):
        member, footprint = _plate_plan(plate, inputs, tol)
        plate_members.append(member)
        if member.built and footprint is not None:
            plates.append((plate, footprint))
    strut_share = sum(len(t.points) for t in dec.struts) / max(n_points, 1)
    struts = [_strut_plan(k, t, n_points) for k, t in enumerate(dec.struts)]
    if plates and strut_share <= MAX_STRUT_POINT_FRACTION:
        why_not = (f"the struts carry {100 * strut_share:.1f} % of the medial points (swept "
                   f"above {100 * MAX_STRUT_POINT_FRACTION:.0f} %)")
        struts = [m.skipped(why_not) if m.built else m for m in struts]
    elif not plates and strut_share < MIN_STRUT_ONLY_FRACTION:
        why_not = (f"no plate-sized member, and the struts carry {100 * strut_share:.0f} % of "
                   f"the medial points (alone: {100 * MIN_STRUT_ONLY_FRACTION:.0f} %)")
        struts = [m.skipped(why_not) if m.built else m for m in struts]
    members = [*plate_members, *struts]
    plan = _Plan(plates, [(m, dec.struts[int(m.id.split("_")[1])]) for m in struts if m.built],
                 members)
    volume = abs(inputs.reference.volume_mm3)
    if not plan.plates and not plan.struts:
        raise StrategyRefused(
            f"not sheet-like: no member to build (none of {len(plate_members)} sheet pieces is "
            f"a plate; {len(dec.struts)} struts carry {100 * strut_share:.0f} % of the medial "
            f"points); volume estimate 0 mm³ of the input's {volume:.0f} mm³", plan.details)
    refuse_by_volume(members, volume, plan.details)
    return plan


def _plate_plan(plate: Plate, inputs: ReconstructInputs,
                tol: float) -> tuple[Member, Footprint | None]:
    """The member of ``plate`` with its footprint's area × median thickness, skipped when
    it is no plate (too narrow: then no footprint is computed; no footprint; folded)."""
    r_med = float(np.median(plate.radii))
    member = Member(plate.id, "sheet", int(len(plate.centers)), 0.0,
                    2.0 * float(np.mean(plate.radii)), 0.0)
    if not is_plate_sized(plate):
        return member.skipped(f"a strip {plate.width_mm:.1f} mm wide, not a plate"), None
    footprint = footprint_loops(inputs.mesh, plate, plate_faces(inputs.mesh, plate), tol)
    member = replace(member, size=footprint.area_mm2,
                     volume_mm3=footprint.area_mm2 * 2.0 * r_med)
    if not footprint.loops:
        return member.skipped("no faces of the part bound it"), footprint
    if member.volume_mm3 < MIN_PLATE_VOLUME_FRACTION * abs(inputs.reference.volume_mm3):
        return member.skipped(f"holds less than {100 * MIN_PLATE_VOLUME_FRACTION:g} % of the "
                              "part's volume"), footprint
    if footprint.fold_ratio > MAX_FOLD_RATIO:
        return member.skipped(f"its surface folds over its plane (one side projects to "
                              f"{footprint.fold_ratio:.2f}x the footprint, limit "
                              f"{MAX_FOLD_RATIO})"), footprint
    return member, footprint


def _strut_plan(k: int, strut: Any, n_points: int) -> Member:
    """The member of strut ``k``, skipped when it is a knot or a stray few points."""
    member = strut_member(k, strut)
    extent = float(np.ptp((strut.centers - strut.centers.mean(axis=0))
                          @ np.linalg.svd(strut.centers - strut.centers.mean(axis=0),
                                          full_matrices=False)[2][0]))
    if strut.length_mm > MAX_STRUT_PATH_RATIO * max(extent, 1e-9):
        return member.skipped(f"not a curve: its ordered points zigzag {strut.length_mm:.0f} mm "
                              f"over a {extent:.0f} mm extent (a 2-D set of curve points)")
    if strut.length_mm < MIN_STRUT_LENGTH_RADII * strut.radii.mean():
        return member.skipped(f"shorter than {MIN_STRUT_LENGTH_RADII:g} mean radii")
    if len(strut.points) < MIN_STRUT_POINT_SHARE * n_points:
        return member.skipped(f"fewer than {100 * MIN_STRUT_POINT_SHARE:g} % of the medial "
                              "points")
    return member


def _refused_with(details: dict[str, Any], member_id: str, build: Callable[..., Any],
                  *args: Any) -> Any:
    """``build(*args)``; a ReconstructionFailed it raises becomes a StrategyRefused naming
    ``member_id``, with ``details``."""
    try:
        return build(*args)
    except ReconstructionFailed as exc:
        raise StrategyRefused(f"member {member_id}: {exc.message}", details) from exc


def _fused(parts: list[tuple[str, Any]], details: dict[str, Any], budget: CpuBudget) -> Any:
    """The members fused one by one, each fuse checked (one solid; volume between the
    larger part's and the sum); a failed fuse refuses with the member's id."""
    shape, volume = parts[0][1], shape_volume(parts[0][1])
    for member_id, part in parts[1:]:
        budget.check(f"the fuses before {member_id}")
        v_part = shape_volume(part)
        fused = _refused_with(details, member_id, lambda a, b: boolean(
            "fuse", a, b, what="it and the members before it"), shape, part)
        v = shape_volume(fused)
        n = count_solids(fused)
        if n != 1 or not (1 - FUSE_VOLUME_SLACK) * max(volume, v_part) <= v \
                <= (1 + FUSE_VOLUME_SLACK) * (volume + v_part):
            raise StrategyRefused(
                f"member {member_id}: its fuse gave {n} solids of {v:.0f} mm³ (the members "
                f"before it {volume:.0f} mm³, it {v_part:.0f} mm³): it does not overlap them",
                details)
        shape, volume = fused, v
    return shape


def _holes_across(plate: Plate, inputs: ReconstructInputs) -> list[Cylinder]:
    """The detected holes through ``plate`` (axis within 25° of its normal)."""
    return [p for p in inputs.ideal.primitives if isinstance(p, Cylinder)
            and p.is_hole and abs(p.axis_dir @ plate.frame.n) > 0.9]


def _away_from_holes(plate: Plate, inputs: ReconstructInputs) -> np.ndarray:
    """(k,) bool: the plate's medial points farther than ``HOLE_CLEARANCE_RADII`` radii
    from every detected hole's wall. The balls around a hole shrink into its wall, so the
    fitted faces dipped there and the judge's hole plug stuck out of them; the fit fills
    the hole's ring from the points around it instead (the ideal hole is cut after)."""
    keep = np.ones(len(plate.centers), bool)
    uv = plate.frame.uvw(plate.centers)[:, :2]
    clearance = HOLE_CLEARANCE_RADII * float(np.median(plate.radii))
    for hole in _holes_across(plate, inputs):
        axis = plate.frame.uvw(hole.axis_point[None])[0, :2]
        keep &= np.linalg.norm(uv - axis, axis=1) > hole.radius_mm + clearance
    return keep if keep.sum() >= 16 else np.ones(len(plate.centers), bool)


def _pinned_hole_rims(plate: Plate, keep: np.ndarray,
                      inputs: ReconstructInputs) -> tuple[np.ndarray, np.ndarray]:
    """The plate's fit samples: its points away from the holes and, in a thickness variant
    (s != 1), a ring of samples at each hole's rim with the parent's radius (r / s): the
    scaled shape keeps the holes' walls (:func:`pipeline.reconstruct.thicken.thicken` pins
    them), so the plate there blends back to the parent's thickness (the rib plate's 1.25
    variant was 0.7 mm thinner within 6 mm of each hole axis; a uniform 1.25 r made it
    3.03 % too large for the volume gate)."""
    centers, radii = plate.centers[keep], plate.radii[keep]
    scale = inputs.params.thickness_scale
    holes = _holes_across(plate, inputs)
    if scale == 1.0 or not holes or not keep.any():
        return centers, radii
    from scipy.spatial import cKDTree

    frame = plate.frame
    uvw = frame.uvw(centers)
    tree = cKDTree(uvw[:, :2])
    angles = np.linspace(0.0, 2 * np.pi, RIM_SAMPLES, endpoint=False)
    ring_c, ring_r = [centers], [radii]
    for hole in holes:
        axis = frame.uvw(hole.axis_point[None])[0, :2]
        rim = axis + hole.radius_mm * np.column_stack([np.cos(angles), np.sin(angles)])
        _, nearest = tree.query(rim)
        ring_c.append(frame.xyz(rim[:, 0], rim[:, 1], uvw[nearest, 2]))
        ring_r.append(radii[nearest] / scale)
    return np.concatenate(ring_c), np.concatenate(ring_r)


def _not_ideal_holes(rings: list[Any], plate: Plate, inputs: ReconstructInputs) -> list[Any]:
    """Inner outline loops that are not detected holes: those the ideal geometry cuts as
    exact cylinders are left filled (a polygonal prism wall there only made slivers)."""
    frame = plate.frame
    holes = _holes_across(plate, inputs)
    if not holes:
        return rings
    axes = frame.uvw(np.array([h.axis_point for h in holes]))[:, :2]
    radii = np.array([h.radius_mm for h in holes])
    keep = []
    for ring in rings:
        d = np.linalg.norm(axes - ring.mean(axis=0), axis=1)
        if not np.any(d <= 0.5 * radii):
            keep.append(ring)
    return keep
