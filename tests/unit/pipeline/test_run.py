"""run_pipeline end to end on shapes with known volume: box and plate with holes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.errors import InvalidInput
from pipeline.params import ReconstructParams
from pipeline.run import ARTIFACT_NAMES, STAGES, JobInputs, PipelineOutput, run_pipeline

CONTRACT_FIELDS = ("strategy", "valid_solid", "n_faces", "volume_mm3", "input_volume_mm3",
                   "volume_deviation_pct", "distance", "stages", "warnings", "versions")


def run_with_progress(data: bytes, **params) -> tuple[PipelineOutput, list[tuple[str, float]]]:
    calls: list[tuple[str, float]] = []
    out = run_pipeline(JobInputs(model=data, model_filename="part.stl"),
                       ReconstructParams(**params), on_progress=lambda s, f: calls.append((s, f)))
    return out, calls


#: Boxes test the faceted path (exact planes); under ``auto`` polygonal wins them first.
FACETED = ReconstructParams(strategy="faceted")


@pytest.fixture(scope="module")
def box_run(box_stl):
    return run_with_progress(box_stl, strategy="faceted")


@pytest.fixture(scope="module")
def plate_run(plate_stl):
    data, exact = plate_stl
    out, calls = run_with_progress(data, target_faces=400)
    return out, calls, exact


def check_artifacts(out: PipelineOutput, tmp_path) -> None:
    import meshio
    import pygltflib

    assert set(out.artifacts) == set(ARTIFACT_NAMES)
    assert all(isinstance(v, bytes) and v for v in out.artifacts.values())
    assert json.loads(out.artifacts["report.json"]) == json.loads(json.dumps(dict(out.report)))
    assert out.artifacts["model.step"].startswith(b"ISO-10303-21;")
    msh = out.artifacts["mesh.msh"].decode()
    assert "$PhysicalNames" in msh and '"solid"' in msh and '"skin"' in msh
    inp = out.artifacts["mesh.inp"].decode()
    assert "*ELSET, ELSET=solid" in inp and "*NSET, NSET=skin" in inp
    assert "TYPE=C3D4" in inp and "CPS3" not in inp
    (tmp_path / "mesh.vtu").write_bytes(out.artifacts["mesh.vtu"])
    vtu = meshio.read(tmp_path / "mesh.vtu")
    assert vtu.cells_dict["tetra"].shape[0] == out.report["fea"]["n_tets"] > 0
    gltf = pygltflib.GLTF2.load_from_bytes(out.artifacts["preview.glb"])
    assert gltf.asset.version == "2.0"
    names = {n.name for n in gltf.nodes}
    assert {"reconstruction", "input_ghost"} <= names
    ghost_mat = gltf.materials[gltf.meshes[[n.name for n in gltf.nodes].index("input_ghost")]
                               .primitives[0].material]
    assert ghost_mat.alphaMode == "BLEND"


def check_report(report, expected_volume: float, tol_pct: float = 1.0,
                 strategy: str = "faceted") -> None:
    for key in CONTRACT_FIELDS:
        assert key in report, key
    assert report["strategy"] == strategy and report["valid_solid"] is True
    assert report["volume_mm3"] == pytest.approx(expected_volume, rel=tol_pct / 100)
    assert abs(report["volume_deviation_pct"]) < tol_pct
    assert set(report["distance"]) >= {"mean_mm", "p95_mm", "max_mm", "p95_pct_diag"}
    assert report["distance"]["p95_pct_diag"] < 0.5
    assert list(report["stages"]) == list(STAGES)
    assert all(report["stages"][s]["seconds"] >= 0 for s in STAGES)
    assert {"numpy", "OCP", "OCCT", "gmsh", "pymeshlab", "trimesh", "to2cad"} <= set(
        report["versions"])
    attempt = report["attempts"][-1]
    assert attempt["strategy"] == strategy and attempt["passed"]
    assert all(g["passed"] for g in attempt["gates"]) and attempt["seconds"] > 0


_STRATEGY_STEPS = {
    "faceted": ("reconstruct: faceted weld", "reconstruct: faceted build",
                "reconstruct: faceted judge merged coplanar faces", "reconstruct: faceted gates"),
    "analytical": ("reconstruct: analytical check", "reconstruct: analytical build sheet plate_0",
                   "reconstruct: analytical judge"),
}


def check_progress(calls: list[tuple[str, float]], strategy: str = "faceted") -> None:
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    names = [s for s, _ in calls]
    for stage in STAGES:
        assert stage in names
    for sub in ("prepare: repair", *_STRATEGY_STEPS[strategy], "export: gmsh 2D",
                "export: gmsh 3D"):
        assert sub in names, sub


def test_box_end_to_end(box_run, tmp_path):
    out, calls = box_run
    check_report(out.report, 40 * 20 * 10, tol_pct=1e-3)
    assert out.report["n_faces"] == 6 and out.report["faces_by_type"] == {"plane": 6}
    assert out.report["distance"]["max_mm"] < 1e-3
    check_artifacts(out, tmp_path)
    check_progress(calls)


def test_plate_with_holes_end_to_end(plate_run, tmp_path):
    out, calls, exact = plate_run
    # a plate is sheet-like: auto's first strategy (analytical) wins it (issue 5)
    check_report(out.report, exact, tol_pct=1.0, strategy="analytical")
    assert out.report["stage_reports"]["prepare"]["n_faces"] <= 400 * 2.5
    assert out.report["distance"]["p95_mm"] < 0.5  # B-spline sheet (faceted: < 0.1)
    check_artifacts(out, tmp_path)
    assert "prepare: decimate" in [s for s, _ in calls]
    check_progress(calls, "analytical")


def test_report_is_immutable(box_run):
    out, _ = box_run
    with pytest.raises(TypeError):
        out.artifacts["model.step"] = b""  # type: ignore[index]


def test_progress_exception_propagates_unchanged(box_stl):
    class Cancelled(Exception):
        pass

    sentinel = Cancelled("stop")
    for where in ("ingest", "reconstruct: faceted weld", "export: gmsh 3D"):
        def cb(stage, fraction, where=where):
            if stage == where:
                raise sentinel

        with pytest.raises(Cancelled) as info:
            run_pipeline(JobInputs(model=box_stl), FACETED, on_progress=cb)
        assert info.value is sentinel


def test_invalid_input_codes_pass_through():
    with pytest.raises(InvalidInput) as info:
        run_pipeline(JobInputs(model=b""), ReconstructParams())
    assert info.value.code == "empty_file"


def test_inputs_not_modified(box_stl):
    inputs = JobInputs(model=bytes(box_stl))
    params = FACETED
    before = (inputs.model, params.to_dict())
    run_pipeline(inputs, params)
    assert (inputs.model, params.to_dict()) == before


def test_fea_element_size_param(box_stl):
    params = ReconstructParams(strategy="faceted", fea_element_size_mm=4.0)
    out = run_pipeline(JobInputs(model=box_stl), params)
    assert out.report["fea"]["element_size_mm"] == 4.0
    assert np.isfinite(out.report["fea"]["min_sicn"])


def test_unexpected_errors_become_one_sentence_but_host_interrupts_pass(box_stl, monkeypatch):
    import pipeline.run as run_module
    from pipeline.errors import ReconstructionFailed

    def boom(*args, **kwargs):
        raise RuntimeError("Standard_ConstructionError: kernel hiccup")

    monkeypatch.setattr(run_module, "prepare", boom)
    with pytest.raises(ReconstructionFailed) as info:
        run_pipeline(JobInputs(model=box_stl), ReconstructParams())
    assert info.value.code == "reconstruction_failed" and "prepare" in info.value.message

    class SoftTimeLimitExceeded(Exception):  # stands in for billiard's
        __module__ = "billiard.exceptions"

    def slow(*args, **kwargs):
        raise SoftTimeLimitExceeded()

    monkeypatch.setattr(run_module, "prepare", slow)
    with pytest.raises(SoftTimeLimitExceeded):
        run_pipeline(JobInputs(model=box_stl), ReconstructParams())


def test_cavity_and_two_bodies_end_to_end():
    from pipeline_shapes import box_triangles, to_binary_stl

    outer = box_triangles((20, 20, 20))
    cavity = box_triangles((6, 6, 6), (7, 7, 7))[:, ::-1]
    second = box_triangles((10, 10, 10), (30, 0, 0))
    data = to_binary_stl(np.concatenate([outer, cavity, second]))
    r = run_pipeline(JobInputs(model=data), FACETED).report
    assert r["valid_solid"] and r["n_solids"] == 2
    assert r["volume_mm3"] == pytest.approx(8000 - 216 + 1000, rel=1e-6)
    assert r["n_faces"] == 18  # 6 + 6 cavity + 6


def test_open_box_is_repaired():
    from pipeline_shapes import box_triangles, to_binary_stl

    data = to_binary_stl(box_triangles((10, 10, 10))[2:])  # bottom face missing
    r = run_pipeline(JobInputs(model=data), FACETED).report
    assert r["valid_solid"] and r["volume_mm3"] == pytest.approx(1000.0)


def test_runs_in_a_worker_thread(box_stl):
    import threading

    result: dict = {}

    def work():
        try:
            result["out"] = run_pipeline(JobInputs(model=box_stl), ReconstructParams())
        except BaseException as exc:  # noqa: BLE001 - reported below
            result["error"] = exc

    thread = threading.Thread(target=work)
    thread.start()
    thread.join(120)
    assert "error" not in result, result.get("error")
    assert result["out"].report["valid_solid"]


def test_failed_gate_is_reconstruction_failed_with_reason(box_stl, monkeypatch):
    import pipeline.reconstruct.gates as gates_module
    from pipeline.errors import ReconstructionFailed

    monkeypatch.setattr(gates_module, "GATE_MAX_P95_PCT_DIAG", -1.0)
    with pytest.raises(ReconstructionFailed) as info:
        run_pipeline(JobInputs(model=box_stl), ReconstructParams(strategy="faceted"))
    assert info.value.code == "reconstruction_failed"
    assert "p95_pct_diag" in info.value.message and "faceted" in info.value.message
