"""The faceted strategy: the prepared mesh as a planar-face solid, the fallback that
always closes.

One planar face per triangle, built topologically
(:func:`pipeline.kernels.occ.faceted_solid`); coplanar faces merged when that keeps the
STEP valid. A mesh OCC cannot build edge by edge — an edge shorter than OCC's
confusion distance ("Could not make an edge between vertices (2052, 2156)" on a public
mesh) — has those edges collapsed first (:func:`buildable_mesh`) and is repaired when
that opened it; if the topological build still fails, the triangles are sewn
(``BRepBuilderAPI_Sewing``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import compact, orient_outward, repair
from pipeline.core.topology import Body, edge_stats, split_bodies
from pipeline.errors import ReconstructionFailed
from pipeline.kernels.occ import faceted_solid, fix_orientation, sewn_solid, unify_faces
from pipeline.progress import ProgressFn
from pipeline.reconstruct.contract import ReconstructInputs, StrategyResult
from pipeline.reconstruct.gates import Judge, Judged, solid_ok
from pipeline.tolerances import FACETED_WELD_TOLERANCE_MM

__all__ = ["faceted", "buildable_mesh"]


def faceted(inputs: ReconstructInputs, judge: Judge,
            progress: ProgressFn) -> StrategyResult:
    """Faceted solid; candidates in order of preference, judged after a STEP round trip.

    1. the topological build with coplanar faces merged (fewest faces);
    2. the same build, one face per triangle (merging can break validity);
    3. the triangles sewn with BRepBuilderAPI_Sewing (if the direct build fails).
    """
    progress("weld", 0.0)
    mesh, bodies, welded = buildable_mesh(inputs.mesh, inputs.bodies)
    warnings: list[str] = [welded] if welded else []
    progress("build", 0.05)
    built: list[Any] = []

    def topological() -> Any:
        if not built:
            built.append(fix_orientation(faceted_solid(mesh, bodies)))
        return built[0]

    candidates: list[tuple[str, Callable[[], Any]]] = [
        ("merged coplanar faces", lambda: unify_faces(topological())),
        ("one face per triangle", topological),
        ("sewn triangles", lambda: fix_orientation(sewn_solid(mesh, bodies))),
    ]
    chosen: tuple[str, Judged] | None = None
    for k, (label, make) in enumerate(candidates):
        progress(f"judge {label}", 0.2 + 0.25 * k)
        try:
            shape = make()
        except ReconstructionFailed as exc:
            warnings.append(f"{label}: {exc.message}")
            continue
        judged = judge(shape, full=False)
        ok = solid_ok(judged.check, len(bodies))
        if chosen is None or ok:
            chosen = (label, judged)
        if ok:
            break
        warnings.append(f"{label}: the STEP did not re-read as {len(bodies)} valid closed "
                        f"solid(s) (valid={judged.check.valid}, solids={judged.check.n_solids}, "
                        f"free edges={judged.check.n_free_edges})")
    if chosen is None:
        raise ReconstructionFailed("No faceted solid could be built: " + "; ".join(warnings))
    label, best = chosen
    progress("gates", 0.85)
    judged = judge.finish(best)
    return StrategyResult(judged, warnings=tuple(warnings),
                          details={"variant": label, "n_faces_before_merge": mesh.n_faces})


def buildable_mesh(mesh: Mesh, bodies: tuple[Body, ...]
                   ) -> tuple[Mesh, tuple[Body, ...], str | None]:
    """``mesh`` with every edge shorter than ``FACETED_WELD_TOLERANCE_MM`` collapsed (OCC
    cannot make an edge between its ends) and the faces that collapsed dropped, repaired
    if that left it open; (mesh, its bodies, a sentence for the report or None when no
    edge was that short)."""
    edges = np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    short = edges[np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]],
                                 axis=1) <= FACETED_WELD_TOLERANCE_MM]
    if not len(short):
        return mesh, bodies, None
    n = mesh.n_vertices
    graph = coo_matrix((np.ones(len(short)), (short[:, 0], short[:, 1])), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    faces = group[mesh.faces]
    kept = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & \
        (faces[:, 0] != faces[:, 2])
    first = np.full(group.max() + 1, -1)
    first[group[::-1]] = np.arange(n)[::-1]  # each group at its lowest-index vertex
    welded = compact(mesh.vertices[first], faces, keep=kept)
    if not edge_stats(welded.faces).is_closed_oriented:
        welded = orient_outward(repair(welded))
    return welded, tuple(split_bodies(welded)), (
        f"edges shorter than {FACETED_WELD_TOLERANCE_MM:g} mm collapsed before the faceted "
        f"build ({n - int(group.max()) - 1} vertices, {mesh.n_faces - welded.n_faces} faces "
        "fewer)")
