"""Stiffness check: linear-elastic static FE analysis of a tet mesh under a load case.

Units: mm, N, MPa, so energies come out in N·mm and are reported in J (1 N·mm =
1e-3 J). Supports fix all three displacement components of the *surface* nodes
inside each support region; each load's total force is spread over the surface
nodes inside its region in proportion to their lumped surface area (a third of
every adjacent boundary triangle that faces the region's direction, when it has
one), so meshes of different density get the same traction. Bodies that touch
no support cannot be in equilibrium: they are left out and reported.

Strain energy U = ½ fᵀu (= ½ uᵀKu, the compliance / 2 of the TO literature).
The seed paper compares U and U × volume of the design proposal and of the
reconstruction under the same loads; :func:`compare` forms those ratios.

Assembly: scikit-fem (P1 or P2 tetrahedra, ``linear_elasticity``); solve:
SuperLU for small systems, else conjugate gradients preconditioned with pyamg's
smoothed aggregation built on the six rigid-body modes (SuperLU when pyamg is
not installed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.unique import unique_ints
from pipeline.errors import PipelineError
from pipeline.export.fea.tets import tet_boundary_faces
from pipeline.ingest.loadcase import LoadCase, Region
from pipeline.tolerances import STIFFNESS_DIRECT_MAX_DOFS, STIFFNESS_SOLVER_RTOL

__all__ = ["StaticResult", "StiffnessUnavailable", "static_analysis", "compare", "N_MM_TO_J"]

N_MM_TO_J = 1e-3


class StiffnessUnavailable(PipelineError):
    """The analysis cannot be run (no supported body, singular system, solver failure)."""

    default_code = "stiffness_unavailable"


@dataclass(frozen=True)
class StaticResult:
    """Per load set strain energy (J), the analysed volume (mm³) and per-tet energy density.

    energy_density_mpa : (k,) strain-energy density (N·mm/mm³ = MPa) per analysed
        tet, summed over the load sets. nodes / tets : the analysed mesh (corner nodes).
    """

    strain_energy_J: tuple[float, ...]  # noqa: N815
    volume_mm3: float
    nodes: np.ndarray
    tets: np.ndarray
    energy_density_mpa: np.ndarray
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def total_strain_energy_J(self) -> float:  # noqa: N802
        return float(sum(self.strain_energy_J))


def static_analysis(nodes: np.ndarray, tets: np.ndarray, load_case: LoadCase, *,
                    order: int = 1) -> StaticResult:
    """Solve K u = f for each load set of ``load_case`` on a tetrahedral mesh.

    Parameters
    ----------
    nodes : (n, 3) float, mm. tets : (k, 4) or (k, 10) int (only corners are used).
    order : 1 (P1) or 2 (P2) Lagrange elements on the corner mesh.

    Raises
    ------
    StiffnessUnavailable
        No body touches a support, or the solve failed.
    """
    t0 = time.perf_counter()
    nodes, tets = _corner_mesh(np.asarray(nodes, np.float64), np.asarray(tets, np.int64))
    tris, _ = tet_boundary_faces(tets)
    warnings: list[str] = []
    fixed = _support_nodes(nodes, tris, load_case)
    keep, dropped = _supported_components(nodes, tets, fixed)
    if not keep.any():
        raise StiffnessUnavailable("No part of the mesh touches a support region.")
    if dropped:
        warnings.append(f"{dropped} body(ies) touch no support and were left out of the "
                        "stiffness analysis")
    nodes, tets, fixed = _subset(nodes, tets[keep], fixed)
    tris, _ = tet_boundary_faces(tets)
    forces, load_info = _load_vectors(nodes, tris, load_case, warnings)
    u_sets, basis, solver = _solve(nodes, tets, fixed, forces, load_case, order)
    energies, density = _energies(basis, u_sets, forces, load_case, tets, nodes)
    report = {"order": order, "n_nodes": int(len(nodes)), "n_tets": int(len(tets)),
              "n_dofs": int(basis.N), "n_fixed_nodes": int(fixed.sum()),
              "loads": load_info, "solver": solver, "warnings": warnings,
              "seconds": time.perf_counter() - t0}
    return StaticResult(tuple(energies), float(_tet_volumes(nodes, tets).sum()), nodes, tets,
                        density, report)


def compare(proposal: StaticResult, reconstruction: StaticResult,
            load_case: LoadCase) -> dict[str, Any]:
    """report.json["stiffness"]: energies, volumes and reconstruction / proposal ratios."""
    def side(r: StaticResult) -> dict[str, Any]:
        return {"strain_energy_J": r.total_strain_energy_J, "volume_mm3": r.volume_mm3,
                "energy_volume_J_mm3": r.total_strain_energy_J * r.volume_mm3,
                "per_load_set_J": dict(zip(names, r.strain_energy_J, strict=True)),
                "mesh": {k: r.report[k] for k in ("order", "n_nodes", "n_tets", "n_fixed_nodes")},
                "loads": r.report["loads"], "solver": r.report["solver"],
                "seconds": r.report["seconds"]}

    names = [s.name for s in load_case.load_sets]
    u_p, u_r = proposal.total_strain_energy_J, reconstruction.total_strain_energy_J
    ratio = u_r / u_p if u_p > 0 else None
    return {
        "load_case": load_case.to_dict(),
        "proposal": side(proposal),
        "reconstruction": side(reconstruction),
        "energy_ratio": ratio,
        "volume_ratio": reconstruction.volume_mm3 / proposal.volume_mm3,
        "energy_volume_ratio": None if ratio is None
        else ratio * reconstruction.volume_mm3 / proposal.volume_mm3,
        "per_load_set_energy_ratio": {
            n: (r / p if p > 0 else None)
            for n, p, r in zip(names, proposal.strain_energy_J, reconstruction.strain_energy_J,
                               strict=True)},
        "units": "strain energy U = 1/2 f.u in J (mm, N, MPa -> N.mm = 1e-3 J); "
                 "several load sets: U summed (mean compliance)",
    }


def _corner_mesh(nodes: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner nodes only, unused nodes dropped, every tet positively oriented."""
    corners = tets[:, :4]
    used, _, inv, _ = unique_ints(corners)
    corners = inv.reshape(-1, 4)
    pts = nodes[used]
    neg = _signed_volumes(pts, corners) < 0
    corners[neg] = corners[neg][:, [0, 2, 1, 3]]
    return pts, corners


