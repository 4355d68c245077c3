"""preview.glb: the reconstruction, a translucent input ghost and the medial skeleton.

A glTF 2.0 binary with named nodes (:data:`RECONSTRUCTION_NODE`, :data:`GHOST_NODE`,
:data:`SKELETON_NODE`), written by trimesh. Its structural check is a verify
concern (:func:`pipeline.verify.preview_check.glb_report`).
"""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.errors import ExportFailed
from pipeline.medial.axis import MedialAxis
from pipeline.progress import reraise_if_host
from pipeline.tolerances import GLB_GHOST_MAX_FACES, SKELETON_GLB_MAX_FACES

__all__ = ["preview_glb", "preview_ghost", "skeleton_trimesh",
           "RECONSTRUCTION_NODE", "GHOST_NODE", "SKELETON_NODE"]

RECONSTRUCTION_NODE = "reconstruction"
GHOST_NODE = "input_ghost"
SKELETON_NODE = "skeleton"


def preview_glb(reconstruction: Mesh, input_mesh: Mesh, *,
                skeleton: MedialAxis | None = None) -> bytes:
    """glTF 2.0 binary with named nodes: the reconstruction, a translucent ghost and,
    if given, the medial ``skeleton`` (its faces, vertex colours by thickness 2r).

    Raises
    ------
    ExportFailed
        If trimesh cannot write the scene or returns something that is not GLB.
    """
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


def preview_ghost(mesh: Mesh, max_faces: int = GLB_GHOST_MAX_FACES) -> Mesh:
    """``mesh`` itself, or a quadric-decimated copy with at most ``max_faces`` triangles."""
    if mesh.n_faces <= max_faces:
        return mesh
    from pipeline.core.meshops import decimate

    try:
        return decimate(mesh, max_faces)
    except Exception as exc:  # a ghost is only a picture: keep the full one rather than fail
        reraise_if_host(exc)
        return mesh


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
