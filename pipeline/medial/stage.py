"""The pipeline's ``medial`` stage: MAT input (remesh) → medial axis → artifacts.

Runs on the mesh the reconstruction is judged against (the closed input or the
repaired one), not on the decimated faceted mesh. Its outputs are stored with
the job (``skeleton.ply``, ``medial.npz``) so a later variant job can start
from them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from pipeline.core.mesh import Mesh
from pipeline.medial.axis import MedialAxis, axis_to_npz, skeleton_ply
from pipeline.medial.compute import medial_axis
from pipeline.medial.remesh import remesh_for_mat
from pipeline.params import MatMethod
from pipeline.progress import ProgressFn, guard

__all__ = ["MedialStage", "run_medial", "SKELETON_PLY", "MEDIAL_NPZ"]

SKELETON_PLY = "skeleton.ply"
MEDIAL_NPZ = "medial.npz"


@dataclass(frozen=True)
class MedialStage:
    """axis : the medial axis; artifacts : skeleton.ply and medial.npz bytes;
    report : the ``medial`` section of report.json (with the remesh report);
    surface : the remeshed surface the MAT was computed on (``axis.source_index``
    indexes its vertices), None when not kept."""

    axis: MedialAxis
    artifacts: dict[str, bytes]
    report: dict[str, Any] = field(default_factory=dict)
    surface: Mesh | None = None


def run_medial(mesh: Mesh, method: MatMethod = MatMethod.SHRINKING_BALL, *,
               on_step: ProgressFn | None = None) -> MedialStage:
    """Remesh ``mesh`` (closed, outward, mm) for the MAT and compute its medial axis."""
    progress = guard(on_step)
    progress("remesh", 0.0)
    t0 = time.perf_counter()
    mat_input = remesh_for_mat(mesh)
    seconds_remesh = time.perf_counter() - t0
    result = medial_axis(mat_input.mesh, mat_input.normals, method=method,
                         on_step=lambda name, f: progress(name, 0.4 + 0.55 * f))
    progress("artifacts", 0.95)
    artifacts = {SKELETON_PLY: skeleton_ply(result.axis), MEDIAL_NPZ: axis_to_npz(result.axis)}
    report = {**result.report, "seconds_remesh": seconds_remesh, "remesh": mat_input.report}
    return MedialStage(axis=result.axis, artifacts=artifacts, report=report,
                       surface=mat_input.mesh)