def _signed_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    a, b, c, d = (nodes[tets[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def _tet_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    return np.abs(_signed_volumes(nodes, tets))


def _tri_geometry(nodes: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cross = np.cross(nodes[tris[:, 1]] - nodes[tris[:, 0]], nodes[tris[:, 2]] - nodes[tris[:, 0]])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(2.0 * area, 1e-300)[:, None]
    return area, normal


def _region_area_weights(nodes: np.ndarray, tris: np.ndarray, region: Region) -> np.ndarray:
    """(n,) lumped surface area (mm²) of each node inside ``region``."""
    area, normal = _tri_geometry(nodes, tris)
    area = np.where(region.faces_toward(normal), area, 0.0)
    weights = np.zeros(len(nodes))
    np.add.at(weights, tris.ravel(), np.repeat(area / 3.0, 3))
    return np.where(region.contains(nodes), weights, 0.0)


def _support_nodes(nodes: np.ndarray, tris: np.ndarray, load_case: LoadCase) -> np.ndarray:
    fixed = np.zeros(len(nodes), dtype=bool)
    for s in load_case.supports:
        fixed |= _region_area_weights(nodes, tris, s.region) > 0
    return fixed


def _supported_components(nodes: np.ndarray, tets: np.ndarray,
                          fixed: np.ndarray) -> tuple[np.ndarray, int]:
    """(k,) bool tets of bodies with a fixed node, and how many bodies were dropped."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.repeat(tets[:, 0], 3)
    cols = tets[:, 1:].ravel()
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(nodes), len(nodes)))
    n_comp, label = connected_components(graph, directed=False)
    used = unique_ints(tets)[0]
    comps = unique_ints(label[used])[0]
    supported = unique_ints(label[fixed])[0]
    return np.isin(label[tets[:, 0]], supported), int(len(comps) - len(supported))


def _subset(nodes: np.ndarray, tets: np.ndarray,
            fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    used, _, inv, _ = unique_ints(tets)
    return nodes[used], inv.reshape(-1, 4), fixed[used]


def _load_vectors(nodes: np.ndarray, tris: np.ndarray, load_case: LoadCase,
                  warnings: list[str]) -> tuple[list[np.ndarray], list[dict[str, Any]]]:
    """Per load set, (n, 3) nodal forces (N); and per load what it reached."""
    out, info = [], []
    for ls in load_case.load_sets:
        f = np.zeros((len(nodes), 3))
        for k, load in enumerate(ls.loads):
            w = _region_area_weights(nodes, tris, load.region)
            entry = {"load_set": ls.name, "load": k, "n_nodes": int((w > 0).sum()),
                     "area_mm2": float(w.sum())}
            info.append(entry)
            if w.sum() <= 0:
                warnings.append(f"{ls.name} load {k}: no surface of the mesh lies in its region; "
                                "that force is missing from the analysis")
                continue
            f += np.outer(w / w.sum(), load.force_N)
        out.append(f)
    return out, info


def _solve(nodes: np.ndarray, tets: np.ndarray, fixed: np.ndarray, forces: list[np.ndarray],
           load_case: LoadCase, order: int) -> tuple[list[np.ndarray], Any, dict[str, Any]]:
    from skfem import Basis, ElementTetP1, ElementTetP2, ElementVector, MeshTet, asm
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    mesh = MeshTet(np.ascontiguousarray(nodes.T), np.ascontiguousarray(tets.T))
    element = ElementVector(ElementTetP2() if order == 2 else ElementTetP1())
    basis = Basis(mesh, element, intorder=2 if order == 2 else 1)
    mat = load_case.material
    stiffness = asm(linear_elasticity(*lame_parameters(mat.E_MPa, mat.nu)), basis)
    fixed_dofs = _fixed_dofs(basis, mesh, fixed)
    free = np.setdiff1d(np.arange(basis.N), fixed_dofs)
    a = stiffness[free][:, free].tocsr()
    rhs = [_global_load(basis, f)[free] for f in forces]
    solutions, info = _linear_solve(a, rhs, basis, free)
    u_sets = []
    for x in solutions:
        u = np.zeros(basis.N)
        u[free] = x
        u_sets.append(u)
    return u_sets, basis, info


def _fixed_dofs(basis: Any, mesh: Any, fixed: np.ndarray) -> np.ndarray:
    dofs = [basis.nodal_dofs[:, fixed].ravel()]
    if basis.edge_dofs.size:  # P2: an edge between two fixed nodes is fixed too
        edges = mesh.edges
        both = fixed[edges[0]] & fixed[edges[1]]
        dofs.append(basis.edge_dofs[:, both].ravel())
    return unique_ints(np.concatenate(dofs))[0]


def _global_load(basis: Any, f_nodes: np.ndarray) -> np.ndarray:
    f = np.zeros(basis.N)
    for c in range(3):
        f[basis.nodal_dofs[c]] = f_nodes[:, c]
    return f


def _linear_solve(a: Any, rhs: list[np.ndarray], basis: Any,
                  free: np.ndarray) -> tuple[list[np.ndarray], dict[str, Any]]:
    import scipy.sparse.linalg as spla

    t0 = time.perf_counter()
    amg: Any = _amg(a, basis, free) if a.shape[0] > STIFFNESS_DIRECT_MAX_DOFS else None
    xs, iterations = [], []
    for b in rhs if amg is not None else []:
        residuals: list[float] = []
        try:
            x = amg.solve(b, tol=STIFFNESS_SOLVER_RTOL, accel="cg", maxiter=2000,
                          residuals=residuals)
        except RuntimeError:  # the coarsest level's LU found it singular
            break
        if not np.all(np.isfinite(x)) or residuals[-1] > 1e3 * STIFFNESS_SOLVER_RTOL * max(
                residuals[0], 1e-300):
            break  # ill-conditioned (slivers, a nearly free body): try the direct solver
        xs.append(x)
        iterations.append(len(residuals) - 1)
    if amg is not None and len(xs) == len(rhs):
        return xs, {"method": "pyamg-sa-cg", "iterations": iterations,
                    "seconds": time.perf_counter() - t0}
    try:
        lu = spla.splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A")
    except RuntimeError as exc:  # "Factor is exactly singular": a mechanism
        raise StiffnessUnavailable(f"The stiffness matrix is singular ({exc}); "
                                   "a body is not held by the supports.") from None
    xs = [lu.solve(b) for b in rhs]
    if not all(np.all(np.isfinite(x)) for x in xs):
        raise StiffnessUnavailable("The direct solve gave non-finite displacements.")
    method = "superlu" if amg is None else "superlu (pyamg-sa-cg did not converge)"
    return xs, {"method": method, "seconds": time.perf_counter() - t0}


def _amg(a: Any, basis: Any, free: np.ndarray) -> Any:
    try:
        import pyamg
    except ImportError:
        return None
    comp = np.zeros(basis.N, dtype=np.int64)
    for c in range(3):
        comp[basis.nodal_dofs[c]] = c
        if basis.edge_dofs.size:
            comp[basis.edge_dofs[c]] = c
    x = basis.doflocs.T  # (N, 3) position of each dof
    modes = np.zeros((basis.N, 6))
    modes[np.arange(basis.N), comp] = 1.0
    for k, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):  # rotations about z, x, y
        modes[comp == i, 3 + k] = -x[comp == i, j]
        modes[comp == j, 3 + k] = x[comp == j, i]
    # The coarsest level is solved by sparse LU, not pyamg's default dense pseudo-inverse:
    # coarsening stalled at 2442 unknowns on the knuckle, whose SVD took 10 s of a 15 s
    # solve (the LU: well under 1 s; same energies to 1e-14).
    return pyamg.smoothed_aggregation_solver(a, B=modes[free], max_coarse=500,
                                             coarse_solver="splu")


def _energies(basis: Any, u_sets: list[np.ndarray], forces: list[np.ndarray],
              load_case: LoadCase, tets: np.ndarray,
              nodes: np.ndarray) -> tuple[list[float], np.ndarray]:
    from skfem import Functional
    from skfem.helpers import ddot, sym_grad
    from skfem.models.elasticity import lame_parameters, linear_stress

    mat = load_case.material
    stress = linear_stress(*lame_parameters(mat.E_MPa, mat.nu))

    @Functional
    def density(w: Any) -> Any:
        eps = sym_grad(w["u"])
        return 0.5 * ddot(stress(eps), eps)

    energies, per_tet = [], np.zeros(len(tets))
    for u, f in zip(u_sets, forces, strict=True):
        energies.append(0.5 * float(_global_load(basis, f) @ u) * N_MM_TO_J)
        per_tet += density.elemental(basis, u=basis.interpolate(u))
    return energies, per_tet / np.maximum(_tet_volumes(nodes, tets), 1e-300)
