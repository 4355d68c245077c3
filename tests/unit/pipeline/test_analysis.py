"""The stored analysis of a run (pipeline/analysis.py): bytes → Analysis → the same; an
analysis stored before the regrouping of pipeline/ (tests/data) still loads and runs a variant."""

from __future__ import annotations

import dataclasses
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pipeline_shapes import box_triangles, to_binary_stl

from pipeline import analysis as analysis_module
from pipeline.analysis import Analysis, analysis_from_bytes, analysis_to_bytes
from pipeline.core.mesh import Mesh
from pipeline.errors import InvalidInput
from pipeline.params import ReconstructParams, Strategy
from pipeline.progress import guard
from pipeline.run import JobInputs, _analyse, _Tracker


@pytest.fixture(scope="module")
def analysis() -> Analysis:
    stl = to_binary_stl(box_triangles((20.0, 10.0, 5.0)))
    return _analyse(JobInputs(stl, "box.stl"), ReconstructParams(), _Tracker(guard(None)))


def _same_mesh(a: Mesh | None, b: Mesh | None) -> None:
    assert (a is None) == (b is None)
    if a is not None and b is not None:
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)


def _same_bodies(a: tuple[Any, ...], b: tuple[Any, ...]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.outer, y.outer)
        assert len(x.cavities) == len(y.cavities)
        assert x.volume_mm3 == y.volume_mm3 and x.intersects_other == y.intersects_other


def test_round_trip_keeps_every_array_and_report(analysis: Analysis) -> None:
    data = analysis_to_bytes(analysis)
    back = analysis_from_bytes(data)
    for name in ("mesh", "raw_mesh"):
        _same_mesh(getattr(analysis.ingested, name), getattr(back.ingested, name))
    _same_mesh(analysis.prepared.mesh, back.prepared.mesh)
    _same_mesh(analysis.prepared.reference, back.prepared.reference)
    assert (back.prepared.reference is back.prepared.mesh) == \
        (analysis.prepared.reference is analysis.prepared.mesh)
    _same_bodies(analysis.ingested.bodies, back.ingested.bodies)
    _same_bodies(analysis.prepared.bodies, back.prepared.bodies)
    for f in dataclasses.fields(analysis.medial.axis):
        np.testing.assert_array_equal(getattr(analysis.medial.axis, f.name),
                                      getattr(back.medial.axis, f.name))
    _same_mesh(analysis.medial.surface, back.medial.surface)
    assert back.medial.artifacts == analysis.medial.artifacts
    assert back.medial.report.keys() == analysis.medial.report.keys()
    assert back.prepared.report["n_faces"] == analysis.prepared.report["n_faces"]
    assert back.ingested.report.keys() == analysis.ingested.report.keys()
    assert back.ideal.report == analysis.ideal.report
    assert [type(p) for p in back.ideal.primitives] == \
        [type(p) for p in analysis.ideal.primitives]
    if analysis.decomposition is None:
        assert back.decomposition is None
    else:
        assert type(back.decomposition) is type(analysis.decomposition)
        assert back.decomposition.to_npz_bytes() == analysis.decomposition.to_npz_bytes()
    assert back.stages.keys() == analysis.stages.keys()
    assert analysis_to_bytes(back)  # and it stores again


def test_ideal_primitives_round_trip(analysis: Analysis) -> None:
    from pipeline.decompose.ideal import primitives

    hole = primitives.Cylinder(
        name="bolt_hole_1", kind="hole", axis_point=np.array([1.0, 2.0, 0.0]),
        axis_dir=np.array([0.0, 0.0, 1.0]), radius_mm=2.5, extent_mm=(0.0, 5.0),
        coverage_deg=360.0, faces=np.arange(7), rms_mm=0.01, area_mm2=78.5)
    ideal = dataclasses.replace(analysis.ideal, primitives=(hole,))
    back = analysis_from_bytes(analysis_to_bytes(dataclasses.replace(analysis, ideal=ideal)))
    (got,) = back.ideal.primitives
    assert type(got) is primitives.Cylinder and got.name == "bolt_hole_1"
    assert got.extent_mm == (0.0, 5.0) and got.radius_mm == 2.5
    np.testing.assert_array_equal(got.faces, np.arange(7))


