"""The stiffness check's proposal analysis is reused when its key (tet size, order, load
case) is the same, and recomputed when any part of the key differs."""

from __future__ import annotations

import json

import pytest
from pipeline_shapes import box_triangles

from pipeline.core.meshops import weld
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.ingest.loadcase import parse_load_case
from pipeline.verify.extras import (
    ProposalFE,
    load_case_sha256,
    proposal_key,
    stiffness_check,
)

SIZE = (20.0, 10.0, 10.0)
ELEMENT_MM = 3.0


def _case(force_z: float = -100.0):
    return parse_load_case(json.dumps({
        "supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 1e-6, 11, 11]}}],
        "loads": [{"region": {"box": [SIZE[0] - 1e-6, -1, -1, SIZE[0] + 1, 11, 11]},
                   "force_N": [0, 0, force_z]}],
        "material": {"E_MPa": 70_000.0, "nu": 0.3}}).encode())


@pytest.fixture(scope="module")
def proposal_mesh():
    return weld(box_triangles(SIZE))


@pytest.fixture(scope="module")
def recon_fea(proposal_mesh):
    return surface_tet_mesh(proposal_mesh, element_size_mm=ELEMENT_MM)


@pytest.fixture(scope="module")
def first(proposal_mesh, recon_fea):
    return stiffness_check(proposal_mesh, recon_fea, _case(), element_size_mm=ELEMENT_MM)


def test_the_first_check_computes_and_returns_the_proposal(first) -> None:
    assert first.report["status"] == "ok"
    side = first.report["proposal"]
    assert side["reused"] is False and "stored_key" not in side
    assert isinstance(first.proposal, ProposalFE)
    assert side["key"] == first.proposal.key.as_dict() == {
        "element_size_mm": ELEMENT_MM, "order": 2, "load_case_sha256": load_case_sha256(_case())}
    assert side["strain_energy_J"] > 0 and side["mesh"]["n_tets"] > 0


def test_the_same_key_reuses_the_stored_proposal_bit_for_bit(first, proposal_mesh,
                                                             recon_fea, monkeypatch) -> None:
    import pipeline.verify.extras as extras

    def no_mesh(*args, **kwargs):
        raise AssertionError("the proposal was meshed again")

    monkeypatch.setattr(extras, "proposal_analysis", no_mesh)
    again = stiffness_check(proposal_mesh, recon_fea, _case(), element_size_mm=ELEMENT_MM,
                            stored=first.proposal)
    side, before = again.report["proposal"], first.report["proposal"]
    assert side["reused"] is True and side["key"] == before["key"]
    assert side["strain_energy_J"] == before["strain_energy_J"]
    assert side["per_load_set_J"] == before["per_load_set_J"]
    assert again.proposal is first.proposal
    assert again.report["energy_ratio"] == first.report["energy_ratio"]


@pytest.mark.parametrize("change", ["element_size", "order", "load_case"])
def test_a_different_key_recomputes(first, proposal_mesh, recon_fea, change) -> None:
    options = {"element_size": {"proposal_element_size_mm": 4.0},
               "order": {"order": 1},
               "load_case": {"proposal_load_case": _case(-150.0)}}[change]
    check = stiffness_check(proposal_mesh, recon_fea, _case(), element_size_mm=ELEMENT_MM,
                            stored=first.proposal, **options)
    side = check.report["proposal"]
    assert check.report["status"] == "ok"
    assert side["reused"] is False and side["stored_key"] == first.proposal.key.as_dict()
    assert side["key"] != side["stored_key"]
    assert check.proposal is not None and check.proposal.key.as_dict() == side["key"]
    assert side["strain_energy_J"] != first.report["proposal"]["strain_energy_J"]


def test_the_load_case_digest_sees_regions_and_forces() -> None:
    case = _case()
    assert load_case_sha256(case) == load_case_sha256(_case())
    assert load_case_sha256(case.widened(0.5)) != load_case_sha256(case)
    assert load_case_sha256(_case(-100.5)) != load_case_sha256(case)
    key = proposal_key(case, element_size_mm=2, order=2)
    assert isinstance(key.element_size_mm, float) and key == proposal_key(
        _case(), element_size_mm=2.0)
