"""Stage — decompose: the ideal geometry and the medial surface's sheets and struts.

Two independent readings of the prepared part:

- :mod:`pipeline.decompose.ideal` — regions the optimiser left untouched (bolt holes,
  bosses, flat pads; from RANSAC fits, or the non-design file), as exact primitives;
- :mod:`pipeline.decompose.sheets` — the medial axis split into sheets (with boundary
  loops and Y-junction curves) and struts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pipeline.core.mesh import Mesh
from pipeline.decompose.ideal import IdealGeometry, detect_ideal_geometry
from pipeline.decompose.sheets import Decomposition, decompose
from pipeline.medial.axis import MedialAxis
from pipeline.progress import guard

__all__ = ["DecomposeResult", "run_decompose"]


@dataclass(frozen=True)
class DecomposeResult:
    """ideal : the exact primitives found; decomposition : sheets and struts."""

    ideal: IdealGeometry
    decomposition: Decomposition


def run_decompose(reference: Mesh, axis: MedialAxis, *, design_space: Mesh | None = None,
                  non_design: Mesh | None = None, fit_surface: Mesh | None = None,
                  on_step: Callable[[str, float], None] | None = None) -> DecomposeResult:
    """Ideal geometry of ``reference`` (mm; ``design_space`` / ``non_design`` meshes as the
    user gave them, ``fit_surface`` the mesh the fits run on) and the decomposition of its
    medial ``axis``."""
    progress = guard(on_step)
    ideal = detect_ideal_geometry(reference, design_space=design_space, non_design=non_design,
                                  fit_surface=fit_surface, on_step=progress)
    progress("sheets and struts", 0.9)
    return DecomposeResult(ideal, decompose(axis))
