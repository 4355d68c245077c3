"""Stage — export: preview.glb (reconstruction + input ghost) and the FEA mesh files.

The STEP bytes themselves are produced (and re-read) by the reconstruction,
because the quality gates judge the STEP, not the in-memory shape. The FEA files
(msh/inp/bdf/vtu, with the load case's regions as groups) are written here, once.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from pipeline.core.mesh import Mesh
from pipeline.errors import ExportFailed
from pipeline.export.fea.artifacts import fea_artifacts
from pipeline.export.fea.mesh import FeaMesh, start_fea_mesh, transfer_named_groups
from pipeline.export.fea.sizing import default_element_size_mm
from pipeline.export.preview import preview_glb
from pipeline.ingest.loadcase import LoadCase
from pipeline.medial.axis import MedialAxis
from pipeline.progress import ProgressFn, guard
from pipeline.tolerances import FEA_NAME_TRANSFER_SIZE_FRACTION

__all__ = ["ExportResult", "export"]


@dataclass(frozen=True)
class ExportResult:
    """Artifacts written by :func:`export` (bytes by file name) and a report.

    fea_groups : per FEA face group (``skin``, named faces, load-case regions)
        ``{"n_triangles", "n_nodes"}``, as written into the FEA files.
    """

    artifacts: dict[str, bytes]
    fea: FeaMesh
    report: dict[str, Any] = field(default_factory=dict)
    fea_groups: dict[str, dict[str, int]] = field(default_factory=dict)


def export(
    step: bytes,
    reconstruction: Mesh,
    input_mesh: Mesh,
    *,
    ghost_mesh: Mesh | None = None,
    fea_order: int = 1,
    fea_element_size_mm: float | None = None,
    skeleton: MedialAxis | None = None,
    fallback_surface: Mesh | None = None,
    load_case: LoadCase | None = None,
    on_step: ProgressFn | None = None,
) -> ExportResult:
    """GLB preview and FEA mesh files (msh/inp/bdf/vtu) from the accepted reconstruction.

    Parameters
    ----------
    step : STEP bytes of the reconstruction (mm).
    reconstruction : tessellation of the re-read STEP (for the preview).
    input_mesh : the ingested mesh (sets the default tet size).
    ghost_mesh : shown as the translucent ghost (default ``input_mesh``); the
        pipeline passes the mesh before island removal so dropped islands stay visible.
    fea_element_size_mm : tet size; None → a fraction of the bbox diagonal.
    skeleton : the medial axis, shown as the node ``skeleton`` coloured by 2r.
    fallback_surface : a closed surface without self-intersections (the prepared
        mesh) that is filled with tets when neither the STEP, nor its tessellation,
        nor that tessellation rebuilt on a voxel grid can be.
    load_case : its support and load regions become face groups of the FEA files
        (:func:`~pipeline.export.fea.artifacts.fea_artifacts`).

    A tet mesh filled from a surface gets the STEP's named faces (``bolt_hole_1`` …)
    by distance (:func:`~pipeline.export.fea.mesh.transfer_named_groups`).
    """
    progress = guard(on_step)
    size = fea_element_size_mm or default_element_size_mm(input_mesh)
    # gmsh meshes in its child on the other core while this process writes the preview
    with start_fea_mesh(step, element_size_mm=size, order=fea_order) as meshing:
        progress("preview", 0.0)
        glb = preview_glb(reconstruction, input_mesh if ghost_mesh is None else ghost_mesh,
                          skeleton=skeleton)
        try:
            fea = meshing.result(on_step=lambda name, f: progress(name, 0.1 + 0.8 * f))
        except ExportFailed as exc:  # DESIGN §3.7: the surface's tet mesh always exists
            fea = _surface_fea(step, reconstruction, fallback_surface, size, exc.message,
                               progress)
    progress("FEA files", 0.9)
    files, groups = fea_artifacts(fea, load_case)
    return ExportResult(artifacts={"preview.glb": glb, **files}, fea=fea,
                        report={"fea": dict(fea.stats)}, fea_groups=groups)


def _surface_fea(step: bytes, reconstruction: Mesh, prepared: Mesh | None, size: float,
                 step_error: str, progress: ProgressFn) -> FeaMesh:
    """export's fallbacks when the STEP cannot be meshed, in order: its tessellation,
    that tessellation rebuilt on a voxel grid (faces that cut through each other make
    gmsh refuse the first two), the prepared mesh; then the STEP's names by distance."""
    from pipeline.export.fea.resurface import resurfaced
    from pipeline.export.fea.surface import surface_tet_mesh

    progress("gmsh surface fallback", 0.5)
    try:
        fea = surface_tet_mesh(reconstruction, element_size_mm=size, reason=(
            f"the STEP could not be meshed ({step_error}); the FEA mesh fills the "
            "reconstruction's tessellated surface instead (no exact surface types)"),
            on_step=lambda name, f: progress(name, 0.5 + 0.1 * f))
    except ExportFailed as again:
        failed = f"neither the STEP ({step_error}) nor its tessellation ({again.message})"
        try:
            progress("voxel surface fallback", 0.6)
            surface, rebuilt = resurfaced(reconstruction, edge_mm=size)
            change = 100.0 * (rebuilt["volume_mm3"] / rebuilt["input_volume_mm3"] - 1.0)
            fea = surface_tet_mesh(surface, element_size_mm=size, reason=(
                f"{failed} could be meshed; the FEA mesh fills the reconstruction rebuilt "
                f"on a {rebuilt['voxel_mm']:.2g} mm voxel grid ({change:+.2f} % volume)"),
                on_step=lambda name, f: progress(name, 0.7 + 0.1 * f))
            fea = replace(fea, stats={**fea.stats, "resurfaced": rebuilt})
        except ExportFailed as third:
            if prepared is None:
                raise
            progress("gmsh prepared-mesh fallback", 0.8)
            fea = surface_tet_mesh(prepared, element_size_mm=size, reason=(
                f"{failed}, nor its voxel rebuild ({third.message}) could be meshed; the "
                "FEA mesh fills the prepared input mesh instead"),
                on_step=lambda name, f: progress(name, 0.8 + 0.1 * f))
    return transfer_named_groups(step, fea, tolerance_mm=FEA_NAME_TRANSFER_SIZE_FRACTION * size)
