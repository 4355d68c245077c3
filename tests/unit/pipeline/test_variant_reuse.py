"""A variant reuses what its first job computed from the input alone: the proposal's FE
analysis (same key: the input's tet size, order 2, the parent's load case), the preview
ghost and the input's tet sizing; another key recomputes the proposal; the variant's
artifacts are all there and valid."""

from __future__ import annotations

import dataclasses
import json

import pytest
from pipeline_shapes import box_triangles, to_binary_stl
from test_run import check_artifacts

from pipeline.analysis import Analysis, analysis_from_bytes
from pipeline.params import ReconstructParams, Strategy
from pipeline.run import VARIANT_STAGES, JobInputs, PipelineOutput, run_pipeline, run_variant

PLATE = (60.0, 30.0, 6.0)
PARAMS = ReconstructParams(strategy=Strategy.POLYGONAL)
LOAD_CASE = {
    "supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 1e-3, 31, 7]}}],
    "loads": [{"region": {"box": [PLATE[0] - 1e-3, -1, -1, PLATE[0] + 1, 31, 7]},
               "force_N": [0, 0, -200]}],
    "material": {"E_MPa": 70_000.0, "nu": 0.3},
}


@pytest.fixture(scope="module")
def inputs() -> JobInputs:
    return JobInputs(to_binary_stl(box_triangles(PLATE)), "plate.stl",
                     load_case=json.dumps(LOAD_CASE).encode())


@pytest.fixture(scope="module")
def first(inputs: JobInputs) -> PipelineOutput:
    return run_pipeline(inputs, PARAMS)


@pytest.fixture(scope="module")
def analysis(first: PipelineOutput) -> Analysis:
    assert first.state is not None
    return analysis_from_bytes(first.state)


@pytest.fixture(scope="module")
def thicker(analysis: Analysis, inputs: JobInputs) -> PipelineOutput:
    return run_variant(analysis, inputs, dataclasses.replace(PARAMS, thickness_scale=1.25))


def test_the_first_job_stores_its_proposal_analysis_ghost_and_sizing(
        first: PipelineOutput, analysis: Analysis) -> None:
    stiffness = first.report["stiffness"]
    assert stiffness["status"] == "ok" and stiffness["proposal"]["reused"] is False
    stored = analysis.proposal_fe
    assert stored is not None and stored.key.as_dict() == stiffness["proposal"]["key"]
    assert stored.key.element_size_mm == first.report["fea_sizing"]["element_size_mm"]
    assert stored.result.strain_energy_J == tuple(
        stiffness["proposal"]["per_load_set_J"].values())
    assert analysis.ghost is analysis.ingested.raw_mesh  # small: the ghost is the input
    assert analysis.fea_sizing is not None
    assert analysis.fea_sizing["sizing"] == first.report["fea_sizing"]
    assert "proposal FE solve" in first.report["stages"]["verify"]["steps"]


def test_a_thickness_variant_reuses_the_parent_proposal_bit_for_bit(
        first: PipelineOutput, thicker: PipelineOutput) -> None:
    parent, variant = first.report["stiffness"], thicker.report["stiffness"]
    assert variant["status"] == "ok"
    assert variant["proposal"]["reused"] is True
    assert variant["proposal"]["key"] == parent["proposal"]["key"]
    assert variant["proposal"]["strain_energy_J"] == parent["proposal"]["strain_energy_J"]
    assert variant["proposal"]["per_load_set_J"] == parent["proposal"]["per_load_set_J"]
    assert variant["proposal"]["mesh"] == parent["proposal"]["mesh"]
    # the reconstruction is the variant's own: thicker, so stiffer, under widened regions
    assert variant["reconstruction"]["volume_mm3"] > 1.1 * parent["reconstruction"]["volume_mm3"]
    assert variant["reconstruction"]["strain_energy_J"] < parent["reconstruction"][
        "strain_energy_J"]
    assert thicker.report["thickness_scale"]["load_regions_widened_mm"] > 0
    steps = thicker.report["stages"]["verify"]["steps"]
    assert "proposal tet mesh" not in steps and "proposal FE solve" not in steps


def test_the_variant_artifacts_are_all_there_and_valid(thicker: PipelineOutput,
                                                        tmp_path) -> None:
    check_artifacts(thicker, tmp_path)
    report = thicker.report
    assert list(report["stages"]) == list(VARIANT_STAGES)
    assert report["valid_solid"] is True and report["preview"]["valid"] is True
    assert abs(report["volume_deviation_pct"]) < 3.0
    assert thicker.state is None


def test_another_element_size_recomputes_the_proposal(first: PipelineOutput,
                                                      analysis: Analysis,
                                                      inputs: JobInputs) -> None:
    size = 1.5 * first.report["fea_sizing"]["element_size_mm"]
    out = run_variant(analysis, inputs, dataclasses.replace(PARAMS, fea_element_size_mm=size))
    proposal = out.report["stiffness"]["proposal"]
    assert proposal["reused"] is False
    assert proposal["stored_key"] == first.report["stiffness"]["proposal"]["key"]
    assert proposal["key"]["element_size_mm"] == size
    assert proposal["strain_energy_J"] != first.report["stiffness"]["proposal"][
        "strain_energy_J"]
    assert "proposal FE solve" in out.report["stages"]["verify"]["steps"]


def test_an_analysis_without_a_stored_proposal_recomputes_it(first: PipelineOutput,
                                                             analysis: Analysis,
                                                             inputs: JobInputs) -> None:
    """Stored before the proposal was kept (or by a job without a load case): the
    variant analyses the proposal itself, at the input's own tet size."""
    old = dataclasses.replace(analysis, proposal_fe=None, fea_sizing=None, ghost=None)
    out = run_variant(old, inputs, PARAMS)
    proposal = out.report["stiffness"]["proposal"]
    assert proposal["reused"] is False and "stored_key" not in proposal
    assert proposal["key"] == first.report["stiffness"]["proposal"]["key"]
    assert proposal["strain_energy_J"] == pytest.approx(
        first.report["stiffness"]["proposal"]["strain_energy_J"], rel=1e-6)
