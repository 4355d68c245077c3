"""Do two faces of a B-Rep cut through each other? OCC's exact answer, pair by pair.

``BRepAlgoAPI_Check`` (BOPAlgo's self-interference checker) on a whole solid took 157 s
on the nacelle hinge; on a compound of just two of its faces it takes 0.04–0.6 s —
except for two large merged patches (31×49 and 43×47 poles: 16 s). So
:func:`first_crossing_pair` asks it only about the face pairs a cheaper test found
suspect (:mod:`pipeline.core.crossings` on the tessellation), stops at the first pair
it confirms, refuses a pair whose cost estimate (the product of the two faces' pole
counts) is over a limit, and starts no pair once its time budget is spent (OCC's checker
cannot be interrupted, and a child process costs 3–8 s to start and re-read the STEP:
more than the checks). Two faces that share an edge or a vertex are not a fault there;
only interference beyond what they share is.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

from OCP.BRep import BRep_Builder
from OCP.BRepAdaptor import BRepAdaptor_Surface
from OCP.BRepAlgoAPI import BRepAlgoAPI_Check
from OCP.GeomAbs import GeomAbs_SurfaceType
from OCP.TopoDS import TopoDS_Compound, TopoDS_Face

from pipeline.kernels.occ import Shape, shape_faces

__all__ = ["PairVerdict", "first_crossing_pair", "confirmed_crossing_pairs", "check_cost"]


@dataclass(frozen=True)
class PairVerdict:
    """What the checker said about the suspect face pairs, tried in the order given.

    crossing : the first pair it confirmed (None if none); n_faults : BOPAlgo's faults on it.
    n_checked : pairs it answered for; n_refused : pairs over the cost limit (not asked);
    out_of_time : pairs left when the budget was spent.
    """

    crossing: tuple[int, int] | None
    n_faults: int
    n_checked: int
    n_refused: int = 0
    out_of_time: int = 0


def first_crossing_pair(shape: Shape, pairs: Sequence[tuple[int, int]], *, budget_s: float,
                        max_cost: float) -> PairVerdict:
    """The first of ``pairs`` (face indices in :func:`pipeline.kernels.occ.shape_faces`
    order) whose faces interfere by BOPAlgo; pairs whose :func:`check_cost` exceeds
    ``max_cost`` are passed over, and none is started after ``budget_s`` seconds."""
    return confirmed_crossing_pairs(shape, pairs, budget_s=budget_s, max_cost=max_cost,
                                    stop_at_first=True)[0]


def confirmed_crossing_pairs(shape: Shape, pairs: Sequence[tuple[int, int]], *,
                             budget_s: float, max_cost: float,
                             stop_at_first: bool = False) -> list[PairVerdict]:
    """One verdict per pair of ``pairs`` that BOPAlgo confirms (``crossing`` set, its
    ``n_checked`` / ``n_refused`` / ``out_of_time`` counted up to it), then, unless
    ``stop_at_first`` found one, a last verdict with ``crossing`` None that counts all
    the pairs: the checks the in-place repair of crossing faces needs, all of them
    within the same budget and cost limit as :func:`first_crossing_pair`."""
    faces = shape_faces(shape) if pairs else []
    builder = BRep_Builder()
    t0 = time.perf_counter()
    out: list[PairVerdict] = []
    n_checked = n_refused = 0
    for k, (a, b) in enumerate(pairs):
        if time.perf_counter() - t0 > budget_s:
            return [*out, PairVerdict(None, 0, n_checked, n_refused, len(pairs) - k)]
        if check_cost(faces[a]) * check_cost(faces[b]) > max_cost:
            n_refused += 1
            continue
        n_checked += 1
        n_faults = _pair_faults(builder, faces[a], faces[b])
        if n_faults:
            out.append(PairVerdict((a, b), n_faults, n_checked, n_refused))
            if stop_at_first:
                return out
    return [*out, PairVerdict(None, 0, n_checked, n_refused)]


def _pair_faults(builder: BRep_Builder, a: TopoDS_Face, b: TopoDS_Face) -> int:
    """BOPAlgo's self-interference faults of the compound of faces ``a`` and ``b``."""
    both = TopoDS_Compound()
    builder.MakeCompound(both)
    builder.Add(both, a)
    builder.Add(both, b)
    check = BRepAlgoAPI_Check(both, False, True)
    return 0 if check.IsValid() else sum(1 for _ in check.Result())


def check_cost(face: TopoDS_Face) -> int:
    """A face's share of the checker's cost: its B-spline/Bézier pole count (1 for an
    analytic surface)."""
    surface = BRepAdaptor_Surface(face)
    if surface.GetType() in (GeomAbs_SurfaceType.GeomAbs_BSplineSurface,
                             GeomAbs_SurfaceType.GeomAbs_BezierSurface):
        return int(surface.NbUPoles() * surface.NbVPoles())
    return 1
