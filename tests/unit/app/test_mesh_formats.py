"""OBJ, PLY, OFF and 3MF models at the API's door: the same checks and limits as STL."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient

from app.main import create_app
from jobs.settings import Settings
from tests.integration.samples import box_triangles


def _export(mesh: trimesh.Trimesh, ext: str) -> bytes:
    out = mesh.export(file_type=ext)
    return out.encode() if isinstance(out, str) else bytes(out)


def _welded_box() -> trimesh.Trimesh:
    corners = box_triangles().reshape(-1, 3)
    vertices, inverse = np.unique(corners, axis=0, return_inverse=True)
    return trimesh.Trimesh(vertices, inverse.reshape(-1, 3), process=False)


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "3mf"])
def test_other_formats_are_accepted_and_keep_their_name(client: TestClient, ext: str) -> None:
    data = _export(_welded_box(), ext)
    r = client.post("/v1/jobs", files={"file": (f"bracket.{ext}", data, "x/y")})
    assert r.status_code == 202, r.text
    assert r.json()["input_filename"] == f"bracket.{ext}"  # the worker reads it as such


def test_a_bad_or_too_large_other_format_is_refused(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data", log_level="WARNING", max_triangles=6)
    with TestClient(create_app(settings)) as client:
        r = client.post("/v1/jobs", files={"file": ("part.ply", b"ply\nnonsense", "x/y")})
        assert r.status_code == 415 and r.json()["error"]["code"] == "unsupported_format"
        r = client.post("/v1/jobs", files={"file": ("part.obj", _export(_welded_box(), "obj"),
                                                    "x/y")})
        assert r.status_code == 422 and r.json()["error"]["code"] == "too_many_triangles"
        r = client.post("/v1/jobs", files={"file": ("part.obj", b"", "x/y")})
        assert r.json()["error"]["code"] == "empty_file"
        assert client.get("/v1/jobs").json()["total"] == 0


def test_a_mesh_that_encloses_no_volume_is_refused_at_the_door(client: TestClient) -> None:
    """The CLI's screen, streamed: a flat STL (a box's top face only, in two triangles)
    and a flat OBJ are 422 degenerate_mesh before any job exists."""
    from tests.integration.samples import binary_stl

    top = box_triangles()[[2, 3]]  # the two triangles of one face: flat
    r = client.post("/v1/jobs", files={"file": ("flat.stl", binary_stl(top), "model/stl")})
    assert r.status_code == 422 and r.json()["error"]["code"] == "degenerate_mesh", r.text
    vertices, inverse = np.unique(top.reshape(-1, 3), axis=0, return_inverse=True)
    obj = _export(trimesh.Trimesh(vertices, inverse.reshape(-1, 3), process=False), "obj")
    r = client.post("/v1/jobs", files={"file": ("flat.obj", obj, "x/y")})
    assert r.status_code == 422 and r.json()["error"]["code"] == "degenerate_mesh", r.text
    r = client.post("/v1/jobs", files={"file": ("box.stl", binary_stl(box_triangles()),
                                                "model/stl")})
    assert r.status_code == 202, r.text
    assert client.get("/v1/jobs").json()["total"] == 1
