"""Tetrahedra inside a closed triangle surface (gmsh discrete volume).

The always-works FEA route (DESIGN §5: 2–11 s) when a STEP cannot be meshed,
and the mesher of the design proposal for the stiffness check. The surface
triangles are kept as the boundary mesh (no CAD, so no exact surface types);
the interior is grown up to ``element_size_mm``. One closed shell per body.
gmsh runs in a child process under a wall-clock limit (:mod:`pipeline.kernels.gmsh_child`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh, triangle_normals
from pipeline.errors import ExportFailed
from pipeline.export.fea.mesh import FeaMesh
from pipeline.export.fea.tets import sicn_histogram
from pipeline.kernels.gmsh import TET4, element_qualities, optimise_tets, session, tet_arrays
from pipeline.kernels.gmsh_child import run_in_child
from pipeline.progress import reraise_if_host
from pipeline.tolerances import GMSH_TET_TIMEOUT_S

__all__ = ["surface_tet_mesh", "surface_tet_mesh_in_process"]


def surface_tet_mesh(surface: Mesh, *, element_size_mm: float, reason: str = "",
                     on_step: Callable[[str, float], None] | None = None,
                     timeout_s: float = GMSH_TET_TIMEOUT_S) -> FeaMesh:
    """Linear tet mesh of the closed, outward-wound ``surface`` (mm).

    Returns a :class:`FeaMesh` without face groups whose ``stats`` say ``source: surface``.
    ``on_step`` is called at least every ``GMSH_CHILD_PROGRESS_S`` while gmsh works
    (what it raises kills gmsh and propagates); ``timeout_s`` limits the run (s).

    Raises
    ------
    ExportFailed
        If gmsh cannot recover the surface or fill it within ``timeout_s``.
    """
    return run_in_child(
        "pipeline.export.fea.surface:surface_tet_mesh_in_process",
        {"vertices": np.asarray(surface.vertices), "faces": np.asarray(surface.faces),
         "element_size_mm": element_size_mm, "reason": reason},
        timeout_s=timeout_s, label="3D mesh of the surface", on_step=on_step)


def surface_tet_mesh_in_process(vertices: np.ndarray, faces: np.ndarray,
                                element_size_mm: float, reason: str,
                                on_step: Callable[[str, float], None] | None = None,
                                ) -> FeaMesh:
    """:func:`surface_tet_mesh` in this process (the child's side)."""
    from pipeline.core.topology import split_bodies

    surface = Mesh(vertices, faces)
    bodies = split_bodies(surface)

    def body(tmp: str) -> FeaMesh:
        import gmsh

        gmsh.model.add("surface")
        for k, b in enumerate(bodies):
            loops = [gmsh.model.geo.addSurfaceLoop([_merge_shell(gmsh, surface, shell, tmp,
                                                                  f"b{k}s{j}")])
                     for j, shell in enumerate((b.outer, *b.cavities))]
            gmsh.model.geo.addVolume(loops)
        gmsh.model.geo.synchronize()
        surfaces = [t for _, t in gmsh.model.getEntities(2)]
        gmsh.option.setNumber("Mesh.MeshSizeMax", element_size_mm)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("General.NumThreads", 1)
        vols = [t for _, t in gmsh.model.getEntities(3)]
        gmsh.model.addPhysicalGroup(3, vols, name="solid")
        gmsh.model.addPhysicalGroup(2, surfaces, name="skin")
        if on_step is not None:
            on_step("gmsh surface fill", 0.0)
        try:
            gmsh.model.mesh.generate(3)
        except Exception as exc:
            reraise_if_host(exc)
            raise ExportFailed(f"gmsh could not fill the surface with tetrahedra: {exc}") from None
        if element_qualities(TET4).size == 0:
            raise ExportFailed("gmsh produced no tetrahedra inside the surface.")
        if on_step is not None:
            on_step("gmsh optimise", 0.8)
        optimised = optimise_tets()
        sicn = element_qualities(TET4)
        nodes, tets, skin, _ = tet_arrays(TET4)
        stats: dict[str, Any] = {
            "source": "surface", "element_size_mm": element_size_mm, "order": 1, **optimised,
            "n_tets": int(len(tets)), "n_nodes": int(len(nodes)), "min_sicn": float(sicn.min()),
            "mean_sicn": float(sicn.mean()), "n_inverted": int((sicn <= 0).sum()),
            "sicn_histogram": sicn_histogram(sicn),
            "warnings": [reason] if reason else []}
        return FeaMesh(nodes, tets, skin, stats)

    return session(body)


def _merge_shell(gmsh: Any, surface: Mesh, faces: np.ndarray, tmp: str, name: str) -> int:
    """Merge one closed shell as an STL; returns its discrete surface tag."""
    before = {t for _, t in gmsh.model.getEntities(2)}
    path = os.path.join(tmp, f"{name}.stl")
    with open(path, "wb") as fh:
        fh.write(_binary_stl(surface.vertices[surface.faces[faces]]))
    gmsh.merge(path)
    new = [t for _, t in gmsh.model.getEntities(2) if t not in before]
    if len(new) != 1:
        raise ExportFailed(f"gmsh read {len(new)} surfaces from one shell.")
    return new[0]


def _binary_stl(triangles: np.ndarray) -> bytes:
    """Binary STL of (m, 3, 3) corners. The header must not be all zero bytes: gmsh
    4.15 refused such a file of 12 triangles ("Error loading")."""
    records = np.zeros(len(triangles), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                              ("a", "<u2")])
    records["n"] = triangle_normals(triangles)
    records["v"] = triangles
    header = b"binary STL written by to2cad".ljust(80, b" ")
    return header + np.uint32(len(triangles)).tobytes() + records.tobytes()

