"""The stiffness check's iterative path (more than STIFFNESS_DIRECT_MAX_DOFS unknowns):
smoothed-aggregation CG with a sparse-LU coarsest level gives the direct solve's energies,
and a coarse factorisation that fails falls back to the direct solve."""

from __future__ import annotations

import pytest
from test_stiffness_beam import beam_mesh, cantilever_case

import pipeline.verify.stiffness as stiffness
from pipeline.tolerances import STIFFNESS_DIRECT_MAX_DOFS
from pipeline.verify.stiffness import static_analysis


@pytest.fixture(scope="module")
def beam():
    return beam_mesh(48, 8, 8)  # 49 x 9 x 9 nodes: 11664 free unknowns after the clamp


@pytest.fixture(scope="module")
def direct(beam):
    mp = pytest.MonkeyPatch()
    mp.setattr(stiffness, "STIFFNESS_DIRECT_MAX_DOFS", 10**9)
    try:
        return static_analysis(*beam, cantilever_case())
    finally:
        mp.undo()


def test_amg_cg_gives_the_direct_energies(beam, direct) -> None:
    result = static_analysis(*beam, cantilever_case())
    report = result.report
    assert report["n_dofs"] - 3 * report["n_fixed_nodes"] > STIFFNESS_DIRECT_MAX_DOFS
    assert result.report["solver"]["method"] == "pyamg-sa-cg"
    assert direct.report["solver"]["method"] == "superlu"
    assert result.total_strain_energy_J == pytest.approx(direct.total_strain_energy_J,
                                                         rel=1e-7)


def test_a_failing_coarse_factorisation_falls_back_to_the_direct_solve(
        beam, direct, monkeypatch) -> None:
    class SingularCoarse:
        def solve(self, *args, **kwargs):
            raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(stiffness, "_amg", lambda *args: SingularCoarse())
    result = static_analysis(*beam, cantilever_case())
    assert result.report["solver"]["method"] == "superlu (pyamg-sa-cg did not converge)"
    assert result.total_strain_energy_J == pytest.approx(direct.total_strain_energy_J,
                                                         rel=1e-12)
