"""The stiffness check's iterative paths (more than STIFFNESS_DIRECT_MAX_DOFS unknowns):
P2 by conjugate gradients with the two-level (P1 smoothed aggregation) preconditioner,
P1 by smoothed-aggregation CG; both give the direct solve's energies, and a coarse
factorisation that fails falls back to the direct solve."""

from __future__ import annotations

import pytest
from test_stiffness_beam import beam_mesh, cantilever_case

import pipeline.verify.solver as solver
from pipeline.tolerances import STIFFNESS_DIRECT_MAX_DOFS, STIFFNESS_ENERGY_RTOL
from pipeline.verify.stiffness import static_analysis

#: (cells, order): 4,000 P2 nodes / 11,700 P1 nodes, both past the direct solver's limit
CASES = {2: (24, 4, 4), 1: (48, 8, 8)}


@pytest.fixture(scope="module", params=[2, 1])
def order(request):
    return request.param


@pytest.fixture(scope="module")
def direct(order):
    mp = pytest.MonkeyPatch()
    mp.setattr(solver, "STIFFNESS_DIRECT_MAX_DOFS", 10**9)
    try:
        return static_analysis(*beam_mesh(*CASES[order]), cantilever_case(), order=order)
    finally:
        mp.undo()


def test_the_iterative_solve_gives_the_direct_energies(order, direct) -> None:
    result = static_analysis(*beam_mesh(*CASES[order]), cantilever_case(), order=order)
    assert result.report["n_dofs"] > STIFFNESS_DIRECT_MAX_DOFS
    method = result.report["solver"]["method"]
    assert method.startswith("two-level-cg" if order == 2 else "pyamg-sa-cg"), method
    assert direct.report["solver"]["method"] == "superlu"
    # CG stops when its estimate of the energy's relative error is below the tolerance
    assert result.total_strain_energy_J == pytest.approx(direct.total_strain_energy_J,
                                                         rel=STIFFNESS_ENERGY_RTOL)


def test_a_failing_coarse_factorisation_falls_back_to_the_direct_solve(
        order, direct, monkeypatch) -> None:
    def singular(*args):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(solver, "_hierarchy", singular)
    result = static_analysis(*beam_mesh(*CASES[order]), cantilever_case(), order=order)
    assert "superlu" in result.report["solver"]["method"]
    assert "did not converge" in result.report["solver"]["method"]
    assert result.total_strain_energy_J == pytest.approx(direct.total_strain_energy_J,
                                                         rel=1e-12)
