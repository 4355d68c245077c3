"""FEA mesh files with named groups: ``mesh.msh``, ``mesh.inp``, ``mesh.bdf``, ``mesh.vtu``.

Input is one tetrahedral mesh (nodes (n, 3) mm; tets (k, 4) or (k, 10) in gmsh's
node order) and named face groups, each an (f, 3) array of boundary triangles
(corner node indices). ``skin`` (the whole boundary) is always written; the
volume group is ``solid``. Groups come from the geometry (named STEP faces)
or are found geometrically (:func:`face_groups_in_regions`, e.g. the load
case's support and load regions), so the writers do not care where they came from.
A job's files are written once, by the export stage
(:func:`pipeline.export.fea.artifacts.fea_artifacts`).

- ``mesh.msh``: MSH 4.1 (gmsh, discrete entities), physical groups ``solid``
  (3D) and one 2D group per face group (a triangle is listed once per group).
- ``mesh.inp``: Abaqus/CalculiX deck written here: ``*NODE``, ``*ELEMENT``
  (C3D4/C3D10), ``*ELSET, ELSET=solid``, per group ``*NSET`` and an element-based
  ``*SURFACE`` (TYPE=ELEMENT) built from one ``*ELSET`` per tet face number.
- ``mesh.bdf``: Nastran bulk data (meshio): GRID + CTETRA.
- ``mesh.vtu``: VTK XML (meshio), with point data ``skin`` (0/1).
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Mapping

import numpy as np

from pipeline.core.mesh import triangle_normals
from pipeline.core.unique import unique_ints
from pipeline.export.fea.tets import skin_triangles
from pipeline.ingest.loadcase import Region
from pipeline.kernels.gmsh import TET4, TET10, session

__all__ = ["fea_files", "face_groups_in_regions", "GMSH_TO_VTK_TET10"]

#: gmsh's tet10 edge-node order (…, 3-2, 3-1) → VTK/Abaqus/meshio (…, 1-3, 2-3).
GMSH_TO_VTK_TET10 = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 8])
#: Abaqus face numbers of a tetrahedron: S1..S4 as corner-index sets.
_ABAQUS_TET_FACES = ((0, 1, 2), (0, 1, 3), (1, 2, 3), (0, 2, 3))


def face_groups_in_regions(nodes: np.ndarray, skin: np.ndarray,
                           regions: Mapping[str, Region]) -> dict[str, np.ndarray]:
    """Boundary triangles whose three corners lie in each region (and face its way)."""
    groups = {}
    normals = triangle_normals(nodes[skin])
    for name, region in regions.items():
        inside = region.contains(nodes)
        keep = inside[skin].all(axis=1) & region.faces_toward(normals)
        groups[name] = skin[keep]
    return groups


def fea_files(nodes: np.ndarray, tets: np.ndarray,
              face_groups: Mapping[str, np.ndarray],
              ) -> tuple[dict[str, bytes], dict[str, dict[str, int]]]:
    """The four files (bytes by name) and per-group triangle/node counts.

    ``tets`` in gmsh node order; ``face_groups`` without ``skin`` get it added first.
    """
    tets = np.asarray(tets, dtype=np.int64)
    vtk_tets = tets[:, GMSH_TO_VTK_TET10] if tets.shape[1] == 10 else tets
    groups = {"skin": skin_triangles(tets, nodes), **dict(face_groups)}
    with tempfile.TemporaryDirectory(prefix="to2cad_fea_") as tmp:
        files = {"mesh.msh": _msh(nodes, tets, groups),
                 "mesh.inp": _inp(nodes, vtk_tets, groups),
                 "mesh.bdf": _bdf(nodes, vtk_tets),
                 "mesh.vtu": _vtu(nodes, vtk_tets, groups["skin"], tmp)}
    counts = {name: {"n_triangles": int(len(tri)), "n_nodes": int(len(unique_ints(tri)[0]))}
              for name, tri in groups.items()}
    return files, counts


def _cell_type(tets: np.ndarray) -> str:
    return "tetra10" if tets.shape[1] == 10 else "tetra"


def _msh(nodes: np.ndarray, tets: np.ndarray, groups: dict[str, np.ndarray]) -> bytes:
    """MSH 4.1 from arrays via gmsh discrete entities (``tets`` in gmsh order)."""
    def body(tmp: str) -> bytes:
        import gmsh

        gmsh.model.add("fea")
        vol = gmsh.model.addDiscreteEntity(3)
        gmsh.model.mesh.addNodes(3, vol, np.arange(1, len(nodes) + 1), nodes.ravel())
        elem_type = TET10 if tets.shape[1] == 10 else TET4
        gmsh.model.mesh.addElementsByType(vol, elem_type, np.arange(1, len(tets) + 1),
                                          (tets + 1).ravel())
        gmsh.model.addPhysicalGroup(3, [vol], name="solid")
        next_tag = len(tets) + 1
        for name, tri in groups.items():
            if len(tri) == 0:
                continue
            surf = gmsh.model.addDiscreteEntity(2)
            gmsh.model.mesh.addElementsByType(surf, 2, np.arange(next_tag, next_tag + len(tri)),
                                              (np.asarray(tri) + 1).ravel())
            next_tag += len(tri)
            gmsh.model.addPhysicalGroup(2, [surf], name=name)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        path = os.path.join(tmp, "mesh.msh")
        gmsh.write(path)
        with open(path, "rb") as fh:
            return fh.read()

    return session(body)


def _inp(nodes: np.ndarray, tets: np.ndarray, groups: dict[str, np.ndarray]) -> bytes:
    out = io.StringIO()
    out.write("*HEADING\nto2cad FEA mesh; units mm, N, MPa\n*NODE\n")
    np.savetxt(out, np.column_stack([np.arange(1, len(nodes) + 1), nodes]),
               fmt=["%d", "%.9g", "%.9g", "%.9g"], delimiter=", ")
    kind = "C3D10" if tets.shape[1] == 10 else "C3D4"
    out.write(f"*ELEMENT, TYPE={kind}\n")
    np.savetxt(out, np.column_stack([np.arange(1, len(tets) + 1), tets + 1]), fmt="%d",
               delimiter=", ")
    out.write(f"*ELSET, ELSET=solid, GENERATE\n1, {len(tets)}, 1\n")
    _id_list(out, "*NSET, NSET=solid", np.arange(1, len(nodes) + 1))
    face_index = _face_index(tets)
    for name, tri in groups.items():
        if len(tri) == 0:
            continue
        _id_list(out, f"*NSET, NSET={name}", unique_ints(tri)[0] + 1)
        elem, face = _lookup_faces(face_index, tri)
        surface_lines = []
        for s in range(4):
            ids = elem[face == s] + 1
            if ids.size:
                _id_list(out, f"*ELSET, ELSET={name}_S{s + 1}", ids)
                surface_lines.append(f"{name}_S{s + 1}, S{s + 1}\n")
        out.write(f"*SURFACE, NAME={name}, TYPE=ELEMENT\n" + "".join(surface_lines))
    return out.getvalue().encode("ascii")


def _id_list(out: io.StringIO, header: str, ids: np.ndarray) -> None:
    out.write(header + "\n")
    ids = np.asarray(ids, dtype=np.int64)
    for start in range(0, len(ids), 16):
        out.write(", ".join(map(str, ids[start:start + 16])) + "\n")


def _face_index(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted keys of every (tet, Abaqus face) corner triple, and the order."""
    keys = np.concatenate([np.sort(tets[:, list(f)], axis=1) for f in _ABAQUS_TET_FACES])
    packed = _pack(keys)
    order = np.argsort(packed)
    return packed[order], order


