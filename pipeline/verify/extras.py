"""Verify-stage extras of issue 6: mesh quality, the GLB check, thickness, the stiffness check.

:func:`verify_extras` reports on what the export stage wrote (its FEA mesh and
group counts, preview.glb) and on the tet sizing. :func:`stiffness_check` runs the
same load case on the design proposal (the ingested mesh, filled with tets by gmsh)
and on the reconstruction's FEA mesh (DESIGN §3.8; the seed paper's strain energy
and strain energy × volume).

The proposal's analysis (:class:`ProposalFE`) depends only on the input, the tet size,
the element order and the load case (:class:`ProposalKey`): the first job stores it with
its analysis, and a variant whose key is the same reuses it instead of meshing and
solving the proposal again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshlab import run_filter
from pipeline.errors import ExportFailed
from pipeline.export.fea.mesh import FeaMesh
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.export.fea.tets import tet_boundary_faces
from pipeline.export.stage import ExportResult
from pipeline.ingest.loadcase import LoadCase
from pipeline.kernels.blas import blas_threads
from pipeline.progress import ProgressFn, guard, reraise_if_host
from pipeline.tolerances import (
    FEA_MIN_SICN,
    STIFFNESS_ORDER,
    STIFFNESS_PROPOSAL_FACES_PER_AREA,
    STIFFNESS_PROPOSAL_MAX_FACES,
    STIFFNESS_SURFACE_SPLIT,
)
from pipeline.verify.preview_check import glb_report
from pipeline.verify.stiffness import (
    StaticResult,
    StiffnessUnavailable,
    compare,
    static_analysis,
)

__all__ = ["stiffness_check", "StiffnessCheck", "proposal_analysis", "proposal_key",
           "ProposalKey", "ProposalFE", "load_case_sha256", "energy_skin", "verify_extras",
           "VerifyExtras"]


@dataclass(frozen=True)
class ProposalKey:
    """What the proposal's FE result depends on besides the input mesh.

    element_size_mm : tet size the proposal was meshed at (mm); order : the Lagrange
    order of the analysis (1 or 2); load_case_sha256 : :func:`load_case_sha256` of the
    load case it was solved for.
    """

    element_size_mm: float
    order: int
    load_case_sha256: str

    def as_dict(self) -> dict[str, Any]:
        """The JSON form (report.json's ``stiffness.proposal.key``, the stored analysis)."""
        return dataclasses.asdict(self)


def load_case_sha256(load_case: LoadCase) -> str:
    """SHA-256 (hex) of every field of ``load_case`` (regions, forces, material) as
    canonical JSON: equal for equal cases, different when any region or force differs."""
    text = json.dumps(dataclasses.asdict(load_case), sort_keys=True, allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def proposal_key(load_case: LoadCase, *, element_size_mm: float,
                 order: int = STIFFNESS_ORDER) -> ProposalKey:
    """The :class:`ProposalKey` of a proposal analysis with these settings."""
    return ProposalKey(float(element_size_mm), int(order), load_case_sha256(load_case))


@dataclass(frozen=True)
class ProposalFE:
    """The design proposal's FE analysis: its key, the result, and the facts of its mesh
    (``surface_faces``: triangles of the surface gmsh filled; ``min_sicn`` of the tets)."""

    key: ProposalKey
    result: StaticResult
    surface_faces: int
    min_sicn: float | None = None


@dataclass(frozen=True)
class StiffnessCheck:
    """report.json["stiffness"], the reconstruction's FE result (for the picture) and the
    proposal's analysis (None when the check failed)."""

    report: dict[str, Any]
    reconstruction: StaticResult | None = None
    proposal: ProposalFE | None = None


def proposal_analysis(input_mesh: Mesh, load_case: LoadCase, *, element_size_mm: float,
                      order: int = STIFFNESS_ORDER, on_step: ProgressFn | None = None
                      ) -> ProposalFE:
    """Tet mesh of the proposal ``input_mesh`` at ``element_size_mm`` and its static
    analysis under ``load_case`` (with its discretisation error estimate).

    Raises
    ------
    StiffnessUnavailable / ExportFailed
        The solve or the tet mesh failed.
    """
    progress = guard(on_step)
    progress("proposal tet mesh", 0.0)
    surface = proposal_surface(input_mesh, element_size_mm)
    mesh = surface_tet_mesh(surface, element_size_mm=element_size_mm,
                            on_step=lambda _, f: progress("proposal tet mesh", 0.6 * f))
    progress("proposal FE solve", 0.6)
    with blas_threads(1):
        result = static_analysis(mesh.nodes, mesh.tets, load_case, order=order)
    return ProposalFE(proposal_key(load_case, element_size_mm=element_size_mm, order=order),
                      result, surface.n_faces, mesh.stats.get("min_sicn"))


def mesh_quality_warning(min_sicn: float | None, n_below: int | None, what: str,
                         optimise: dict[str, Any] | None = None) -> str | None:
    """The warning for an FE mesh whose worst tet has SICN below FEA_MIN_SICN;
    ``optimise``: the mesh's ``stats["optimise"]`` (what gmsh's optimisers did)."""
    if min_sicn is None or min_sicn >= FEA_MIN_SICN:
        return None
    count = "" if n_below is None else f" ({n_below} tets below {FEA_MIN_SICN})"
    passes = "" if not optimise else (
        f" ({len(optimise['passes'])} Netgen passes, {optimise['seconds']:.0f} s of a "
        f"{optimise['budget_s']:.0f} s budget)")
    return (f"{what}: min SICN {min_sicn:.3f}{count} after gmsh's optimisers{passes}. SICN, the "
            "signed inverse condition number of a tet, is 1 for a regular tetrahedron, near 0 "
            "for a flat sliver and negative for an inverted one; below "
            f"{FEA_MIN_SICN} stresses and strains next to such tets are unreliable and a "
            "solver may refuse the mesh")


def stiffness_check(input_mesh: Mesh, fea: FeaMesh, load_case: LoadCase, *,
                    element_size_mm: float, order: int = STIFFNESS_ORDER,
                    proposal_load_case: LoadCase | None = None,
                    proposal_element_size_mm: float | None = None,
                    stored: ProposalFE | None = None,
                    on_step: ProgressFn | None = None) -> StiffnessCheck:
    """Stiffness of the proposal ``input_mesh`` and of the reconstruction's ``fea`` mesh.

    The proposal is analysed under ``proposal_load_case`` (default ``load_case``) at
    ``proposal_element_size_mm`` (default ``element_size_mm``), or taken from ``stored``
    when its key is that one (``report["proposal"]["reused"]``; ``["key"]`` either way).
    Never raises for a geometry reason: a failed analysis is reported as
    ``{"status": "failed", "reason": ...}`` with a warning.
    """
    progress = guard(on_step)
    size = element_size_mm if proposal_element_size_mm is None else proposal_element_size_mm
    key = proposal_key(proposal_load_case or load_case, element_size_mm=size, order=order)
    reused = stored is not None and stored.key == key
    try:
        if stored is not None and reused:
            proposal = stored
        else:
            proposal = proposal_analysis(input_mesh, proposal_load_case or load_case,
                                         element_size_mm=key.element_size_mm, order=order,
                                         on_step=lambda s, f: progress(s, 0.6 * f))
        progress("reconstruction FE solve", 0.6)
        with blas_threads(1):
            recon = static_analysis(fea.nodes, fea.tets, load_case, order=order)
    except (StiffnessUnavailable, ExportFailed) as exc:
        return StiffnessCheck(_failed(exc.message))
    except Exception as exc:  # solver/mesher surprises must not fail a finished job
        reraise_if_host(exc)
        return StiffnessCheck(_failed(f"{type(exc).__name__}: {str(exc)[:300]}"))
    result = compare(proposal.result, recon, load_case)
    result["status"] = "ok"
    result["like_with_like"] = {
        "element_size_mm": {"proposal": key.element_size_mm, "reconstruction": element_size_mm},
        "same_element_size": bool(abs(key.element_size_mm - element_size_mm)
                                  <= 0.01 * element_size_mm),
        "order": order, "elements": "straight-sided quadratic tetrahedra (10 nodes)"
        if order == 2 else "linear tetrahedra"}
    side = result["proposal"]
    side["mesh"]["surface_faces"] = proposal.surface_faces
    side["mesh"]["min_sicn"] = proposal.min_sicn
    side["reused"] = reused
    side["key"] = key.as_dict()
    if stored is not None and not reused:
        side["stored_key"] = stored.key.as_dict()
    result["warnings"] = [f"stiffness ({name}): {w}" for name, r in
                          (("proposal", proposal.result), ("reconstruction", recon))
                          for w in r.report["warnings"]]
    if not result["like_with_like"]["same_element_size"]:
        result["warnings"].append(
            f"stiffness: the proposal was analysed at {key.element_size_mm:.3g} mm tets and "
            f"the reconstruction at {element_size_mm:.3g} mm")
    sicn = mesh_quality_warning(proposal.min_sicn, None, "stiffness proposal tet mesh")
    if sicn is not None:
        result["warnings"].append(sicn)
    return StiffnessCheck(result, recon, proposal)


def proposal_surface(mesh: Mesh, element_size_mm: float) -> Mesh:
    """The proposal's surface at about the FE size, so that its tets are as fine as the
    reconstruction's: quadric-decimated towards the triangles a surface of that edge length
    needs (STIFFNESS_PROPOSAL_FACES_PER_AREA; never more than the input has, at most
    STIFFNESS_PROPOSAL_MAX_FACES), then its edges longer than STIFFNESS_SURFACE_SPLIT ×
    the size split at their midpoints (exact for the facets). The decimation merges
    coplanar facets first, which leaves a voxel staircase as it was (the bolt plate's
    90,048 triangles to 9,848: area and volume within 1e-6); a smooth surface moves by
    about what a mesh of that size would."""
    import math

    import pymeshlab

    from pipeline.core.meshops import decimate, from_meshset, to_meshset

    target = int(min(STIFFNESS_PROPOSAL_MAX_FACES,
                     STIFFNESS_PROPOSAL_FACES_PER_AREA * mesh.area_mm2 / element_size_mm**2))
    if mesh.n_faces > max(target, 100):
        mesh = decimate(mesh, max(target, 100))
    longest = float(mesh.edge_lengths.max())
    split_mm = STIFFNESS_SURFACE_SPLIT * element_size_mm
    if longest <= split_mm:
        return mesh
    ms = to_meshset(mesh)
    run_filter(
        ms, "meshing_surface_subdivision_midpoint",
        iterations=min(10, math.ceil(math.log2(longest / split_mm)) + 1),
        threshold=pymeshlab.PureValue(split_mm))
    return from_meshset(ms)


def _failed(reason: str) -> dict[str, Any]:
    return {"status": "failed", "reason": reason,
            "warnings": [f"stiffness check not available: {reason}"]}


def _tets_below(histogram: dict[str, list] | None, threshold: float) -> int | None:
    """Tets in the SICN histogram's bins that end at or below ``threshold`` (None without)."""
    if not histogram:
        return None
    edges, counts = histogram["edges"], histogram["counts"]
    return int(sum(c for c, hi in zip(counts, edges[1:], strict=True) if hi <= threshold + 1e-9))


def energy_skin(result: StaticResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(nodes, skin triangles, density of the tet under each triangle) for the picture."""
    faces, owners = tet_boundary_faces(result.tets)
    return result.nodes, faces, result.energy_density_mpa[owners]


@dataclass(frozen=True)
class VerifyExtras:
    """What issue 6 adds to the verify stage: report sections and warnings; the FE
    results of the reconstruction and of the proposal (None without a load case)."""

    report: dict[str, Any]
    warnings: list[str]
    reconstruction_fe: StaticResult | None = None
    proposal_fe: ProposalFE | None = None

    @property
    def energy_skin(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Skin picture data of the reconstruction's FE result (None without a load case)."""
        return None if self.reconstruction_fe is None else energy_skin(self.reconstruction_fe)


def verify_extras(input_mesh: Mesh, exported: ExportResult, load_case: LoadCase | None,
                  sizing: dict[str, Any], *, proposal_load_case: LoadCase | None = None,
                  proposal_element_size_mm: float | None = None,
                  stored_proposal: ProposalFE | None = None,
                  on_step: ProgressFn | None = None) -> VerifyExtras:
    """Mesh quality, GLB check and (with a load case) stiffness of an export.

    ``sizing`` is :func:`pipeline.export.fea.sizing.fea_sizing`'s result; the proposal
    options go to :func:`stiffness_check` (``stored_proposal``: its ``stored``).
    """
    progress = guard(on_step)
    fea = exported.fea
    stats = fea.stats
    quality = {k: stats.get(k) for k in ("source", "order", "order_requested", "n_tets",
                                         "n_nodes", "min_sicn", "mean_sicn", "n_inverted",
                                         "sicn_histogram", "element_size_mm",
                                         "min_sicn_before_optimise", "optimise")}
    quality["source"] = quality["source"] or "step"
    quality["groups"] = exported.fea_groups
    glb_info = glb_report(exported.artifacts["preview.glb"])
    warnings = list(sizing["sizing"].get("warnings", []))
    n_below = _tets_below(stats.get("sicn_histogram"), FEA_MIN_SICN)
    quality["n_below_min_sicn"] = n_below
    sicn_warning = mesh_quality_warning(stats.get("min_sicn"), n_below, "FEA mesh",
                                        stats.get("optimise"))
    quality["warning"] = sicn_warning
    if sicn_warning is not None:
        warnings.append(sicn_warning)
    if not glb_info["valid"] or not glb_info["within_budget"]:
        warnings.append(f"preview.glb: {glb_info['bytes']} bytes, valid={glb_info['valid']} "
                        f"{'; '.join(glb_info['errors'])}")
    report: dict[str, Any] = {"mesh_quality": quality, "thickness": sizing["thickness"],
                              "fea_sizing": sizing["sizing"], "preview": glb_info}
    if load_case is None:
        return VerifyExtras(report, warnings)
    progress("stiffness", 0.1)
    check = stiffness_check(input_mesh, fea, load_case,
                            element_size_mm=sizing["sizing"]["element_size_mm"],
                            proposal_load_case=proposal_load_case,
                            proposal_element_size_mm=proposal_element_size_mm,
                            stored=stored_proposal,
                            on_step=lambda s, f: progress(s, 0.1 + 0.85 * f))
    report["stiffness"] = check.report
    warnings += check.report.get("warnings", [])
    return VerifyExtras(report, warnings, check.reconstruction, check.proposal)
