"""The medial stage inside run_pipeline: artifacts, report section, GLB node, params."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from pipeline.errors import InvalidInput
from pipeline.export.preview import SKELETON_NODE
from pipeline.medial.axis import axis_from_npz, read_skeleton_ply
from pipeline.params import MatMethod, ReconstructParams
from pipeline.run import JobInputs, run_pipeline


@pytest.fixture(scope="module")
def box_output(box_stl):
    calls: list[str] = []
    out = run_pipeline(JobInputs(model=box_stl, model_filename="box.stl"), ReconstructParams(),
                       on_progress=lambda s, f: calls.append(s))
    return out, calls


def test_medial_artifacts_and_report(box_output):
    out, calls = box_output
    report = json.loads(out.artifacts["report.json"])
    medial = report["medial"]
    for key in ("n_points", "radius_min_mm", "radius_median_mm", "radius_max_mm",
                "thickness_histogram", "removed_by_regularisation", "seconds_mat"):
        assert key in medial
    # the 40 x 20 x 10 box: no ball is thicker than half its smallest side
    assert 0 < medial["radius_max_mm"] <= 5.0 * 1.02
    assert sum(medial["thickness_histogram"]["counts"]) == medial["n_points"]
    axis = axis_from_npz(out.artifacts["medial.npz"])
    assert axis.n_points == medial["n_points"]
    ply = read_skeleton_ply(out.artifacts["skeleton.ply"])
    assert np.allclose(ply["radius"], axis.radii, rtol=1e-6)
    assert "medial" in report["stages"] and report["stages"]["medial"]["seconds"] > 0
    assert any(c.startswith("medial: ") for c in calls)


def test_preview_has_a_coloured_skeleton_node(box_output):
    import trimesh

    out, _ = box_output
    scene = trimesh.load(io.BytesIO(out.artifacts["preview.glb"]), file_type="glb")
    assert SKELETON_NODE in scene.graph.nodes
    geom = scene.geometry[SKELETON_NODE]
    colours = np.asarray(geom.visual.vertex_colors)
    assert len(colours) == len(geom.vertices) and len(np.unique(colours[:, 0])) > 1


def test_mat_method_param():
    assert ReconstructParams(mat_method="voronoi_poles").mat_method is MatMethod.VORONOI_POLES
    assert ReconstructParams().to_dict()["mat_method"] == "shrinking_ball"
    with pytest.raises(InvalidInput):
        ReconstructParams(mat_method="magic")
    from jobs.params import InvalidParams, validate_params

    assert validate_params({"mat_method": "voronoi_poles"}).pipeline_kwargs()[
        "mat_method"] == "voronoi_poles"
    with pytest.raises(InvalidParams):
        validate_params({"mat_method": "magic"})
