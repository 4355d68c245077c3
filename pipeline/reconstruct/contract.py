"""The contract between the reconstruct stage and its strategies.

A strategy is a function ``(ReconstructInputs, Judge, progress) -> StrategyResult``
(:data:`StrategyFn`). It builds candidate solids from ``ReconstructInputs``, has
each judged by the :class:`pipeline.reconstruct.gates.Judge` it is given (which applies the
ideal geometry, round-trips the STEP and evaluates the gates), may retry with
other settings where a gate fails, and returns the candidate it stands by in a
:class:`StrategyResult`: its attempts, warnings and strategy-specific details (all
JSON-ready, see :meth:`StrategyResult.as_dict`) and, for polygonal, the quad layout the
solid was built on (not JSON: it is stored with the analysis for variants).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pipeline.core.mesh import Mesh
from pipeline.core.topology import Body
from pipeline.decompose.ideal import IdealGeometry
from pipeline.decompose.sheets import Decomposition
from pipeline.errors import ReconstructionFailed
from pipeline.medial.axis import MedialAxis
from pipeline.params import ReconstructParams
from pipeline.progress import ProgressFn
from pipeline.reconstruct.gates import Judge, Judged

if TYPE_CHECKING:  # polygonal imports this module
    from pipeline.reconstruct.polygonal.quadmesh import QuadLayout

__all__ = ["ReconstructInputs", "StrategyResult", "StrategyFn", "StrategyRefused"]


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
    decomposition: Decomposition | None = None
    quad_layout: QuadLayout | None = None


@dataclass(frozen=True)
class StrategyResult:
    """The candidate a strategy stands by, and what it did to get there.

    judged : the candidate after the STEP round trip and the gates.
    attempts : one JSON-ready entry per build the strategy tried ({params, gates,
        seconds, error?, ...}), in order.
    warnings : sentences for report.json's warnings.
    details : strategy-specific JSON-ready facts (face counts before/after merging, the
        surface it was built on, ...).
    quad_layout : the quads a polygonal solid was built on; None for other strategies.
    """

    judged: Judged
    attempts: tuple[Mapping[str, Any], ...] = ()
    warnings: tuple[str, ...] = ()
    details: Mapping[str, Any] = field(default_factory=dict)
    quad_layout: QuadLayout | None = None

    def as_dict(self) -> dict[str, Any]:
        """The strategy's report (JSON-ready): ``details`` with ``attempts`` and
        ``warnings``."""
        return {**self.details, "attempts": [dict(a) for a in self.attempts],
                "warnings": list(self.warnings)}


class StrategyRefused(ReconstructionFailed):
    """A strategy's refusal that carries JSON-ready ``details`` for its entry in
    ``attempts`` (what it planned, and why it stopped)."""

    def __init__(self, message: str, details: Mapping[str, Any]) -> None:
        super().__init__(message)
        self.details = dict(details)


#: A strategy: builds candidates, has them judged, returns the one it stands by.
StrategyFn = Callable[[ReconstructInputs, Judge, ProgressFn], StrategyResult]