def _lookup_faces(index: tuple[np.ndarray, np.ndarray],
                  tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    packed, order = index
    n_tets = len(order) // 4
    pos = np.searchsorted(packed, _pack(np.sort(tri, axis=1)))
    pos = np.clip(pos, 0, len(packed) - 1)
    found = order[pos]
    return found % n_tets, found // n_tets


def _pack(keys: np.ndarray) -> np.ndarray:
    k = keys.astype(np.int64)
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def _bdf(nodes: np.ndarray, tets: np.ndarray) -> bytes:
    """Nastran bulk data: large-field GRID* (16-character reals) and small-field CTETRA.

    meshio's writer asserts on some reals in 8-character fields, hence written here.
    CTETRA's 10-node order (G5..G10 on edges 1-2, 2-3, 3-1, 1-4, 2-4, 3-4) is VTK's.
    """
    out = io.StringIO()
    out.write("$ to2cad FEA mesh; units mm, N, MPa\nBEGIN BULK\n")
    # one printf format per card through np.savetxt (C's %-16.9E is Python's <16.9E):
    # the per-row f-strings took 1.4 s on a 15k-tet mesh
    ids = np.arange(1, len(nodes) + 1, dtype=np.float64)
    grid = np.column_stack([ids, np.zeros(len(nodes)), np.asarray(nodes, dtype=np.float64)])
    if len(grid):
        np.savetxt(out, grid, fmt="GRID*   %-16d%-16d%-16.9E%-16.9E\n*       %-16.9E",
                   delimiter="")
    cards = np.column_stack([np.arange(1, len(tets) + 1), np.ones(len(tets), np.int64),
                             np.asarray(tets, dtype=np.int64) + 1])
    if len(cards):
        fmt = "CTETRA  " + "%-8d" * (2 + min(tets.shape[1], 6))
        if tets.shape[1] == 10:
            fmt += "\n+       " + "%-8d" * 4
        np.savetxt(out, cards, fmt=fmt, delimiter="")
    out.write("PSOLID  1       1\nENDDATA\n")
    return out.getvalue().encode("ascii")


def _vtu(nodes: np.ndarray, tets: np.ndarray, skin: np.ndarray, tmp: str) -> bytes:
    import meshio

    on_skin = np.zeros(len(nodes), dtype=np.uint8)
    on_skin[np.asarray(skin).ravel()] = 1
    path = os.path.join(tmp, "mesh.vtu")
    meshio.Mesh(nodes, [(_cell_type(tets), tets)], point_data={"skin": on_skin}).write(
        path, file_format="vtu")
    with open(path, "rb") as fh:
        return fh.read()
