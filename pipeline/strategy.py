"""The contract between the reconstruct stage and its strategies.

A strategy is a function ``(ReconstructInputs, Judge, progress) -> (Judged, report)``
(:data:`StrategyFn`). It builds candidate solids from ``ReconstructInputs``, has
each judged by the :class:`pipeline.gates.Judge` it is given (which applies the
ideal geometry, round-trips the STEP and evaluates the gates), may retry with
other settings where a gate fails, and returns the candidate it stands by with
its own JSON-ready report (``attempts`` there: [{params, gates, seconds}]). The one
non-JSON entry a report may carry is ``quad_layout`` (the quads a polygonal solid was
built on); :func:`pipeline.reconstruct.reconstruct` takes it out into
``Reconstruction.quad_layout``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .gates import Judge, Judged
from .ideal import IdealGeometry
from .medial.axis import MedialAxis
from .mesh import Mesh
from .params import ReconstructParams
from .progress import ProgressFn
from .topology import Body

if TYPE_CHECKING:  # polygonal imports this module
    from .polygonal.quadmesh import QuadLayout

__all__ = ["ReconstructInputs", "StrategyFn"]


@dataclass(frozen=True)
class ReconstructInputs:
    """Everything a strategy may build from (all mm, all read-only).

    mesh, bodies : the closed, outward shape to cover (prepared and decimated;
        thickness-scaled when ``params.thickness_scale`` != 1) and its bodies.
    reference : what the result is judged against (the input mesh, or the
        thickness-scaled input).
    params : the job's parameters.
    medial : the medial axis of ``mat_surface`` (None if unavailable).
    mat_surface : the remeshed surface the MAT was computed on; its vertex ``i``
        is the source of the balls with ``medial.source_index == i``.
    ideal : exact primitives the judge fuses/cuts into every candidate.
    decomposition : the medial surface split into sheets and struts (None until built).
    quad_layout : a variant's parent's polygonal quad layout, carried onto this shape
        (None for a first job, or when the parent was not built by polygonal).
    """

    mesh: Mesh
    bodies: tuple[Body, ...]
    reference: Mesh
    params: ReconstructParams = field(default_factory=ReconstructParams)
    medial: MedialAxis | None = None
    mat_surface: Mesh | None = None
    ideal: IdealGeometry = field(default_factory=IdealGeometry)
    decomposition: Any = None
    quad_layout: QuadLayout | None = None


#: A strategy: builds candidates, has them judged, returns the one it stands by.
StrategyFn = Callable[[ReconstructInputs, Judge, ProgressFn], tuple[Judged, dict[str, Any]]]
