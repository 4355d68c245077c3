"""Verify-stage helpers of issue 6: FEA files with groups, the stiffness check, report.html.

:func:`fea_artifacts` rewrites the FEA mesh as ``mesh.msh``/``.inp``/``.bdf``/``.vtu``
with the skin and, with a load case, one face group per support and load region
(``support_1`` …, ``load_1`` … or ``<set>_load_1`` for several load sets).
:func:`stiffness_check` runs the same load case on the design proposal (the
ingested mesh, filled with tets by gmsh) and on the reconstruction's FEA mesh
(DESIGN §3.8; the seed paper's strain energy and strain energy × volume).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ExportFailed
from .fea import FeaMesh, named_groups
from .fea_formats import face_groups_in_regions, fea_files, skin_triangles
from .fea_surface import surface_tet_mesh
from .glb_check import glb_report
from .loadcase import LoadCase, Region
from .mesh import Mesh
from .progress import ProgressFn, guard, reraise_if_host
from .stiffness import StaticResult, StiffnessUnavailable, compare, static_analysis
from .thickness import fea_element_size, ray_thickness_mm, thickness_summary
from .tolerances import STIFFNESS_PROPOSAL_MAX_FACES

__all__ = ["fea_artifacts", "load_case_regions", "stiffness_check", "energy_skin",
           "fea_sizing", "verify_extras", "VerifyExtras"]


def load_case_regions(load_case: LoadCase | None) -> dict[str, Region]:
    """Named regions of a load case, for face groups."""
    if load_case is None:
        return {}
    out = {f"support_{k + 1}": s.region for k, s in enumerate(load_case.supports)}
    several = len(load_case.load_sets) > 1
    for j, ls in enumerate(load_case.load_sets):
        prefix = f"{_slug(ls.name, j)}_" if several else ""
        for k, load in enumerate(ls.loads):
            out[f"{prefix}load_{k + 1}"] = load.region
    return out


def fea_artifacts(fea: FeaMesh, load_case: LoadCase | None) -> tuple[dict[str, bytes],
                                                                       dict[str, Any]]:
    """mesh.msh / mesh.inp / mesh.bdf / mesh.vtu and the group counts."""
    skin = skin_triangles(fea.tets, fea.nodes)
    groups = {**named_groups(fea, skin),
              **face_groups_in_regions(fea.nodes, skin, load_case_regions(load_case))}
    files, counts = fea_files(fea.nodes, fea.tets, groups)
    return files, counts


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

    from .ingest import compact
    from .prepare import decimate

    if mesh.n_faces > STIFFNESS_PROPOSAL_MAX_FACES:
        mesh = decimate(mesh, STIFFNESS_PROPOSAL_MAX_FACES)
    tris = mesh.triangles
    longest = float(np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max())
    if longest <= 2.0 * element_size_mm:
        return mesh
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.array(mesh.vertices), np.array(mesh.faces, dtype=np.int32)))
    ms.meshing_surface_subdivision_midpoint(
        iterations=min(10, math.ceil(math.log2(longest / element_size_mm)) + 1),
        threshold=pymeshlab.PureValue(element_size_mm))
    m = ms.current_mesh()
    return compact(np.asarray(m.vertex_matrix(), dtype=np.float64),
                   np.asarray(m.face_matrix(), dtype=np.int64))


def _failed(reason: str) -> dict[str, Any]:
    return {"status": "failed", "reason": reason,
            "warnings": [f"stiffness check not available: {reason}"]}


def energy_skin(result: StaticResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(nodes, skin triangles, density of the tet under each triangle) for the picture."""
    from .stiffness import _TET_FACES

    faces = result.tets[:, _TET_FACES].reshape(-1, 3)
    _, inverse, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True,
                                   return_counts=True)
    rows = np.flatnonzero(counts[inverse.ravel()] == 1)
    return result.nodes, faces[rows], result.energy_density_mpa[rows // 4]


def _slug(name: str, index: int) -> str:
    slug = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")[:24]
    return slug or f"LC{index + 1}"


@dataclass(frozen=True)
class VerifyExtras:
    """What issue 6 adds to the verify stage: FEA files, report sections, warnings."""

    artifacts: dict[str, bytes]
    report: dict[str, Any]
    warnings: list[str]
    reconstruction_fe: StaticResult | None = None

    @property
    def energy_skin(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Skin picture data of the reconstruction's FE result (None without a load case)."""
        return None if self.reconstruction_fe is None else energy_skin(self.reconstruction_fe)


def fea_sizing(prepared: Mesh, user_size_mm: float | None, *,
               medial_radii: np.ndarray | None = None) -> dict[str, Any]:
    """Thickness statistics and the tet size they imply.

    The tet size comes from the inward-ray thickness of the prepared surface: the
    medial balls' 2 r has a long tail of tiny radii at convex edges and corners (a
    20 x 10 x 5 mm box gave p05 = 0.22 mm), which would size every part by its
    corners. The reported thickness histogram is the medial one when it exists.
    """
    rays = ray_thickness_mm(prepared)
    if medial_radii is not None and len(medial_radii):
        thickness = thickness_summary(2.0 * np.asarray(medial_radii, np.float64),
                                      source="medial_2r")
    else:
        thickness = thickness_summary(rays, source="inward_ray")
    sizing = fea_element_size(prepared, rays, user_size_mm)
    sizing["thickness_p05_inward_ray_mm"] = thickness_summary(rays, source="inward_ray").get(
        "p05_mm")
    return {"thickness": thickness, "sizing": sizing}


def verify_extras(input_mesh: Mesh, fea: FeaMesh, glb: bytes, load_case: LoadCase | None,
                  sizing: dict[str, Any], *, on_step: ProgressFn | None = None) -> VerifyExtras:
    """FEA files with groups, mesh quality, GLB check and (with a load case) stiffness."""
    progress = guard(on_step)
    progress("FEA files", 0.0)
    files, groups = fea_artifacts(fea, load_case)
    stats = fea.stats
    quality = {k: stats.get(k) for k in ("source", "order", "order_requested", "n_tets",
                                         "n_nodes", "min_sicn", "mean_sicn", "n_inverted",
                                         "sicn_histogram", "element_size_mm")}
    quality["source"] = quality["source"] or "step"
    quality["groups"] = groups
    glb_info = glb_report(glb)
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
    return VerifyExtras(files, report, warnings, recon_fe)
