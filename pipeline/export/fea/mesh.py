"""FEA meshes from STEP bytes with gmsh: linear (or quadratic) tetrahedra.

gmsh is a process-global C++ library whose mesher may never return (a 3D
Delaunay on a corpus STEP did not finish in 14 min): the public functions run it in
a child process under a wall-clock limit (:mod:`pipeline.kernels.gmsh_child`), so a
timeout, a cancellation or a time limit of the worker kills the child. There,
gmsh runs in one session of :func:`pipeline.kernels.gmsh.session`; the functions
``*_in_process`` are the child's side (the child calls them by name).

Output: a :class:`FeaMesh` (arrays, statistics, the STEP's named faces as face
groups). The files are written once, by the export stage
(:func:`pipeline.export.fea.artifacts.fea_artifacts`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.core.mesh import triangle_normals
from pipeline.errors import ExportFailed
from pipeline.export.fea.tets import sicn_histogram, skin_triangles
from pipeline.kernels.gmsh import (
    ALGO_HXT,
    TET4,
    TET10,
    element_qualities,
    load_step,
    optimise_tets,
    session,
    tet_arrays,
)
from pipeline.kernels.gmsh_child import ChildCall, start_in_child
from pipeline.progress import reraise_if_host
from pipeline.tolerances import (
    FEA_MIN_SICN_ORDER2,
    FEA_NAME_TRANSFER_MAX_ANGLE_DEG,
    GMSH_TET_TIMEOUT_S,
)

__all__ = ["FeaMesh", "fea_mesh", "start_fea_mesh", "named_groups", "transfer_named_groups",
           "fea_mesh_in_process"]

#: A gmsh surface is a named STEP face if their centres of mass are within this
#: (mm, times sqrt(area) for large faces) and their areas within this fraction.
_NAME_MATCH_MM = 1e-4
_NAME_MATCH_AREA_FRACTION = 1e-4


@dataclass(frozen=True)
class FeaMesh:
    """A tetrahedral mesh (its files: :func:`pipeline.export.fea.formats.fea_files`).

    nodes : (n, 3) float64, mm. tets : (k, 4) or (k, 10) int64 node indices, in
    gmsh's node order. skin_nodes : (s,) int64 node indices on the boundary.
    """

    nodes: np.ndarray
    tets: np.ndarray
    skin_nodes: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    #: named face groups of the STEP (``bolt_hole_1`` …): (f, 3) corner node indices
    #: of their boundary triangles (orientation as gmsh meshed them; see :func:`named_groups`).
    face_groups: dict[str, np.ndarray] = field(default_factory=dict)


def named_groups(fea: FeaMesh, skin: np.ndarray) -> dict[str, np.ndarray]:
    """``fea.face_groups`` as rows of ``skin`` ((f, 3) outward boundary triangles)."""
    if not fea.face_groups:
        return {}
    key = {tuple(sorted(t)): i for i, t in enumerate(np.asarray(skin).tolist())}
    out = {}
    for name, tris in fea.face_groups.items():
        rows = [key[k] for k in map(tuple, np.sort(tris, axis=1).tolist()) if k in key]
        out[name] = np.asarray(skin)[np.asarray(rows, dtype=np.int64)].reshape(-1, 3)
    return out


def transfer_named_groups(step: bytes, fea: FeaMesh, *, tolerance_mm: float) -> FeaMesh:
    """``fea`` with the STEP's named faces as face groups, found by distance.

    For a tet mesh filled from a surface instead of the STEP (export's fallbacks), whose
    boundary triangles have no CAD face behind them: a boundary triangle joins a named
    group when its centroid and corners are within ``tolerance_mm`` of that face (so it
    does not spill over the face's rim) and its normal is within
    ``FEA_NAME_TRANSFER_MAX_ANGLE_DEG`` of the face's there (either sense: the sense of
    a face read back from STEP is not the solid's). An unreadable STEP or one without
    names returns ``fea`` unchanged.
    """
    from pipeline.core.distance import nearest_on_mesh
    from pipeline.core.meshops import weld
    from pipeline.kernels.occ import tessellate
    from pipeline.kernels.step import read_face_names

    try:
        names = read_face_names(step)
    except ExportFailed:
        return fea
    if not names:
        return fea
    skin = skin_triangles(fea.tets, fea.nodes)
    corners = fea.nodes[skin]
    centroids = corners.mean(axis=1)
    normals = triangle_normals(corners)
    cos_max = np.cos(np.radians(FEA_NAME_TRANSFER_MAX_ANGLE_DEG))
    groups: dict[str, np.ndarray] = {}
    for name, faces in names.items():
        parts = []
        for face in faces:
            try:
                parts.append(tessellate(face, tolerance_mm / 4).triangles)
            except ExportFailed:  # a face BRepMesh cannot mesh just gets no group
                continue
        if not parts:
            continue
        triangles = np.concatenate(parts)
        near = np.flatnonzero(((centroids >= triangles.min(axis=(0, 1)) - tolerance_mm)
                               & (centroids <= triangles.max(axis=(0, 1)) + tolerance_mm)
                               ).all(axis=1))
        if not near.size:
            continue
        points = np.concatenate([centroids[near], corners[near].reshape(-1, 3)])
        dist, face_normals = nearest_on_mesh(points, weld(triangles))
        agree = np.abs(np.einsum("ij,ij->i", face_normals[:len(near)], normals[near])) >= cos_max
        on_face = (dist[:len(near)] <= tolerance_mm) & (
            dist[len(near):].reshape(-1, 3).max(axis=1) <= tolerance_mm)
        rows = near[on_face & agree]
        if rows.size:
            groups[name] = skin[rows]
    stats = {**fea.stats, "named_groups": {n: int(len(t)) for n, t in groups.items()},
             "named_groups_found_within_mm": tolerance_mm}
    return replace(fea, face_groups=groups, stats=stats)


def fea_mesh(
    step: bytes,
    *,
    element_size_mm: float,
    order: int = 1,
    on_step: Callable[[str, float], None] | None = None,
    timeout_s: float = GMSH_TET_TIMEOUT_S,
) -> FeaMesh:
    """Tetrahedral mesh of the solid(s) in ``step``, made in a child process.

    Parameters
    ----------
    step : STEP bytes (mm).
    element_size_mm : target tet edge length; the minimum is a fraction of it.
    order : 1 linear; 2 quadratic, falling back to linear (with a warning in
        ``stats``) if any second-order element is inverted (min SICN <= 0).
    on_step : ``(sub_step, fraction_of_export)`` callback for 2D / 3D / optimise,
        called at least every ``GMSH_CHILD_PROGRESS_S`` while gmsh works; an
        exception it raises kills gmsh and propagates unchanged.
    timeout_s : wall-clock limit (s) of the whole gmsh run.

    Raises
    ------
    ExportFailed
        If gmsh cannot import or mesh the shape, or does not finish within ``timeout_s``.
    """
    with start_fea_mesh(step, element_size_mm=element_size_mm, order=order,
                        timeout_s=timeout_s) as call:
        return call.result(on_step)


def start_fea_mesh(step: bytes, *, element_size_mm: float, order: int = 1,
                   timeout_s: float = GMSH_TET_TIMEOUT_S) -> ChildCall:
    """:func:`fea_mesh` started in its child and not waited for: its
    :meth:`~pipeline.kernels.gmsh_child.ChildCall.result` (with ``on_step``) is the
    :class:`FeaMesh` (and raises as :func:`fea_mesh` does); a ``with`` block kills it
    unread."""
    return start_in_child(
        "pipeline.export.fea.mesh:fea_mesh_in_process",
        {"step": step, "element_size_mm": element_size_mm, "order": order,
         "named_faces": _named_face_props(step)},
        timeout_s=timeout_s, label="3D mesh")


def fea_mesh_in_process(step: bytes, element_size_mm: float, order: int,
                        named_faces: dict[str, list[tuple[float, float, float, float]]],
                        on_step: Callable[[str, float], None] | None = None) -> FeaMesh:
    """:func:`fea_mesh` in this process (the child's side)."""
    def body(tmp: str) -> FeaMesh:
        import gmsh

        _call(on_step, "gmsh import", 0.0)
        load_step(gmsh, step, tmp, element_size_mm)
        vols = [t for _, t in gmsh.model.getEntities(3)]
        if not vols:
            raise ExportFailed("gmsh found no volume in the STEP file.")
        skin = [t for _, t in gmsh.model.getBoundary([(3, v) for v in vols],
                                                       combined=True, oriented=False)]
        gmsh.model.addPhysicalGroup(3, vols, name="solid")
        gmsh.model.addPhysicalGroup(2, [abs(s) for s in skin], name="skin")
        named = _named_surfaces(gmsh, named_faces)
        for name, tags in named.items():
            gmsh.model.addPhysicalGroup(2, tags, name=name)
        _call(on_step, "gmsh 2D", 0.1)
        _generate(gmsh, 2)
        unmeshed = [t for _, t in gmsh.model.getEntities(2)
                    if not any(len(e) for e in gmsh.model.mesh.getElements(2, t)[1])]
        if unmeshed:  # the 3D mesh of an open boundary would make no tetrahedra
            raise ExportFailed(f"gmsh could not mesh {len(unmeshed)} surface(s) of the STEP "
                               f"(tags {', '.join(map(str, unmeshed[:5]))}).")
        _call(on_step, "gmsh 3D", 0.3)
        try:
            _generate(gmsh, 3)
            algorithm = "Delaunay"
        except ExportFailed:
            gmsh.model.mesh.clear()
            gmsh.option.setNumber("Mesh.Algorithm3D", ALGO_HXT)
            gmsh.option.setNumber("Mesh.Optimize", 0)
            _generate(gmsh, 3)
            algorithm = "HXT"
        _call(on_step, "gmsh optimise", 0.6)
        # Netgen's optimiser alone lifted min SICN from 0.008 to 0.14 on a corpus part (~2 s).
        stats: dict[str, Any] = {"element_size_mm": element_size_mm, "order_requested": order,
                                 "algorithm_3d": algorithm, "warnings": [], **optimise_tets()}
        if order == 2:
            gmsh.model.mesh.setOrder(2)
            sicn = element_qualities(TET10)
            if sicn.size == 0 or sicn.min() <= FEA_MIN_SICN_ORDER2:
                stats["warnings"].append(
                    f"quadratic mesh had {int((sicn <= FEA_MIN_SICN_ORDER2).sum())} inverted "
                    "elements; fell back to linear tetrahedra")
                gmsh.model.mesh.setOrder(1)
        tet_type = TET10 if gmsh.model.mesh.getElementsByType(TET10)[0].size else TET4
        sicn = element_qualities(tet_type)
        if sicn.size == 0:
            raise ExportFailed("gmsh produced no tetrahedra.")
        stats.update(order=2 if tet_type == TET10 else 1, n_tets=int(sicn.size),
                     min_sicn=float(sicn.min()), mean_sicn=float(sicn.mean()),
                     n_inverted=int((sicn <= 0).sum()), sicn_histogram=sicn_histogram(sicn))
        _call(on_step, "gmsh read mesh", 0.9)
        nodes, tets, skin_nodes, index = tet_arrays(tet_type)
        stats.update(n_nodes=int(len(nodes)), n_skin_nodes=int(len(skin_nodes)))
        groups = {name: _surface_triangles(gmsh, tags, index) for name, tags in named.items()}
        stats["named_groups"] = {name: int(len(t)) for name, t in groups.items()}
        return FeaMesh(nodes, tets, skin_nodes, stats, groups)

    return session(body)


def _generate(gmsh, dim: int) -> None:  # noqa: ANN001
    try:
        gmsh.model.mesh.generate(dim)
    except Exception as exc:
        reraise_if_host(exc)
        raise ExportFailed(f"gmsh could not generate the {dim}D mesh: {exc}") from None


def _named_face_props(step: bytes) -> dict[str, list[tuple[float, float, float, float]]]:
    """{name: [(centre x, y, z (mm), area (mm^2))]} of the STEP's named faces. Read in
    the parent, which has OCP loaded already (importing it costs the child ~2 s).
    Unreadable STEP: no names (gmsh's import in the child then says what is wrong)."""
    from pipeline.kernels.faces import face_centroid
    from pipeline.kernels.occ import face_area
    from pipeline.kernels.step import read_face_names

    try:
        names = read_face_names(step)
    except ExportFailed:
        return {}
    out: dict[str, list[tuple[float, float, float, float]]] = {}
    for name, faces in names.items():
        for face in faces:
            x, y, z = (float(v) for v in face_centroid(face))
            out.setdefault(name, []).append((x, y, z, face_area(face)))
    return out


def _named_surfaces(gmsh, named_faces: dict[str, list[tuple[float, float, float, float]]],  # noqa: ANN001
                    ) -> dict[str, list[int]]:
    """{name: [gmsh surface tags]} of the STEP's named faces, matched by centre of mass
    and area (gmsh's STEP import does not carry sub-shape names)."""
    if not named_faces:
        return {}
    tags = [t for _, t in gmsh.model.getEntities(2)]
    centres = np.array([gmsh.model.occ.getCenterOfMass(2, t) for t in tags]).reshape(-1, 3)
    areas = np.array([gmsh.model.occ.getMass(2, t) for t in tags])
    out: dict[str, list[int]] = {}
    for name, faces in named_faces.items():
        for cx, cy, cz, a in faces:
            dist = np.linalg.norm(centres - np.array([cx, cy, cz]), axis=1)
            ok = (dist <= _NAME_MATCH_MM * max(1.0, np.sqrt(a))) & (
                np.abs(areas - a) <= _NAME_MATCH_AREA_FRACTION * max(a, 1e-12))
            out.setdefault(name, []).extend(tags[i] for i in np.flatnonzero(ok)
                                            if tags[i] not in out[name])
    return {name: t for name, t in out.items() if t}


def _surface_triangles(gmsh, tags: list[int], index: Callable[[np.ndarray], np.ndarray],  # noqa: ANN001
                       ) -> np.ndarray:
    """(f, 3) corner node indices (rows of the FeaMesh nodes) of surfaces ``tags``."""
    out = []
    for tag in tags:
        types, _, node_tags = gmsh.model.mesh.getElements(2, tag)
        for etype, nt in zip(types, node_tags, strict=True):
            per = gmsh.model.mesh.getElementProperties(etype)[3]
            out.append(index(np.asarray(nt)).reshape(-1, per)[:, :3])
    tris = np.concatenate(out) if out else np.zeros((0, 3), np.int64)
    return tris[(tris >= 0).all(axis=1)]


def _call(cb: Callable[[str, float], None] | None, name: str, fraction: float) -> None:
    if cb is not None:
        cb(name, fraction)