@dataclass(frozen=True)
class _Decomposition:
    """Stands in for pipeline.decompose.sheets.Decomposition (its own npz bytes)."""

    labels: np.ndarray

    def to_npz_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez(buf, labels=self.labels)
        return buf.getvalue()

    @classmethod
    def from_npz_bytes(cls, data: bytes) -> _Decomposition:
        with np.load(io.BytesIO(data)) as npz:
            return cls(npz["labels"])


def test_decomposition_is_stored_through_its_own_bytes(analysis: Analysis,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    with_parts = dataclasses.replace(analysis, decomposition=_Decomposition(np.arange(4)))
    data = analysis_to_bytes(with_parts)
    with pytest.raises(InvalidInput, match="not a pipeline class"):
        analysis_from_bytes(data)  # only pipeline classes are rebuilt
    monkeypatch.setattr(analysis_module, "_TRUSTED_PREFIXES", ("pipeline.", "tests."))
    monkeypatch.setattr(_Decomposition, "__module__", "tests.unit.pipeline.test_analysis")
    import sys

    monkeypatch.setitem(sys.modules, "tests.unit.pipeline.test_analysis",
                        sys.modules[__name__])
    back = analysis_from_bytes(analysis_to_bytes(with_parts))
    np.testing.assert_array_equal(back.decomposition.labels, np.arange(4))


def test_foreign_or_newer_bytes_are_refused(analysis: Analysis) -> None:
    for junk in (b"", b"not an npz", b"PK\x03\x04garbage"):
        with pytest.raises(InvalidInput) as info:
            analysis_from_bytes(junk)
        assert info.value.code == "invalid_analysis_state"
    data = analysis_to_bytes(analysis)
    with np.load(io.BytesIO(data)) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["meta"] = np.frombuffer(
        arrays["meta"].tobytes().replace(b'"schema": 1', b'"schema": 99'), np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match="schema"):
        analysis_from_bytes(buf.getvalue())


def test_quad_layout_round_trips_and_is_optional(analysis: Analysis) -> None:
    from pipeline.reconstruct.polygonal.quadmesh import QuadLayout, QuadMesh

    rng = np.random.default_rng(3)
    layout = QuadLayout((QuadMesh(rng.random((8, 3)), np.arange(24).reshape(6, 4) % 8),
                         QuadMesh(rng.random((5, 3)), np.array([[0, 1, 2, 3]]))), 1.75)
    back = analysis_from_bytes(analysis_to_bytes(dataclasses.replace(analysis,
                                                                     quad_layout=layout)))
    assert back.quad_layout is not None and back.quad_layout.quad_size_mm == 1.75
    for got, want in zip(back.quad_layout.shells, layout.shells, strict=True):
        np.testing.assert_array_equal(got.vertices, want.vertices)
        np.testing.assert_array_equal(got.quads, want.quads)
    assert analysis_from_bytes(analysis_to_bytes(analysis)).quad_layout is None


def _proposal_fe():
    from pipeline.verify.extras import ProposalFE, ProposalKey
    from pipeline.verify.stiffness import StaticResult

    rng = np.random.default_rng(5)
    result = StaticResult(
        strain_energy_J=(0.1 + 1e-17, 1.0 / 3.0), volume_mm3=1234.5678901234,
        nodes=rng.random((9, 3)), tets=rng.integers(0, 9, (6, 4)),
        energy_density_mpa=rng.random(6),
        report={"order": 1, "n_nodes": 9, "n_tets": 6, "n_fixed_nodes": 2,
                "loads": [{"load_set": "LC1", "load": 0, "n_nodes": 3, "area_mm2": 2.5}],
                "solver": {"method": "superlu", "seconds": 0.01}, "warnings": ["w"],
                "seconds": 0.02})
    return ProposalFE(ProposalKey(1.6640560379318581, 1, "ab" * 32), result, 120, 0.27)


def test_ghost_sizing_and_proposal_analysis_round_trip(analysis: Analysis) -> None:
    ghost = Mesh(analysis.ingested.raw_mesh.vertices * 2.0, analysis.ingested.raw_mesh.faces)
    sizing = {"thickness": {"source": "medial_2r", "n_samples": 3, "p05_mm": 1.25},
              "sizing": {"element_size_mm": 2.5, "basis": "thickness", "warnings": []}}
    proposal = _proposal_fe()
    stored = dataclasses.replace(analysis, ghost=ghost, fea_sizing=sizing,
                                 proposal_fe=proposal)
    back = analysis_from_bytes(analysis_to_bytes(stored))
    _same_mesh(back.ghost, ghost)
    assert back.fea_sizing == sizing
    got = back.proposal_fe
    assert got is not None and got.key == proposal.key
    assert got.surface_faces == 120 and got.min_sicn == 0.27
    assert got.result.strain_energy_J == proposal.result.strain_energy_J  # bit for bit
    assert got.result.volume_mm3 == proposal.result.volume_mm3
    assert got.result.report == proposal.result.report
    for name in ("nodes", "tets", "energy_density_mpa"):
        np.testing.assert_array_equal(getattr(got.result, name), getattr(proposal.result, name))
    # the ghost that is the raw mesh itself is stored once, and comes back as that mesh
    same = analysis_from_bytes(analysis_to_bytes(
        dataclasses.replace(analysis, ghost=analysis.ingested.raw_mesh)))
    assert same.ghost is same.ingested.raw_mesh
    assert analysis_from_bytes(analysis_to_bytes(analysis)).proposal_fe is None


OLD_ANALYSIS = Path(__file__).resolve().parents[2] / "data" / "plate_analysis_schema1.npz"


def test_an_analysis_stored_before_the_regrouping_loads() -> None:
    """Written by commit aed2d37, whose module names (``pipeline.decompose``,
    ``pipeline.ideal.primitives``) no longer exist: the alias table maps them."""
    from pipeline.decompose.ideal.primitives import Cylinder, Plane
    from pipeline.decompose.sheets import Decomposition

    data = OLD_ANALYSIS.read_bytes()
    with np.load(io.BytesIO(data)) as npz:
        meta = json.loads(npz["meta"].tobytes().decode("utf-8"))
    assert meta["decomposition"]["type"] == "pipeline.decompose:Decomposition"
    back = analysis_from_bytes(data)
    assert isinstance(back.decomposition, Decomposition)
    kinds = [type(p) for p in back.ideal.primitives]
    assert kinds.count(Cylinder) == 2 and Plane in kinds
    assert back.quad_layout is not None and len(back.quad_layout.shells) == 1
    assert back.prepared.mesh.n_faces > 0 and back.medial.surface is not None
    # kept only by later jobs: absent here, so a variant recomputes them
    assert back.ghost is None and back.proposal_fe is None and back.fea_sizing is None
    assert analysis_from_bytes(analysis_to_bytes(back)).quad_layout is not None


def test_a_variant_runs_from_an_analysis_stored_before_the_regrouping() -> None:
    from pipeline.run import run_variant

    analysis = analysis_from_bytes(OLD_ANALYSIS.read_bytes())
    inputs = JobInputs(b"", "plate.stl")  # a variant reads only the load case from its inputs
    out = run_variant(analysis, inputs, ReconstructParams(strategy=Strategy.POLYGONAL))
    report = out.report
    assert report["strategy"] == "polygonal"
    assert report["variant_of_analysis"]["reused_stages"] == list(analysis.stages)
    assert out.artifacts["model.step"].startswith(b"ISO-10303-21")
    assert report["valid_solid"] is True and report["n_faces"] > 0
    assert abs(report["volume_deviation_pct"]) < 3.0
