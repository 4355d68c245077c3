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

Elements: straight-sided quadratic (default) or linear tetrahedra on the corner mesh
(:mod:`pipeline.verify.elasticity`); solve: :mod:`pipeline.verify.solver`.

Discretisation error: the strain energy of a displacement FE solution under prescribed
forces is too small by exactly ``U − U_h = ½ a(u − u_h, u − u_h)`` (Galerkin
orthogonality: the supports hold the same nodes in both), so an estimate ``η²`` of the
error's energy norm gives the relative energy error ``½ η² / (U_h + ½ η²)``. ``η²`` is
the recovery (Zienkiewicz–Zhu) estimate of :func:`elasticity.recovery_errors` on the
same mesh: no second mesh or solve.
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
from pipeline.tolerances import STIFFNESS_SUPPORT_COVER
from pipeline.verify.elasticity import (
    TetSpace,
    element_energies,
    recovery_errors,
    stiffness_matrix,
    tet_space,
)
from pipeline.verify.solver import SolveFailed, solve_linear, solve_quadratic

__all__ = ["StaticResult", "StiffnessUnavailable", "static_analysis", "compare",
           "ratio_uncertainty", "N_MM_TO_J"]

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
                    order: int = 2) -> StaticResult:
    """Solve K u = f for each load set of ``load_case`` on a tetrahedral mesh.

    Parameters
    ----------
    nodes : (n, 3) float, mm. tets : (k, 4) or (k, 10) int (only corners are used).
    order : 1 (P1) or 2 (P2, straight-sided) Lagrange elements on the corner mesh.
        ``report["discretisation_error_pct"]``: the estimated relative error of the total
        strain energy (module docstring).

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
    space = tet_space(nodes, tets, order)
    free = ~_fixed_nodes(space, fixed)
    weights, load_info = _load_weights(space, tris, load_case, warnings)
    forces = [_nodal_forces(w, ls, space.n_nodes)
              for w, ls in zip(weights, load_case.load_sets, strict=True)]
    mat = load_case.material
    t1 = time.perf_counter()
    a = stiffness_matrix(space, mat.E_MPa, mat.nu, keep=free, upper=order == 2)
    # P2: the P1 system on the same corners is the solver's coarse level
    a1 = stiffness_matrix(tet_space(nodes, tets, 1), mat.E_MPa, mat.nu, keep=~fixed) \
        if order == 2 else None
    assembly_s = time.perf_counter() - t1
    rhs = [f[free].ravel() for f in forces]
    try:
        if order == 2:
            xs, solver = solve_quadratic(a, a1, _interpolation(space, free, fixed), rhs,
                                         nodes[~fixed])
        else:
            xs, solver = solve_linear(a, rhs, space.points[free])
    except SolveFailed as exc:
        raise StiffnessUnavailable(str(exc)) from None
    energies = [0.5 * float(b @ x) * N_MM_TO_J for b, x in zip(rhs, xs, strict=True)]
    fields = [_full_field(space, free, x) for x in xs]
    density = _energy_density(space, fields, mat.E_MPa, mat.nu)
    error_pct = _energy_error_pct(space, fields, energies, mat.E_MPa, mat.nu)
    volume = float(_tet_volumes(nodes, tets).sum())
    report: dict[str, Any] = {
        "order": order, "n_nodes": int(len(nodes)), "n_tets": int(len(tets)),
        "n_dofs": int(3 * space.n_nodes), "n_fixed_nodes": int(fixed.sum()),
        "element_size_mm": float((volume / max(len(tets), 1) * 6 * np.sqrt(2)) ** (1 / 3)),
        "loads": load_info, "solver": solver, "assembly_seconds": assembly_s,
        "discretisation_error_pct": error_pct,
        "error_estimate": "recovery (Zienkiewicz-Zhu) on the same mesh", "warnings": warnings}
    report["seconds"] = time.perf_counter() - t0
    return StaticResult(tuple(energies), volume, nodes, tets, density, report)


def compare(proposal: StaticResult, reconstruction: StaticResult,
            load_case: LoadCase) -> dict[str, Any]:
    """report.json["stiffness"]: energies, volumes, reconstruction / proposal ratios and
    the ratios' uncertainty from the two analyses' discretisation errors.

    ``discretisation_error_pct`` is the larger of the two estimates; the ratio's
    uncertainty adds the two relative errors (a bound, not a standard deviation: each
    estimate is one-sided and the two meshes differ); ``differs`` says whether
    ``|energy_ratio − 1|`` exceeds it, and ``verdict`` says so in words.
    """
    def side(r: StaticResult) -> dict[str, Any]:
        return {"strain_energy_J": r.total_strain_energy_J, "volume_mm3": r.volume_mm3,
                "energy_volume_J_mm3": r.total_strain_energy_J * r.volume_mm3,
                "per_load_set_J": dict(zip(names, r.strain_energy_J, strict=True)),
                "mesh": {k: r.report.get(k) for k in ("order", "n_nodes", "n_tets",
                                                      "n_fixed_nodes", "element_size_mm")},
                "discretisation_error_pct": r.report.get("discretisation_error_pct"),
                "loads": r.report["loads"], "solver": r.report["solver"],
                "assembly_seconds": r.report.get("assembly_seconds"),
                "seconds": r.report["seconds"]}

    names = [s.name for s in load_case.load_sets]
    u_p, u_r = proposal.total_strain_energy_J, reconstruction.total_strain_energy_J
    ratio = u_r / u_p if u_p > 0 else None
    volume_ratio = reconstruction.volume_mm3 / proposal.volume_mm3
    errors = [r.report.get("discretisation_error_pct") for r in (proposal, reconstruction)]
    known: list[float] | None = [float(e) for e in errors if e is not None]
    if known is not None and len(known) < 2:
        known = None
    out: dict[str, Any] = {
        "load_case": load_case.to_dict(),
        "proposal": side(proposal),
        "reconstruction": side(reconstruction),
        "energy_ratio": ratio,
        "volume_ratio": volume_ratio,
        "energy_volume_ratio": None if ratio is None else ratio * volume_ratio,
        "per_load_set_energy_ratio": {
            n: (r / p if p > 0 else None)
            for n, p, r in zip(names, proposal.strain_energy_J, reconstruction.strain_energy_J,
                               strict=True)},
        "discretisation_error_pct": None if known is None else max(known),
        "units": "strain energy U = 1/2 f.u in J (mm, N, MPa -> N.mm = 1e-3 J); "
                 "several load sets: U summed (mean compliance)",
    }
    out.update(ratio_uncertainty(ratio, volume_ratio, known))
    return out


def ratio_uncertainty(ratio: float | None, volume_ratio: float,
                      errors_pct: list[float] | None) -> dict[str, Any]:
    """``energy_ratio_uncertainty`` (absolute, on the ratio), the same for the
    energy × volume ratio, ``differs`` (|ratio − 1| > uncertainty) and a ``verdict``."""
    if ratio is None or errors_pct is None:
        return {"energy_ratio_uncertainty": None, "energy_volume_ratio_uncertainty": None,
                "differs": None, "verdict": "no error estimate"}
    rel = sum(errors_pct) / 100.0
    unc = ratio * rel
    differs = abs(ratio - 1.0) > unc
    word = "stiffer" if ratio < 1 else "more compliant"
    verdict = (f"energy ratio {ratio:.3f} ± {unc:.3f}: the reconstruction is {word} than the "
               "proposal by more than the analyses' discretisation error" if differs else
               f"energy ratio {ratio:.3f} ± {unc:.3f}: within the analyses' discretisation "
               "error of the proposal's")
    return {"energy_ratio_uncertainty": unc,
            "energy_volume_ratio_uncertainty": unc * volume_ratio,
            "differs": bool(differs), "verdict": verdict}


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



def _facing(nodes: np.ndarray, tris: np.ndarray, region: Region) -> tuple[np.ndarray, np.ndarray]:
    """(area of each boundary triangle, whether it faces the region's direction)."""
    area, normal = _tri_geometry(nodes, tris)
    return area, np.asarray(region.faces_toward(normal), bool)


#: sub-triangles per edge of a boundary triangle where its coverage by a region is sampled
_COVER_SPLIT = 4
#: barycentric centroids of the _COVER_SPLIT² sub-triangles, (s, 3)
_COVER_POINTS = np.array(
    [[(i + 1 / 3) / _COVER_SPLIT, (j + 1 / 3) / _COVER_SPLIT, 1 - (i + j + 2 / 3) / _COVER_SPLIT]
     for i in range(_COVER_SPLIT) for j in range(_COVER_SPLIT - i)]
    + [[(i + 2 / 3) / _COVER_SPLIT, (j + 2 / 3) / _COVER_SPLIT,
        1 - (i + j + 4 / 3) / _COVER_SPLIT]
       for i in range(_COVER_SPLIT - 1) for j in range(_COVER_SPLIT - 1 - i)])


def _covered(nodes: np.ndarray, tris: np.ndarray, region: Region) -> np.ndarray:
    """(m, s) bool: which of each boundary triangle's sample points (_COVER_POINTS, equal
    areas) lie in ``region``: the part of a triangle the region covers, whatever the mesh."""
    corners = nodes[tris]  # (m, 3, 3)
    pts = np.einsum("sc,mcd->msd", _COVER_POINTS, corners)
    return region_contains(region, pts.reshape(-1, 3)).reshape(len(tris), -1)


def _support_nodes(nodes: np.ndarray, tris: np.ndarray, load_case: LoadCase) -> np.ndarray:
    """(n,) bool: the surface nodes a support holds.

    A node is held when it lies in the support's region, or when the region covers at
    least STIFFNESS_SUPPORT_COVER of the surface around it, weighted by the node's hat
    function (facing triangles only). Holding only the nodes inside ends the held zone
    at the last node inside, on average half an element inside the region's edge: a
    coarser mesh is then clamped less and is softer (the bolt plate: +1 % at 2 mm tets
    against 1.2 mm). The cover holds the nodes up to about half an element outside too,
    so that the held zone ends where the region does on average, on any mesh.
    """
    fixed = np.zeros(len(nodes), dtype=bool)
    hat = _COVER_POINTS  # P1 shape functions at the sample points
    for s in load_case.supports:
        area, facing = _facing(nodes, tris, s.region)
        area = np.where(facing, area, 0.0)
        inside = _covered(nodes, tris, s.region).astype(float)
        around, held = np.zeros(len(nodes)), np.zeros(len(nodes))
        np.add.at(around, tris.ravel(), np.repeat(area / 3.0, 3))
        np.add.at(held, tris.ravel(), ((inside @ hat) * (area / len(hat))[:, None]).ravel())
        inside = region_contains(s.region, nodes)
        fixed |= (around > 0) & (inside | (held >= STIFFNESS_SUPPORT_COVER * around))
    return fixed


def region_contains(region: Region, points: np.ndarray) -> np.ndarray:
    return np.asarray(region.contains(points), bool)


def _fixed_nodes(space: TetSpace, fixed: np.ndarray) -> np.ndarray:
    """(p,) bool over the space's nodes: the fixed corners and, for P2, the midpoints of
    edges whose two ends are fixed (the P1 field is zero there too)."""
    out = np.zeros(space.n_nodes, dtype=bool)
    out[:space.n_corner_nodes] = fixed
    if space.order == 2:
        ends = space.edge_ends
        out[space.n_corner_nodes:] = fixed[ends[:, 0]] & fixed[ends[:, 1]]
    return out


def _load_weights(space: TetSpace, tris: np.ndarray, load_case: LoadCase,
                  warnings: list[str]) -> tuple[list[list[np.ndarray]], list[dict[str, Any]]]:
    """Per load set, per load: (p,) weights of the space's nodes (sum: the loaded area, mm²).

    The load is a uniform traction on the part of the surface (triangles facing the
    load's direction) inside its region; the weights are its consistent nodal values
    ``∫ Na dA`` over that part: exact on triangles the region covers whole (P1: a third
    of the area on each corner; P2: a third on each edge midpoint, none on the corners),
    by the sample points on the triangles it covers in part. The same rule on any mesh.
    """
    nodes = space.points[:space.n_corner_nodes]
    lam = _COVER_POINTS  # (s, 3) barycentric
    if space.order == 2:
        shape = np.hstack([lam * (2 * lam - 1), 4 * lam[:, [0, 1, 2]] * lam[:, [1, 2, 0]]])
    else:
        shape = lam
    out, info = [], []
    for ls in load_case.load_sets:
        per_set = []
        for k, load in enumerate(ls.loads):
            area, facing = _facing(nodes, tris, load.region)
            inside = _covered(nodes, tris, load.region) & facing[:, None]
            whole, part = inside.all(axis=1), inside.any(axis=1) & ~inside.all(axis=1)
            w = np.zeros(space.n_nodes)
            tri_nodes = tris
            if space.order == 2:
                mids = space.midpoint_nodes(tris[:, [[0, 1], [1, 2], [2, 0]]])
                tri_nodes = np.hstack([tris, mids])  # corners, then edges 01, 12, 20
                np.add.at(w, mids[whole].ravel(), np.repeat(area[whole] / 3.0, 3))
            else:
                np.add.at(w, tris[whole].ravel(), np.repeat(area[whole] / 3.0, 3))
            share = (inside[part].astype(float) @ shape) * (area[part] / len(lam))[:, None]
            np.add.at(w, tri_nodes[part].ravel(), share.ravel())
            info.append({"load_set": ls.name, "load": k, "n_nodes": int((w != 0).sum()),
                         "area_mm2": float(w.sum())})
            if w.sum() <= 0:
                warnings.append(f"{ls.name} load {k}: no surface of the mesh lies in its region; "
                                "that force is missing from the analysis")
            per_set.append(w)
        out.append(per_set)
    return out, info


def _nodal_forces(weights: list[np.ndarray], load_set: Any, n_nodes: int) -> np.ndarray:
    """(p, 3) nodal forces (N) of one load set: each load's total force spread by weight."""
    f = np.zeros((n_nodes, 3))
    for w, load in zip(weights, load_set.loads, strict=True):
        if w.sum() > 0:
            f += np.outer(w / w.sum(), load.force_N)
    return f


def _interpolation(space: TetSpace, free: np.ndarray, fixed: np.ndarray) -> Any:
    """(3 free P2 nodes × 3 free corners) CSR: P1 corner displacements → every P2 node."""
    from scipy.sparse import csr_matrix, identity, kron

    n = space.n_corner_nodes
    new2 = np.cumsum(free) - 1
    new1 = np.cumsum(~fixed) - 1
    corner = np.flatnonzero(free[:n])
    rows, cols, vals = [new2[corner]], [new1[corner]], [np.ones(len(corner))]
    ends = space.edge_ends
    for side in (0, 1):
        mid = np.flatnonzero(free[n:] & ~fixed[ends[:, side]])
        rows.append(new2[n + mid])
        cols.append(new1[ends[mid, side]])
        vals.append(np.full(len(mid), 0.5))
    nodal = csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(int(free.sum()), int((~fixed).sum())))
    return kron(nodal, identity(3), format="csr")


def _full_field(space: TetSpace, free: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(p, 3) displacements of every node (the held ones zero) from the free unknowns."""
    u = np.zeros((space.n_nodes, 3))
    u[free] = x.reshape(-1, 3)
    return u


def _energy_error_pct(space: TetSpace, fields: list[np.ndarray], energies: list[float],
                      e_mpa: float, nu: float) -> float | None:
    """Estimated relative error (%) of the total strain energy (``energies`` in J) of the
    load sets' displacement ``fields``: ``½ Σ η² / (U_h + ½ Σ η²)`` (module docstring)."""
    total = sum(energies) / N_MM_TO_J
    if total <= 0:
        return None
    missing = 0.5 * sum(float(recovery_errors(space, e_mpa, nu, u).sum()) for u in fields)
    return 100.0 * missing / (total + missing)


def _energy_density(space: TetSpace, fields: list[np.ndarray], e_mpa: float,
                    nu: float) -> np.ndarray:
    """(k,) strain-energy density (MPa) of each tet, summed over the load sets."""
    total = np.zeros(len(space.corners))
    for u in fields:
        total += element_energies(space, e_mpa, nu, u)
    return total / np.maximum(_tet_volumes(space.points, space.corners), 1e-300)
