"""report.html is self-contained; the GLB check; the report's issue-6 sections."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pipeline_shapes import box_triangles

from pipeline.core.meshops import weld
from pipeline.export.preview import preview_ghost, preview_glb
from pipeline.verify.preview_check import glb_report
from pipeline.verify.report_html import render_report_html


def test_html_self_contained_with_pictures():
    box = weld(box_triangles(size=(10.0, 4.0, 2.0)))
    nodes = np.asarray(box.vertices)
    tris = np.asarray(box.faces)
    page = render_report_html(
        {"strategy": "faceted", "warnings": ["a <warning>"],
         "stiffness": {"proposal": {"strain_energy_J": 1.0},
                       "reconstruction": {"strain_energy_J": 1.1},
                       "energy_ratio": 1.1, "energy_volume_ratio": 1.05}},
        input_mesh=box, reconstruction=box,
        energy_skin=(nodes, tris, np.linspace(0.1, 1.0, len(tris))),
        skeleton=(nodes, np.full(len(nodes), 0.5))).decode()
    assert page.startswith("<!DOCTYPE html>")
    assert len(re.findall(r"src='data:image/png;base64,", page)) == 3
    assert "http://" not in page and "https://" not in page and "<link" not in page
    assert "a &lt;warning&gt;" in page and "1.1" in page


def test_glb_check_and_ghost_budget():
    box = weld(box_triangles())
    info = glb_report(preview_glb(box, box))
    assert info["valid"] and info["within_budget"] and info["errors"] == []
    assert info["nodes"] == ["reconstruction", "input_ghost"]
    assert not glb_report(b"glTF\x02\x00\x00\x00junk")["valid"]
    assert preview_ghost(box) is box


def test_glb_check_lets_a_host_signal_through(monkeypatch):
    import pygltflib

    def out_of_memory(data):
        raise MemoryError

    monkeypatch.setattr(pygltflib.GLTF2, "load_from_bytes", staticmethod(out_of_memory))
    with pytest.raises(MemoryError):
        glb_report(b"glTF")
