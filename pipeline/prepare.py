"""Stage 2 — prepare: repair and decimate to a closed, outward-oriented mesh.

Repair and quadric edge-collapse decimation (Garland & Heckbert 1997) are done
with pymeshlab. A mesh larger than ``fit_faces`` is decimated in two steps, first
to ``fit_faces`` — the copy ideal-geometry detection fits on (``fit_surface``),
so that it need not decimate the same mesh again — then on to the target.

The result is checked here rather than trusted: every edge must have exactly two
faces with opposite winding, no face may intersect another, every outer shell
must have positive and every cavity negative volume. A failed check retries with
a gentler decimation (from the repaired mesh when the fit copy gave none) and
finally keeps the repaired mesh undecimated, with a warning.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ReconstructionFailed
from .ideal.constants import MAX_FIT_FACES
from .ingest import compact
from .mesh import Mesh, signed_volume
from .tolerances import MAX_HOLE_EDGES, MAX_UNDECIMATED_FACES, PREPARE_VOLUME_WARN_FRACTION
from .topology import Body, edge_stats, split_bodies

__all__ = ["PrepareResult", "prepare", "repair", "decimate", "orient_outward",
           "self_intersecting_faces"]

#: Decimation targets tried in turn, as multiples of the requested target.
_TARGET_MULTIPLIERS = (1.0, 1.5, 2.5, 4.0)


@dataclass(frozen=True)
class PrepareResult:
    """Output of :func:`prepare`.

    mesh : the mesh to reconstruct (closed, outward, decimated), mm.
    bodies : its bodies.
    reference : what the reconstruction is judged against — the input mesh when
        it was closed, else the repaired input (a volume and a two-sided distance
        are not defined for an open surface).
    fit_surface : the repaired input decimated to ``fit_faces`` (the surface
        :func:`pipeline.ideal.detect_ideal_geometry` fits primitives on), None when
        the input had no more faces than that.
    """

    mesh: Mesh
    bodies: tuple[Body, ...]
    reference: Mesh
    report: dict[str, Any] = field(default_factory=dict)
    fit_surface: Mesh | None = None


def prepare(
    mesh: Mesh,
    target_faces: int,
    *,
    fit_faces: int = MAX_FIT_FACES,
    on_step: Callable[[str, float], None] | None = None,
) -> PrepareResult:
    """Repair ``mesh`` and decimate it to about ``target_faces`` triangles.

    Parameters
    ----------
    mesh : closed (or nearly closed) triangle mesh, mm.
    target_faces : requested triangle count; meshes already at or below it are
        only repaired.
    fit_faces : size of ``fit_surface`` (meshes above it are decimated through it).
    on_step : optional ``(sub_step, fraction_of_stage)`` callback.

    Raises
    ------
    ReconstructionFailed
        If even the repaired, undecimated mesh is not closed and oriented.
    """
    t0 = time.perf_counter()
    warnings: list[str] = []
    _step(on_step, "repair", 0.0)
    repaired = orient_outward(repair(mesh))
    stats = edge_stats(repaired.faces)
    if not stats.is_closed_oriented:
        raise ReconstructionFailed(
            "The mesh could not be repaired into a closed surface "
            f"({stats.n_boundary} open, {stats.n_nonmanifold} non-manifold, "
            f"{stats.n_misoriented} misoriented edges)."
        )
    t_repair = time.perf_counter() - t0
    input_stats = edge_stats(mesh.faces)
    reference = mesh if input_stats.is_closed else repaired
    if not input_stats.is_closed:
        warnings.append(
            f"the input was not closed ({input_stats.n_boundary} open, "
            f"{input_stats.n_nonmanifold} non-manifold edges); repair closed it and the "
            "result is compared against the repaired mesh")
    chosen = repaired
    attempts: list[dict[str, Any]] = []
    fit_surface = None
    if repaired.n_faces > fit_faces:
        _step(on_step, "decimate", 0.1)
        fit_surface = orient_outward(decimate(repaired, fit_faces))
    if repaired.n_faces > target_faces:
        decimated = None
        if fit_surface is not None and fit_surface.n_faces > target_faces:
            # a quadric collapse to the target from the fit copy costs ~0.6 s where one
            # from a 172k-face input costs 2.7 s (the copy is made anyway)
            decimated, attempts = _decimate_checked(fit_surface, target_faces, on_step)
        if decimated is None:
            decimated, more = _decimate_checked(repaired, target_faces, on_step)
            attempts += more
        if decimated is None and repaired.n_faces > MAX_UNDECIMATED_FACES:
            raise ReconstructionFailed(
                f"Decimating the mesh to about {target_faces} faces did not give a closed, "
                f"self-intersection-free surface ({attempts[-1]['problem']}), and the "
                f"undecimated mesh has too many faces ({repaired.n_faces}) for a faceted solid.")
        if decimated is None:
            warnings.append("decimation did not give a clean closed mesh; kept the repaired mesh")
        else:
            chosen = decimated
    volume_in = _abs_body_volume(reference)
    volume_out = _abs_body_volume(chosen)
    change = (volume_out - volume_in) / volume_in if volume_in else 0.0
    if abs(change) > PREPARE_VOLUME_WARN_FRACTION:
        warnings.append(f"repair/decimation changed the volume by {100 * change:+.2f} %")
    _step(on_step, "check", 0.95)
    report = {
        "n_faces_in": mesh.n_faces,
        "n_faces_repaired": repaired.n_faces,
        "n_faces_fit_surface": fit_surface.n_faces if fit_surface is not None else None,
        "n_faces": chosen.n_faces,
        "target_faces": target_faces,
        "decimation_attempts": attempts,
        "volume_change_pct": 100.0 * change,
        "input_closed": input_stats.is_closed,
        "surface_deviation_mm": surface_deviation(reference, chosen),
        "repair_seconds": t_repair,
        "warnings": warnings,
    }
    return PrepareResult(mesh=chosen, bodies=tuple(split_bodies(chosen)), reference=reference,
                         report=report, fit_surface=fit_surface)


def _decimate_checked(
    repaired: Mesh, target_faces: int, on_step: Callable[[str, float], None] | None
) -> tuple[Mesh | None, list[dict[str, Any]]]:
    """Decimate with growing targets until the result passes :func:`check_closed_mesh`
    (None if none does; the attempts for the report)."""
    attempts: list[dict[str, Any]] = []
    for k, mult in enumerate(_TARGET_MULTIPLIERS):
        _step(on_step, "decimate", 0.2 + 0.7 * k / len(_TARGET_MULTIPLIERS))
        target = min(int(target_faces * mult), repaired.n_faces)
        candidate = orient_outward(decimate(repaired, target))
        problem = check_closed_mesh(candidate)
        attempts.append({"target_faces": target, "n_faces": candidate.n_faces,
                         "problem": problem})
        if problem is None:
            return candidate, attempts
        if target >= repaired.n_faces:
            break
    return None, attempts


def repair(mesh: Mesh) -> Mesh:
    """pymeshlab clean-up: duplicates, null faces, non-manifold parts, small holes, winding."""
    ms = _meshset(mesh)
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_repair_non_manifold_edges(method="Remove Faces")
    ms.meshing_repair_non_manifold_vertices()
    ms.meshing_close_holes(maxholesize=MAX_HOLE_EDGES, selfintersection=False)
    ms.meshing_re_orient_faces_coherently()
    ms.meshing_remove_unreferenced_vertices()
    return _from_meshset(ms)


def decimate(mesh: Mesh, target_faces: int) -> Mesh:
    """Quadric edge collapse to ``target_faces``, topology and normals preserved."""
    ms = _meshset(mesh)
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target_faces),
        qualitythr=0.3,
        preserveboundary=True,
        preservenormal=True,
        preservetopology=True,
        optimalplacement=True,
        planarquadric=True,
        autoclean=True,
    )
    ms.meshing_remove_unreferenced_vertices()
    return _from_meshset(ms)


def check_closed_mesh(mesh: Mesh) -> str | None:
    """None if the mesh is closed, consistently wound and free of self-intersections."""
    stats = edge_stats(mesh.faces)
    if not stats.is_closed_oriented:
        return (f"{stats.n_boundary} open / {stats.n_nonmanifold} non-manifold / "
                f"{stats.n_misoriented} misoriented edges")
    n_self = self_intersecting_faces(mesh)
    if n_self:
        return f"{n_self} self-intersecting faces"
    return None


def self_intersecting_faces(mesh: Mesh) -> int:
    """How many faces of ``mesh`` intersect another (pymeshlab; faces sharing a vertex
    or an edge do not count)."""
    ms = _meshset(mesh)
    ms.compute_selection_by_self_intersections_per_face()
    return int(ms.current_mesh().selected_face_number())


def orient_outward(mesh: Mesh) -> Mesh:
    """Flip shells so that outer shells have positive and cavities negative volume.

    The roles come from nesting (see :func:`pipeline.topology.split_bodies`), so
    this works whatever the input winding was, as long as each shell is
    consistently wound.
    """
    faces = mesh.faces.copy()
    tris = mesh.triangles
    for body in split_bodies(mesh):
        for shell, sign in [(body.outer, 1.0), *[(c, -1.0) for c in body.cavities]]:
            if sign * signed_volume(tris[shell]) < 0:
                faces[shell] = faces[shell][:, ::-1]
    return Mesh(mesh.vertices, faces)


def surface_deviation(reference: Mesh, candidate: Mesh) -> dict[str, float]:
    """Hausdorff-style one-sided deviation of ``reference`` vertices from ``candidate`` (mm)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.array(reference.vertices), np.array(reference.faces)))
    ms.add_mesh(pymeshlab.Mesh(np.array(candidate.vertices), np.array(candidate.faces)))
    res = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True)
    return {"mean_mm": float(res["mean"]), "max_mm": float(res["max"]),
            "rms_mm": float(res["RMS"])}


def _abs_body_volume(mesh: Mesh) -> float:
    return float(sum(b.volume_mm3 for b in split_bodies(mesh)))


def _meshset(mesh: Mesh):  # noqa: ANN202 - pymeshlab imported lazily
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.array(mesh.vertices), np.array(mesh.faces, dtype=np.int32)))
    return ms


def _from_meshset(ms) -> Mesh:  # noqa: ANN001
    m = ms.current_mesh()
    vertices = np.asarray(m.vertex_matrix(), dtype=np.float64)
    faces = np.asarray(m.face_matrix(), dtype=np.int64)
    return compact(vertices, faces)


def _step(on_step: Callable[[str, float], None] | None, name: str, fraction: float) -> None:
    if on_step is not None:
        on_step(name, fraction)
