"""FEA meshes from STEP bytes with gmsh: linear (or quadratic) tetrahedra.

gmsh is a process-global C++ library whose mesher may never return (a 3D
Delaunay on a corpus STEP did not finish in 14 min): the public functions run it in
a child process under a wall-clock limit (:mod:`pipeline.gmsh_child`), so a
timeout, a cancellation or a time limit of the worker kills the child. There,
every session initialises gmsh with ``interruptible=False``, silences the
terminal and finalises it in ``finally`` (one session per process at a time).

Outputs: ``mesh.msh`` written by gmsh (MSH 4.1, physical groups ``solid`` (3D)
and ``skin`` (2D)); ``mesh.inp`` and ``mesh.vtu`` written by meshio from the
same nodes/tets, so the Abaqus/CalculiX deck holds only volume elements
(``*ELEMENT, TYPE=C3D4`` / ``C3D10``) plus ``*ELSET, ELSET=solid`` and
``*NSET, NSET=skin``/``solid`` (gmsh's own INP writer would also emit the skin
triangles as ``CPS3`` elements, which a solver would treat as extra elements).
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .errors import ExportFailed
from .fea_formats import sicn_histogram
from .gmsh_child import run_in_child
from .progress import reraise_if_host
from .tolerances import (
    FEA_MIN_SICN_ORDER2,
    FEA_MIN_SIZE_FRACTION,
    FEA_NAME_TRANSFER_MAX_ANGLE_DEG,
    FEA_NETGEN_BELOW_SICN,
    GMSH_MAX_RETRIES,
    GMSH_SURFACE_TIMEOUT_S,
    GMSH_TET_TIMEOUT_S,
)

__all__ = ["FeaMesh", "fea_mesh", "surface_mesh_ok", "named_groups", "transfer_named_groups"]

_GMSH_LOCK = threading.Lock()
_TET4, _TET10 = 4, 11
_ALGO_DELAUNAY, _ALGO_HXT = 1, 10
#: A gmsh surface is a named STEP face if their centres of mass are within this
#: (mm, times sqrt(area) for large faces) and their areas within this fraction.
_NAME_MATCH_MM = 1e-4
_NAME_MATCH_AREA_FRACTION = 1e-4


@dataclass(frozen=True)
class FeaMesh:
    """A tetrahedral mesh and its three serialisations.

    nodes : (n, 3) float64, mm. tets : (k, 4) or (k, 10) int64 node indices.
    skin_nodes : (s,) int64 node indices on the boundary.
    """

    nodes: np.ndarray
    tets: np.ndarray
    skin_nodes: np.ndarray
    msh: bytes
    inp: bytes
    vtu: bytes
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
    from .brep import tessellate
    from .distance import nearest_on_mesh
    from .fea_formats import skin_triangles
    from .ingest import weld
    from .step_names import read_face_names

    try:
        names = read_face_names(step)
    except ExportFailed:
        return fea
    if not names:
        return fea
    skin = skin_triangles(fea.tets, fea.nodes)
    corners = fea.nodes[skin]
    centroids = corners.mean(axis=1)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1), 1e-300)[:, None]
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


def surface_mesh_ok(step: bytes, element_size_mm: float, *,
                    timeout_s: float = GMSH_SURFACE_TIMEOUT_S) -> tuple[bool, str]:
    """Gate: can gmsh mesh every surface of the STEP within ``timeout_s`` (s, in a
    child process)? Returns (ok, message); a timeout or a crashed child fails it."""
    try:
        ok, message = run_in_child(
            "pipeline.fea:_surface_mesh_ok_here",
            {"step": step, "element_size_mm": element_size_mm},
            timeout_s=timeout_s, label="2D surface mesh")
    except ExportFailed as exc:
        return False, exc.message
    return bool(ok), str(message)


def _surface_mesh_ok_here(step: bytes, element_size_mm: float,
                          on_step: Callable[[str, float], None] | None = None,
                          ) -> tuple[bool, str]:
    """:func:`surface_mesh_ok` in this process (the child's side)."""
    def body(tmp: str) -> tuple[bool, str]:
        import gmsh

        try:
            _load(gmsh, step, tmp, element_size_mm)
        except Exception as exc:  # gmsh raises plain Exception with its log line
            reraise_if_host(exc)
            return False, f"gmsh could not import the STEP: {exc}"
        try:
            gmsh.model.mesh.generate(2)
        except Exception as exc:
            reraise_if_host(exc)
            return False, f"gmsh surface mesh failed: {exc}"
        n_tri = sum(len(t) for t in gmsh.model.mesh.getElements(2)[1])
        if n_tri == 0:
            return False, "gmsh produced no surface triangles"
        return True, f"{n_tri} surface triangles"

    return _session(body)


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
    return run_in_child(
        "pipeline.fea:_fea_mesh_here",
        {"step": step, "element_size_mm": element_size_mm, "order": order,
         "named_faces": _named_face_props(step)},
        timeout_s=timeout_s, label="3D mesh", on_step=on_step)


def _fea_mesh_here(step: bytes, element_size_mm: float, order: int,
                   named_faces: dict[str, list[tuple[float, float, float, float]]],
                   on_step: Callable[[str, float], None] | None = None) -> FeaMesh:
    """:func:`fea_mesh` in this process (the child's side)."""
    def body(tmp: str) -> FeaMesh:
        import gmsh

        _call(on_step, "gmsh import", 0.0)
        _load(gmsh, step, tmp, element_size_mm)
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
            gmsh.option.setNumber("Mesh.Algorithm3D", _ALGO_HXT)
            gmsh.option.setNumber("Mesh.Optimize", 0)
            _generate(gmsh, 3)
            algorithm = "HXT"
        _call(on_step, "gmsh optimise", 0.6)
        sicn_before = _qualities(gmsh, _TET4)
        if sicn_before.size and sicn_before.min() < FEA_NETGEN_BELOW_SICN:
            # Netgen's optimiser lifted min SICN from 0.008 to 0.14 on a corpus part (~2 s).
            gmsh.model.mesh.optimize("Netgen")
        stats: dict[str, Any] = {"element_size_mm": element_size_mm, "order_requested": order,
                                 "algorithm_3d": algorithm, "warnings": [],
                                 "min_sicn_before_optimise": float(sicn_before.min())
                                 if sicn_before.size else None}
        if order == 2:
            gmsh.model.mesh.setOrder(2)
            sicn = _qualities(gmsh, _TET10)
            if sicn.size == 0 or sicn.min() <= FEA_MIN_SICN_ORDER2:
                stats["warnings"].append(
                    f"quadratic mesh had {int((sicn <= FEA_MIN_SICN_ORDER2).sum())} inverted "
                    "elements; fell back to linear tetrahedra")
                gmsh.model.mesh.setOrder(1)
        tet_type = _TET10 if gmsh.model.mesh.getElementsByType(_TET10)[0].size else _TET4
        sicn = _qualities(gmsh, tet_type)
        if sicn.size == 0:
            raise ExportFailed("gmsh produced no tetrahedra.")
        stats.update(order=2 if tet_type == _TET10 else 1, n_tets=int(sicn.size),
                     min_sicn=float(sicn.min()), mean_sicn=float(sicn.mean()),
                     n_inverted=int((sicn <= 0).sum()), sicn_histogram=sicn_histogram(sicn))
        _call(on_step, "write FEA files", 0.9)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        msh_path = os.path.join(tmp, "mesh.msh")
        gmsh.write(msh_path)
        with open(msh_path, "rb") as fh:
            msh = fh.read()
        nodes, tets, skin_nodes, index = _arrays(gmsh, tet_type)
        stats.update(n_nodes=int(len(nodes)), n_skin_nodes=int(len(skin_nodes)))
        groups = {name: _surface_triangles(gmsh, tags, index) for name, tags in named.items()}
        stats["named_groups"] = {name: int(len(t)) for name, t in groups.items()}
        inp, vtu = _meshio_files(nodes, tets, skin_nodes, tmp)
        return FeaMesh(nodes, tets, skin_nodes, msh, inp, vtu, stats, groups)

    return _session(body)


def _session(body: Callable[[str], Any]) -> Any:
    import gmsh

    with _GMSH_LOCK, tempfile.TemporaryDirectory(prefix="to2cad_gmsh_") as tmp:
        gmsh.initialize(readConfigFiles=False, interruptible=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.option.setNumber("General.Verbosity", 1)
            return body(tmp)
        except ExportFailed:
            raise
        except Exception as exc:
            reraise_if_host(exc)
            raise ExportFailed(f"gmsh failed: {str(exc).strip() or type(exc).__name__}.") from exc
        finally:
            gmsh.finalize()


def _load(gmsh, step: bytes, tmp: str, size_mm: float) -> None:  # noqa: ANN001
    path = os.path.join(tmp, "model.step")
    with open(path, "wb") as fh:
        fh.write(step)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("to2cad")
    gmsh.model.occ.importShapes(path)
    gmsh.model.occ.synchronize()
    gmsh.option.setNumber("Mesh.MeshSizeMax", size_mm)
    gmsh.option.setNumber("Mesh.MeshSizeMin", size_mm * FEA_MIN_SIZE_FRACTION)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    # Delaunay + gmsh's built-in optimiser (~1 s for 28k tets); HXT is faster but its
    # built-in optimisation took 23 s on the same corpus part, so it is only the fallback.
    gmsh.option.setNumber("Mesh.Algorithm3D", _ALGO_DELAUNAY)
    gmsh.option.setNumber("Mesh.Optimize", 1)
    gmsh.option.setNumber("General.NumThreads", 1)  # one worker per core (DESIGN §6)
    gmsh.option.setNumber("Mesh.ElementOrder", 1)
    gmsh.option.setNumber("Mesh.MaxRetries", GMSH_MAX_RETRIES)


def _generate(gmsh, dim: int) -> None:  # noqa: ANN001
    try:
        gmsh.model.mesh.generate(dim)
    except Exception as exc:
        reraise_if_host(exc)
        raise ExportFailed(f"gmsh could not generate the {dim}D mesh: {exc}") from None


def _qualities(gmsh, elem_type: int) -> np.ndarray:  # noqa: ANN001
    tags, _ = gmsh.model.mesh.getElementsByType(elem_type)
    if len(tags) == 0:
        return np.zeros(0)
    return np.asarray(gmsh.model.mesh.getElementQualities(tags, "minSICN"))


def _named_face_props(step: bytes) -> dict[str, list[tuple[float, float, float, float]]]:
    """{name: [(centre x, y, z (mm), area (mm^2))]} of the STEP's named faces. Read in
    the parent, which has OCP loaded already (importing it costs the child ~2 s).
    Unreadable STEP: no names (gmsh's import in the child then says what is wrong)."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    from .step_names import read_face_names

    try:
        names = read_face_names(step)
    except ExportFailed:
        return {}
    out: dict[str, list[tuple[float, float, float, float]]] = {}
    for name, faces in names.items():
        for face in faces:
            props = GProp_GProps()
            BRepGProp.SurfaceProperties_s(face, props)
            c = props.CentreOfMass()
            out.setdefault(name, []).append((c.X(), c.Y(), c.Z(), props.Mass()))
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


def _arrays(gmsh, tet_type: int,  # noqa: ANN001
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    order = np.argsort(node_tags)
    node_tags = np.asarray(node_tags)[order]
    nodes = np.asarray(coords).reshape(-1, 3)[order]

    def lookup(tags: np.ndarray) -> np.ndarray:  # gmsh node tag -> row of ``nodes``
        return np.searchsorted(node_tags, tags).astype(np.int64)

    _, tet_nodes = gmsh.model.mesh.getElementsByType(tet_type)
    per = 10 if tet_type == _TET10 else 4
    tets = lookup(np.asarray(tet_nodes)).reshape(-1, per)
    skin_tags, _ = gmsh.model.mesh.getNodesForPhysicalGroup(2, _physical_tag(gmsh, 2, "skin"))
    skin = np.unique(lookup(np.asarray(skin_tags))) if len(skin_tags) else np.zeros(0, np.int64)
    used = np.unique(tets)  # drop nodes only on geometry vertices/edges outside tets
    remap = np.full(len(nodes), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    skin = remap[skin]
    return nodes[used], remap[tets], skin[skin >= 0], lambda tags: remap[lookup(tags)]


def _physical_tag(gmsh, dim: int, name: str) -> int:  # noqa: ANN001
    for d, tag in gmsh.model.getPhysicalGroups(dim):
        if gmsh.model.getPhysicalName(d, tag) == name:
            return tag
    raise ExportFailed(f"gmsh lost the physical group {name!r}.")


def _meshio_files(nodes: np.ndarray, tets: np.ndarray, skin: np.ndarray,
                  tmp: str) -> tuple[bytes, bytes]:
    import meshio

    cell_type = "tetra10" if tets.shape[1] == 10 else "tetra"
    mesh = meshio.Mesh(
        nodes, [(cell_type, tets)],
        cell_sets={"solid": [np.arange(len(tets))]},
        point_sets={"skin": skin, "solid": np.arange(len(nodes))},
    )
    inp_path, vtu_path = os.path.join(tmp, "mesh.inp"), os.path.join(tmp, "mesh.vtu")
    meshio.abaqus.write(inp_path, mesh)
    on_skin = np.isin(np.arange(len(nodes)), skin).astype(np.uint8)
    vtu_mesh = meshio.Mesh(nodes, [(cell_type, tets)], point_data={"skin": on_skin})
    vtu_mesh.write(vtu_path, file_format="vtu")
    with open(inp_path, "rb") as fa, open(vtu_path, "rb") as fb:
        return fa.read(), fb.read()


def _call(cb: Callable[[str, float], None] | None, name: str, fraction: float) -> None:
    if cb is not None:
        cb(name, fraction)

