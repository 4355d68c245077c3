"""Stage — export: preview.glb (reconstruction + input ghost) and the FEA mesh files.

The STEP bytes themselves are produced (and re-read) by the reconstruction,
because the quality gates judge the STEP, not the in-memory shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .errors import ExportFailed
from .fea import FeaMesh, fea_mesh, transfer_named_groups
from .medial.axis import MedialAxis
from .mesh import Mesh
from .progress import ProgressFn, guard, reraise_if_host
from .tolerances import (
    FEA_ELEMENT_SIZE_FRACTION,
    FEA_NAME_TRANSFER_SIZE_FRACTION,
    SKELETON_GLB_MAX_FACES,
)

__all__ = ["ExportResult", "export", "preview_glb", "default_element_size_mm",
           "RECONSTRUCTION_NODE", "GHOST_NODE", "SKELETON_NODE"]

RECONSTRUCTION_NODE = "reconstruction"
GHOST_NODE = "input_ghost"
SKELETON_NODE = "skeleton"


@dataclass(frozen=True)
class ExportResult:
    """Artifacts written by :func:`export` (bytes by file name) and a report."""

    artifacts: dict[str, bytes]
    fea: FeaMesh
    report: dict[str, Any] = field(default_factory=dict)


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
    on_step: ProgressFn | None = None,
) -> ExportResult:
    """GLB preview and FEA mesh (msh/inp/vtu) from the accepted reconstruction.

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

    A tet mesh filled from a surface gets the STEP's named faces (``bolt_hole_1`` …)
    by distance (:func:`~pipeline.fea.transfer_named_groups`).
    """
    progress = guard(on_step)
    progress("preview", 0.0)
    glb = preview_glb(reconstruction, input_mesh if ghost_mesh is None else ghost_mesh,
                      skeleton=skeleton)
    size = fea_element_size_mm or default_element_size_mm(input_mesh)
    try:
        fea = fea_mesh(step, element_size_mm=size, order=fea_order,
                       on_step=lambda name, f: progress(name, 0.1 + 0.9 * f))
    except ExportFailed as exc:  # DESIGN §3.7: the surface's tet mesh always exists
        fea = _surface_fea(step, reconstruction, fallback_surface, size, exc.message, progress)
    artifacts = {"preview.glb": glb, "mesh.msh": fea.msh, "mesh.inp": fea.inp,
                 "mesh.vtu": fea.vtu}
    return ExportResult(artifacts=artifacts, fea=fea, report={"fea": dict(fea.stats)})


def _surface_fea(step: bytes, reconstruction: Mesh, prepared: Mesh | None, size: float,
                 step_error: str, progress: ProgressFn) -> FeaMesh:
    """export's fallbacks when the STEP cannot be meshed, in order: its tessellation,
    that tessellation rebuilt on a voxel grid (faces that cut through each other make
    gmsh refuse the first two), the prepared mesh; then the STEP's names by distance."""
    from .fea_surface import surface_tet_mesh
    from .resurface import resurfaced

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
                on_step=lambda name, f: progress(name, 0.8 + 0.2 * f))
    return transfer_named_groups(step, fea, tolerance_mm=FEA_NAME_TRANSFER_SIZE_FRACTION * size)


def default_element_size_mm(mesh: Mesh) -> float:
    """Tet size from the part: ``FEA_ELEMENT_SIZE_FRACTION`` × bbox diagonal (mm)."""
    return FEA_ELEMENT_SIZE_FRACTION * mesh.bbox_diagonal_mm


def preview_glb(reconstruction: Mesh, input_mesh: Mesh, *,
                skeleton: MedialAxis | None = None) -> bytes:
    """glTF 2.0 binary with named nodes: the reconstruction, a translucent ghost and,
    if given, the medial ``skeleton`` (its faces, vertex colours by thickness 2r)."""
    import trimesh
    from trimesh.visual.material import PBRMaterial

    def node_mesh(mesh: Mesh, rgba: list[float], blend: bool) -> trimesh.Trimesh:
        tm = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
        material = PBRMaterial(
            baseColorFactor=rgba, metallicFactor=0.1, roughnessFactor=0.7,
            alphaMode="BLEND" if blend else "OPAQUE", doubleSided=blend,
        )
        tm.visual = trimesh.visual.TextureVisuals(material=material)
        return tm

    try:
        scene = trimesh.Scene()
        scene.add_geometry(node_mesh(reconstruction, [0.30, 0.55, 0.85, 1.0], False),
                           node_name=RECONSTRUCTION_NODE, geom_name=RECONSTRUCTION_NODE)
        scene.add_geometry(node_mesh(input_mesh, [0.8, 0.8, 0.8, 0.25], True),
                           node_name=GHOST_NODE, geom_name=GHOST_NODE)
        if skeleton is not None and len(skeleton.faces):
            scene.add_geometry(skeleton_trimesh(skeleton), node_name=SKELETON_NODE,
                               geom_name=SKELETON_NODE)
        data = scene.export(file_type="glb")
    except Exception as exc:
        reraise_if_host(exc)
        raise ExportFailed(f"Writing the GLB preview failed: {exc}") from exc
    if not isinstance(data, bytes | bytearray) or not data[:4] == b"glTF":
        raise ExportFailed("The GLB exporter returned something that is not GLB.")
    return bytes(data)


def skeleton_trimesh(skeleton: MedialAxis):  # noqa: ANN201 - trimesh is imported lazily
    """The medial faces (at most ``SKELETON_GLB_MAX_FACES``, evenly subsampled) with vertex
    colours from thin (blue) to thick (red) by 2r."""
    import trimesh

    faces = np.asarray(skeleton.faces)
    if len(faces) > SKELETON_GLB_MAX_FACES:
        faces = faces[np.linspace(0, len(faces) - 1, SKELETON_GLB_MAX_FACES).astype(np.int64)]
    used, inverse = np.unique(faces, return_inverse=True)
    thickness = 2.0 * np.asarray(skeleton.radii)[used]
    span = float(np.ptp(thickness)) if thickness.size else 0.0
    t = (thickness - thickness.min()) / span if span > 0 else np.zeros_like(thickness)
    rgba = np.stack([t, 1.0 - np.abs(2.0 * t - 1.0), 1.0 - t, np.ones_like(t)], axis=1)
    tm = trimesh.Trimesh(np.asarray(skeleton.centers)[used], inverse.reshape(-1, 3),
                         process=False)
    tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=(255 * rgba).astype(np.uint8))
    return tm
