"""Issue 15's known answer: a voxel frame of bars three voxels wide (1 mm voxels, 60 × 2 ×
20 mm, genus 8, marching cubes, no smoothing) through the real stages under ``auto``.

Marked slow: 358 s wall at load 9-10 on the shared 2-core machine (ingest to decompose,
analytical's refusal, polygonal, the edit check's child)."""

from __future__ import annotations

import pytest
from frame_shapes import voxel_frame
from pipeline_shapes import to_binary_stl

from pipeline.core.meshops import weld
from pipeline.decompose.stage import run_decompose
from pipeline.ingest.stage import ingest
from pipeline.medial.stage import run_medial
from pipeline.params import ReconstructParams, Strategy
from pipeline.prepare import prepare
from pipeline.reconstruct.contract import ReconstructInputs
from pipeline.reconstruct.polygonal.quadmesh import euler_characteristic
from pipeline.reconstruct.stage import reconstruct
from pipeline.tolerances import GATE_MAX_P95_PCT_DIAG, GATE_MAX_VOLUME_DEVIATION_PCT
from pipeline.verify.edits import edit_check


@pytest.mark.slow
def test_a_voxel_frame_of_thin_bars_is_a_valid_polygonal_solid_under_auto():
    frame = voxel_frame()
    euler = euler_characteristic(frame.n_vertices, frame.faces)
    assert euler == -14 and frame.n_faces == 5044  # genus 8
    params = ReconstructParams(strategy=Strategy.AUTO)
    ingested = ingest(to_binary_stl(frame.triangles), "frame.stl", params)
    prepared = prepare(ingested.mesh, params.target_faces)
    medial = run_medial(prepared.reference, params.mat_method)
    parts = run_decompose(prepared.reference, medial.axis, fit_surface=prepared.fit_surface)
    # the bars are members, not bosses: nothing exact to fuse (each added volume)
    assert not [p for p in parts.ideal.primitives if getattr(p, "kind", None) == "boss"]
    recon = reconstruct(ReconstructInputs(
        mesh=prepared.mesh, bodies=prepared.bodies, reference=prepared.reference,
        params=params, medial=medial.axis, mat_surface=medial.surface, ideal=parts.ideal,
        decomposition=parts.decomposition))
    r = recon.report
    assert recon.strategy == Strategy.POLYGONAL, r["attempts"]
    # polygonal's own attempts are strategy=polygonal's (no auto-only branch): one valid
    # solid at the first or the second
    [outer] = [a for a in r["attempts"] if a["strategy"] == "polygonal"]
    inner = outer["attempts"]
    assert len(inner) <= 2 and all(g["passed"] for g in inner[-1]["gates"])
    assert all("cpu_seconds" in a for a in inner)
    assert recon.check.valid and recon.check.n_solids == 1 and recon.check.closed
    assert all(s["euler"] == euler for s in inner[-1]["shells"])
    skin = weld(recon.surface.triangles)
    assert euler_characteristic(skin.n_vertices, skin.faces) == euler
    assert recon.distance["p95_pct_diag"] <= GATE_MAX_P95_PCT_DIAG
    volume = next(g["value"] for g in r["gates"] if g["name"] == "volume_deviation_pct")
    assert abs(volume) <= GATE_MAX_VOLUME_DEVIATION_PCT
    assert 0 < recon.check.n_faces <= 300
    assert edit_check(recon.step)["passed"]
