"""The analytical strategy (seed paper, strategy 1, automated): thickened B-spline sheets.

Built for plate-like ("non-beam-like") parts: the decomposition's dominant
medial sheet becomes one B-spline mid-surface, the solid lies between
mid ± r(u, v)·n and is trimmed to the part's outline (:mod:`.sheet`); faces
on the same surface are unified; the ideal geometry is fused/cut by the
judge. A handful of faces, each an editable feature.

It refuses quickly (milliseconds after the decomposition) and says why when a
part is clearly not one sheet: several bodies, a dominant sheet carrying too
little of the medial axis, struts, or a surface that folds over the sheet's
plane. Struts carrying more than ``MAX_STRUT_POINT_FRACTION`` of the medial
points are swept (:mod:`.strut`, variable radius) and united with the sheet;
a part without a dominant sheet whose struts carry ``MIN_STRUT_ONLY_FRACTION``
is built from its strut sweeps alone (the gates then judge the union).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pipeline.decompose.ideal import Cylinder
from pipeline.errors import ReconstructionFailed
from pipeline.kernels.occ import boolean, unify_faces
from pipeline.progress import ProgressFn
from pipeline.reconstruct.analytical.sheet import (
    OUTLINE_TOLERANCE_FRACTION,
    outline_loops,
    sheet_frame,
    thick_sheet,
)
from pipeline.reconstruct.analytical.strut import strut_solid
from pipeline.reconstruct.contract import ReconstructInputs, StrategyResult
from pipeline.reconstruct.gates import Judge

__all__ = ["analytical", "MIN_SHEET_POINT_FRACTION", "MAX_STRUT_POINT_FRACTION",
           "MAX_FOLD_RATIO"]

#: The dominant sheet must carry at least this fraction of the medial points.
MIN_SHEET_POINT_FRACTION = 0.7
#: Struts are swept and united with the sheet when they carry more than this fraction.
MAX_STRUT_POINT_FRACTION = 0.05
#: Without a dominant sheet, struts alone are built when they carry at least this fraction.
MIN_STRUT_ONLY_FRACTION = 0.3
#: A sheet is a plate (not the end cone of a strut) if sqrt(its footprint area) is at
#: least this many times its median radius.
MIN_PLATE_SIZE_RADII = 6.0
#: Struts shorter than this many mean radii are not swept (a knot, not a member).
MIN_STRUT_LENGTH_RADII = 3.0
#: ... or carrying less than this fraction of the medial points (a stray few).
MIN_STRUT_POINT_SHARE = 0.02
#: Up-facing projected area / footprint area above this: the surface folds (not a sheet).
MAX_FOLD_RATIO = 1.15


def analytical(inputs: ReconstructInputs, judge: Judge,
               progress: ProgressFn) -> StrategyResult:
    """Build, judge and return the sheet (+ strut sweeps) solid (raises
    ReconstructionFailed with the reason when the part is not sheet-like or the build
    fails)."""
    t0 = time.perf_counter()
    progress("check", 0.0)
    sheet, struts = _members_or_refuse(inputs)
    parts: list[Any] = []
    report: dict[str, Any] = {"n_sheets_built": 0, "n_struts_built": 0}
    if sheet is not None:
        frame = sheet_frame(sheet.centers)
        tol = OUTLINE_TOLERANCE_FRACTION * inputs.reference.bbox_diagonal_mm
        outline, fold = outline_loops(inputs.mesh, frame, tol)
        if fold > MAX_FOLD_RATIO:
            raise ReconstructionFailed(
                f"not sheet-like: the surface folds over the sheet's plane (up-facing "
                f"projected area {fold:.2f}x the footprint, limit {MAX_FOLD_RATIO}).")
        outline = [outline[0], *_not_ideal_holes(outline[1:], frame, inputs)]
        progress("build sheet", 0.1)
        parts.append(thick_sheet(sheet.centers, sheet.radii, frame, outline))
        report.update(n_sheets_built=1, outline_vertices=[int(len(r)) for r in outline],
                      fold_ratio=round(fold, 4), sheet_points=int(len(sheet.points)))
    progress("build struts", 0.3)
    for strut in struts:
        parts.append(strut_solid(strut.centers, strut.radii))
    report["n_struts_built"] = len(struts)
    solid = unify_faces(_union(parts))
    report["seconds_build"] = time.perf_counter() - t0
    progress("judge", 0.5)
    judged = judge(solid, pcurves=True)
    attempt = {"params": {"sheet": sheet is not None, "struts": len(struts)},
               "gates": judged.gates_as_dicts(), "seconds": judged.seconds}
    return StrategyResult(judged, attempts=(attempt,), details=report)


def _not_ideal_holes(rings: list[Any], frame: Any, inputs: ReconstructInputs) -> list[Any]:
    """Inner outline loops that are not detected holes: those the ideal geometry cuts as
    exact cylinders are left filled (a polygonal prism wall there only made slivers)."""
    holes = [p for p in inputs.ideal.primitives if isinstance(p, Cylinder)
             and p.is_hole and abs(p.axis_dir @ frame.n) > 0.9]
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


def _union(parts: list[Any]) -> Any:
    shape = parts[0]
    for other in parts[1:]:
        shape = boolean("fuse", shape, other, what="the sheet and strut solids")
    return shape


def _members_or_refuse(inputs: ReconstructInputs) -> tuple[Any, list[Any]]:
    """The dominant sheet (or None) and the struts to sweep; refuses non-sheet parts."""
    dec = inputs.decomposition
    if len(inputs.bodies) != 1:
        raise ReconstructionFailed(f"not sheet-like: {len(inputs.bodies)} bodies (the analytical "
                                   "strategy builds one sheet per part).")
    if dec is None or (not dec.sheets and not dec.struts):
        raise ReconstructionFailed("not sheet-like: the medial axis has neither sheet nor strut.")
    n_points = inputs.medial.n_points if inputs.medial is not None else \
        sum(len(s.points) for s in dec.sheets) + sum(len(t.points) for t in dec.struts)
    sheet_share = len(dec.sheets[0].points) / max(n_points, 1) if dec.sheets else 0.0
    strut_share = sum(len(t.points) for t in dec.struts) / max(n_points, 1)
    struts = [t for t in dec.struts if t.length_mm >= MIN_STRUT_LENGTH_RADII * t.radii.mean()
              and len(t.points) >= MIN_STRUT_POINT_SHARE * n_points]
    if sheet_share >= MIN_SHEET_POINT_FRACTION:
        return _sheet_or_refuse(inputs), struts if strut_share > MAX_STRUT_POINT_FRACTION else []
    plates = [s for s in dec.sheets
              if np.sqrt(s.area_mm2) >= MIN_PLATE_SIZE_RADII * float(np.median(s.radii))]
    if struts and strut_share >= MIN_STRUT_ONLY_FRACTION and not plates:
        return None, struts
    raise ReconstructionFailed(
        f"not sheet-like: the largest medial sheet carries {100 * sheet_share:.0f} % and the "
        f"struts {100 * strut_share:.0f} % of the medial points (a sheet needs "
        f"{100 * MIN_SHEET_POINT_FRACTION:.0f} %, struts alone "
        f"{100 * MIN_STRUT_ONLY_FRACTION:.0f} % with no plate-sized sheet; "
        f"{len(dec.sheets)} sheets, {len(plates)} plate-sized, {len(dec.struts)} struts).")


def _sheet_or_refuse(inputs: ReconstructInputs) -> Any:
    dec = inputs.decomposition
    if len(inputs.bodies) != 1:
        raise ReconstructionFailed(f"not sheet-like: {len(inputs.bodies)} bodies (the analytical "
                                   "strategy builds one sheet per part).")
    if dec is None or not dec.sheets:
        raise ReconstructionFailed("not sheet-like: the medial axis has no sheet.")
    n_points = inputs.medial.n_points if inputs.medial is not None else \
        sum(len(s.points) for s in dec.sheets)
    sheet = dec.sheets[0]
    share = len(sheet.points) / max(n_points, 1)
    if share < MIN_SHEET_POINT_FRACTION:
        raise ReconstructionFailed(
            f"not sheet-like: the largest medial sheet carries {100 * share:.0f} % of the "
            f"medial points (at least {100 * MIN_SHEET_POINT_FRACTION:.0f} % needed; "
            f"{len(dec.sheets)} sheets, {len(dec.struts)} struts).")
    if not np.isfinite(sheet.radii).all() or sheet.radii.min() <= 0:
        raise ReconstructionFailed("the sheet's radius field is not positive everywhere.")
    return sheet
