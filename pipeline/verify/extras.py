"""Verify-stage extras of issue 6: mesh quality, the GLB check, thickness, the stiffness check.

:func:`verify_extras` reports on what the export stage wrote (its FEA mesh and
group counts, preview.glb) and on the tet sizing. :func:`stiffness_check` runs the
same load case on the design proposal (the ingested mesh, filled with tets by gmsh)
and on the reconstruction's FEA mesh (DESIGN §3.8; the seed paper's strain energy
and strain energy × volume).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.errors import ExportFailed
from pipeline.export.fea.mesh import FeaMesh
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.export.fea.tets import tet_boundary_faces
from pipeline.export.stage import ExportResult
from pipeline.ingest.loadcase import LoadCase
from pipeline.progress import ProgressFn, guard, reraise_if_host
from pipeline.tolerances import STIFFNESS_PROPOSAL_MAX_FACES
from pipeline.verify.preview_check import glb_report
from pipeline.verify.stiffness import StaticResult, StiffnessUnavailable, compare, static_analysis

__all__ = ["stiffness_check", "energy_skin", "verify_extras", "VerifyExtras"]


def stiffness_check(input_mesh: Mesh, fea: FeaMesh, load_case: LoadCase, *,
                    element_size_mm: float, on_step: ProgressFn | None = None,
                    ) -> tuple[dict[str, Any], StaticResult | None]:
    """report.json["stiffness"] and the reconstruction's result (for the picture).

    Never raises for a geometry reason: a failed analysis is reported as
    ``{"status": "failed", "reason": ...}`` with a warning.
    """
    progress = guard(on_step)
    try:
        progress("proposal tet mesh", 0.0)
        surface = _proposal_surface(input_mesh, element_size_mm)
        proposal_mesh = surface_tet_mesh(surface, element_size_mm=element_size_mm,
                                         on_step=lambda _, f: progress("proposal tet mesh",
                                                                       0.2 * f))
        progress("proposal FE solve", 0.2)
        proposal = static_analysis(proposal_mesh.nodes, proposal_mesh.tets, load_case)
        progress("reconstruction FE solve", 0.6)
        recon = static_analysis(fea.nodes, fea.tets, load_case)
    except (StiffnessUnavailable, ExportFailed) as exc:
        return _failed(exc.message), None
    except Exception as exc:  # solver/mesher surprises must not fail a finished job
        reraise_if_host(exc)
        return _failed(f"{type(exc).__name__}: {str(exc)[:300]}"), None
    result = compare(proposal, recon, load_case)
    result["status"] = "ok"
    result["proposal"]["mesh"]["surface_faces"] = surface.n_faces
    result["proposal"]["mesh"]["min_sicn"] = proposal_mesh.stats.get("min_sicn")
    result["warnings"] = [f"stiffness ({side}): {w}" for side, r in
                          (("proposal", proposal), ("reconstruction", recon))
                          for w in r.report["warnings"]]
    return result, recon


def _proposal_surface(mesh: Mesh, element_size_mm: float) -> Mesh:
    """The proposal's surface at about the FE size: decimated if huge, and its long
    edges split at their midpoints (exact for the facets, so the shape is unchanged)
    so that the tets at the surface are as fine as the reconstruction's."""
    import math

    import pymeshlab

    from pipeline.core.meshops import decimate, from_meshset, to_meshset

    if mesh.n_faces > STIFFNESS_PROPOSAL_MAX_FACES:
        mesh = decimate(mesh, STIFFNESS_PROPOSAL_MAX_FACES)
    longest = float(mesh.edge_lengths.max())
    if longest <= 2.0 * element_size_mm:
        return mesh
    ms = to_meshset(mesh)
    ms.meshing_surface_subdivision_midpoint(
        iterations=min(10, math.ceil(math.log2(longest / element_size_mm)) + 1),
        threshold=pymeshlab.PureValue(element_size_mm))
    return from_meshset(ms)


def _failed(reason: str) -> dict[str, Any]:
    return {"status": "failed", "reason": reason,
            "warnings": [f"stiffness check not available: {reason}"]}


def energy_skin(result: StaticResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(nodes, skin triangles, density of the tet under each triangle) for the picture."""
    faces, owners = tet_boundary_faces(result.tets)
    return result.nodes, faces, result.energy_density_mpa[owners]


@dataclass(frozen=True)
class VerifyExtras:
    """What issue 6 adds to the verify stage: report sections and warnings."""

    report: dict[str, Any]
    warnings: list[str]
    reconstruction_fe: StaticResult | None = None

    @property
    def energy_skin(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Skin picture data of the reconstruction's FE result (None without a load case)."""
        return None if self.reconstruction_fe is None else energy_skin(self.reconstruction_fe)


def verify_extras(input_mesh: Mesh, exported: ExportResult, load_case: LoadCase | None,
                  sizing: dict[str, Any], *, on_step: ProgressFn | None = None) -> VerifyExtras:
    """Mesh quality, GLB check and (with a load case) stiffness of an export.

    ``sizing`` is :func:`pipeline.export.fea.sizing.fea_sizing`'s result.
    """
    progress = guard(on_step)
    fea = exported.fea
    stats = fea.stats
    quality = {k: stats.get(k) for k in ("source", "order", "order_requested", "n_tets",
                                         "n_nodes", "min_sicn", "mean_sicn", "n_inverted",
                                         "sicn_histogram", "element_size_mm")}
    quality["source"] = quality["source"] or "step"
    quality["groups"] = exported.fea_groups
    glb_info = glb_report(exported.artifacts["preview.glb"])
    warnings = list(sizing["sizing"].get("warnings", []))
    if not glb_info["valid"] or not glb_info["within_budget"]:
        warnings.append(f"preview.glb: {glb_info['bytes']} bytes, valid={glb_info['valid']} "
                        f"{'; '.join(glb_info['errors'])}")
    report: dict[str, Any] = {"mesh_quality": quality, "thickness": sizing["thickness"],
                              "fea_sizing": sizing["sizing"], "preview": glb_info}
    recon_fe = None
    if load_case is not None:
        progress("stiffness", 0.1)
        report["stiffness"], recon_fe = stiffness_check(
            input_mesh, fea, load_case, element_size_mm=sizing["sizing"]["element_size_mm"],
            on_step=lambda s, f: progress(s, 0.1 + 0.85 * f))
        warnings += report["stiffness"].get("warnings", [])
    return VerifyExtras(report, warnings, recon_fe)
