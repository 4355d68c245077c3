"""A CAD user's first edits on a solid: split it in two at a plane, drill a hole through it.

What a designer does first with a STEP from to2cad (DESIGN §5): the common and the cut
of the solid with a half-space box whose face is the plane through the bounding box's
centre across its longest side, and a cylinder cut through it along its shortest side.
Both must give valid solids; the halves' volumes must add up to the whole, and the hole
must take material away. Booleans can hang on a bad B-Rep, so
:func:`first_edits` runs them in a child process under a wall-clock limit
(:mod:`pipeline.kernels.gmsh_child`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from OCP.Bnd import Bnd_Box
from OCP.BOPAlgo import BOPAlgo_PaveFiller
from OCP.BRepAlgoAPI import BRepAlgoAPI_Common, BRepAlgoAPI_Cut
from OCP.BRepBndLib import BRepBndLib
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
from OCP.gp import gp_Pnt
from OCP.OCP.collections import List_TopoDS_Shape as TopTools_ListOfShape

from pipeline.errors import ExportFailed, PipelineError
from pipeline.kernels.faces import ray_crossings
from pipeline.kernels.gmsh_child import ChildCall, run_in_child, start_in_child
from pipeline.kernels.occ import (
    BooleanFailed,
    boolean,
    count_solids,
    cylinder_solid,
    read_step,
    shape_volume,
)

__all__ = ["first_edits", "start_first_edits", "first_edits_in_process"]

_AXES = "xyz"
#: drill lines tried per side of the grid across the shortest side
_DRILL_GRID = 7
#: the hole's radius: this fraction of the bounding-box diagonal, halved until the lines
#: through its rim all meet material (at most ``_DRILL_HALVINGS`` times)
_DRILL_RADIUS_FRACTION = 0.02
_DRILL_HALVINGS = 4


def first_edits(step: bytes, *, timeout_s: float,
                on_step: Callable[[str, float], None] | None = None) -> dict[str, Any]:
    """:func:`first_edits_in_process` on ``step`` in a child process, killed after
    ``timeout_s`` s (raises ``ExportFailed`` then, or when the child fails)."""
    return run_in_child("pipeline.kernels.edits:first_edits_in_process", {"step": step},
                        timeout_s=timeout_s, label="edit check", on_step=on_step)


def start_first_edits(step: bytes, *, timeout_s: float) -> ChildCall:
    """:func:`first_edits` started in a child process and not waited for (its
    :meth:`~pipeline.kernels.gmsh_child.ChildCall.result` is the facts)."""
    return start_in_child("pipeline.kernels.edits:first_edits_in_process", {"step": step},
                          timeout_s=timeout_s, label="edit check")


def first_edits_in_process(step: bytes, *,
                           on_step: Callable[[str, float], None]) -> dict[str, Any]:
    """The split and the drill of the solid ``step`` holds, as JSON-ready facts (mm, mm³).

    split : {axis, at_mm, whole_mm3, common_mm3, cut_mm3, common_valid, cut_valid,
        sum_error_pct (100 (common + cut − whole) / whole)} or {error};
    drill : {axis, point_mm, radius_mm, valid, volume_mm3, removed_mm3} or {error}.
    """
    try:
        shape = read_step(step)
        lo, hi = _bounds(shape)
        whole = shape_volume(shape)
        on_step("split", 0.0)
        split = _split(shape, lo, hi, whole)
        on_step("drill", 0.5)
        drill = _drill(shape, lo, hi, whole)
    except PipelineError:
        raise
    except Exception as exc:  # an OCC failure: the child returns this sentence
        raise ExportFailed(f"the edits failed in OpenCASCADE: {type(exc).__name__}: "
                           f"{str(exc).strip()[:200]}") from exc
    return {"split": split, "drill": drill}


def _split(shape: Any, lo: np.ndarray, hi: np.ndarray, whole: float) -> dict[str, Any]:
    axis = int(np.argmax(hi - lo))
    centre = 0.5 * (lo[axis] + hi[axis])
    margin = 0.1 * float(np.linalg.norm(hi - lo)) + 1.0
    box_lo, box_hi = lo - margin, hi + margin
    box_hi[axis] = centre
    half = BRepPrimAPI_MakeBox(gp_Pnt(*map(float, box_lo)), gp_Pnt(*map(float, box_hi))).Shape()
    out: dict[str, Any] = {"axis": _AXES[axis], "at_mm": centre, "whole_mm3": whole}
    try:
        common, cut = _common_and_cut(shape, half)
    except PipelineError as exc:
        return {**out, "error": exc.message}
    v_common, v_cut = shape_volume(common), shape_volume(cut)
    return {**out, "common_mm3": v_common, "cut_mm3": v_cut,
            "common_valid": _valid(common), "cut_valid": _valid(cut),
            "sum_error_pct": 100.0 * (v_common + v_cut - whole) / whole if whole else None}


def _drill(shape: Any, lo: np.ndarray, hi: np.ndarray, whole: float) -> dict[str, Any]:
    axis = int(np.argmin(hi - lo))
    across = [k for k in range(3) if k != axis]
    direction = np.eye(3)[axis]
    radius = _DRILL_RADIUS_FRACTION * float(np.linalg.norm(hi - lo))
    point = _drill_point(shape, lo, hi, axis, across)
    if point is None:
        return {"axis": _AXES[axis], "error": "no line across the shortest side meets "
                                              "material"}
    for _ in range(_DRILL_HALVINGS):
        rim = np.repeat(point[None], 4, axis=0)
        for row, (k, sign) in enumerate(((0, 1), (0, -1), (1, 1), (1, -1))):
            rim[row, across[k]] += sign * radius
        if all(len(t) >= 2 for t in ray_crossings(shape, rim, direction)):
            break
        radius *= 0.5
    margin = 0.1 * float(hi[axis] - lo[axis]) + 1.0
    base = point.copy()
    base[axis] = lo[axis] - margin
    out: dict[str, Any] = {"axis": _AXES[axis], "point_mm": point.tolist(), "radius_mm": radius}
    try:
        tool = cylinder_solid(base, direction, radius, float(hi[axis] - lo[axis]) + 2 * margin)
        drilled = boolean("cut", shape, tool, what="the solid by a drilled hole")
    except PipelineError as exc:
        return {**out, "error": exc.message}
    volume = shape_volume(drilled)
    return {**out, "valid": _valid(drilled), "volume_mm3": volume, "removed_mm3": whole - volume}


def _common_and_cut(shape: Any, tool: Any) -> tuple[Any, Any]:
    """``shape`` ∩ ``tool`` and ``shape`` − ``tool`` from one intersection of the two
    (a shared ``BOPAlgo_PaveFiller``: the intersection is most of a boolean's time)."""
    args = TopTools_ListOfShape()
    args.Append(shape)
    args.Append(tool)
    filler = BOPAlgo_PaveFiller()
    filler.SetArguments(args)
    filler.Perform()
    if filler.HasErrors():
        raise BooleanFailed("Intersecting the solid with a half-space failed in OpenCASCADE.")
    out = []
    for kind, maker in (("common", BRepAlgoAPI_Common), ("cut", BRepAlgoAPI_Cut)):
        op = maker(shape, tool, filler)
        if not op.IsDone() or op.Shape().IsNull():
            raise BooleanFailed(f"The {kind} of the solid with a half-space failed in "
                                "OpenCASCADE.")
        out.append(op.Shape())
    return out[0], out[1]


def _drill_point(shape: Any, lo: np.ndarray, hi: np.ndarray, axis: int,
                 across: list[int]) -> np.ndarray | None:
    """The point (on the bounding box's near face) whose line along ``axis`` runs
    through the most material, nearest the centre among those within 10 % of the most."""
    steps = [np.linspace(lo[k], hi[k], _DRILL_GRID + 2)[1:-1] for k in across]
    grid = np.array([[u, v] for u in steps[0] for v in steps[1]])
    origins = np.zeros((len(grid), 3))
    origins[:, across[0]], origins[:, across[1]] = grid[:, 0], grid[:, 1]
    origins[:, axis] = lo[axis]
    material = np.array([float(np.sum(t[1::2] - t[0:-1:2])) if len(t) >= 2 else 0.0
                         for t in ray_crossings(shape, origins, np.eye(3)[axis])])
    if material.max() <= 0.0:
        return None
    good = np.flatnonzero(material >= 0.9 * material.max())
    centre = 0.5 * (lo + hi)
    best = good[np.argmin(np.linalg.norm(origins[good][:, across] - centre[across], axis=1))]
    return origins[best]


def _bounds(shape: Any) -> tuple[np.ndarray, np.ndarray]:
    box = Bnd_Box()
    BRepBndLib.Add_s(shape, box, True)
    lo, hi = box.CornerMin(), box.CornerMax()
    return np.array([lo.X(), lo.Y(), lo.Z()]), np.array([hi.X(), hi.Y(), hi.Z()])


def _valid(shape: Any) -> bool:
    return bool(BRepCheck_Analyzer(shape).IsValid()) and count_solids(shape) >= 1
