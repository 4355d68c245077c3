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


def test_the_page_is_drawn_without_pyplot() -> None:
    """pyplot's import took 2 s of a job: the figures are plain Figure objects."""
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[4]
    code = ("import sys, numpy as np\n"
            f"sys.path.insert(0, {str(repo / 'tests' / 'unit' / 'pipeline')!r})\n"
            "from pipeline_shapes import box_triangles\n"
            "from pipeline.core.meshops import weld\n"
            "from pipeline.verify.report_html import render_report_html\n"
            "box = weld(box_triangles(size=(10.0, 4.0, 2.0)))\n"
            "page = render_report_html({'strategy': 'faceted', 'warnings': []}, input_mesh=box,"
            " reconstruction=box, skeleton=(np.asarray(box.vertices), np.full(8, 0.5)))\n"
            "print(page.decode().count('data:image/png;base64,'),"
            " 'matplotlib.pyplot' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, cwd=repo)
    assert done.stdout.split() == ["2", "False"]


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


def _sample_report() -> dict:
    return {
        "strategy": "polygonal", "valid_solid": True, "n_solids": 1, "n_faces": 62,
        "faces_by_type": {"bspline": 46, "plane": 12, "cylinder": 4},
        "volume_mm3": 21_980.4, "input_volume_mm3": 21_912.0, "volume_deviation_pct": 0.312,
        "distance": {"p95_mm": 0.0431, "max_mm": 0.61, "p95_pct_diag": 0.14},
        "fea": {"n_tets": 45_688, "order": 1, "min_sicn": 0.0028, "element_size_mm": 1.66},
        "thickness": {"min_mm": 1.2, "max_mm": 9.5, "median_mm": 3.1,
                      "histogram": {"edges_mm": [1.0, 2.0, 3.0, 4.0], "counts": [5, 40, 12]}},
        "stages": {"ingest": {"seconds": 0.4}, "medial": {"seconds": 12.5},
                   "reconstruct": {"seconds": 20.0}},
        "stiffness": {"status": "ok", "proposal": {"strain_energy_J": 0.0123},
                      "reconstruction": {"strain_energy_J": 0.0127}, "energy_ratio": 1.0325,
                      "energy_ratio_uncertainty": 0.021, "energy_volume_ratio": 1.04,
                      "discretisation_error_pct": 1.4},
        "warnings": ["mesh repaired: 3 holes closed"],
        "islands_dropped": {"count": 2, "volume_mm3": 12.5, "volume_pct": 0.06},
        "edit_check": {"passed": True, "failures": [], "seconds": 8.1,
                       "split": {"axis": "x", "at_mm": 41.5, "sum_error_pct": -0.0011},
                       "drill": {"axis": "z", "radius_mm": 1.7, "removed_mm3": 99.07}},
    }


def test_report_html_is_formatted_for_people():
    box = weld(box_triangles(size=(10.0, 4.0, 2.0)))
    page = render_report_html(_sample_report(), input_mesh=box, reconstruction=box).decode()
    shown = page.split("<details>")[0]  # what a reader sees before the raw JSON
    text = re.sub(r"<[^>]+>", " ", shown)
    assert "True" not in text and "False" not in text and "{'" not in text
    assert re.search(r"e[+-]\d\d", text) is None  # no exponents for these magnitudes
    assert shown.index("Warnings") < shown.index("<h2>Result")  # warnings at the top
    assert "yes (1 solid)" in text
    assert "21,980 mm³" in text and "45,688 tetrahedra" in text and "+0.31 %" in text
    faces = re.search(r"<table class='faces'>(.*?)</table>", shown).group(1)
    assert re.findall(r"<td>([a-z]+)</td>", faces) == ["bspline", "plane", "cylinder"]
    assert len(re.findall(r"<span class='bar'", re.search(
        r"<table class='timings'>(.*?)</table>", shown).group(1))) == 3
    histogram = re.search(r"<table class='histogram'>(.*?)</table>", shown).group(1)
    assert len(re.findall(r"<span class='bar'", histogram)) == 3
    assert "1.032 ± 0.02100" in text and "Discretisation error" in text
    assert "condition number" in text  # the SICN figure explained
    words = " ".join(text.split())
    assert "2 (12.50 mm³, 0.06 % of the volume)" in words
    assert "passed (split at x = 41.5 mm: halves add up within 0.0011 %" in words
    assert "3.4 mm hole along z removes 99.07 mm³" in words
    failed = dict(_sample_report(), edit_check={"passed": False, "failures": ["a", "b"]})
    page = render_report_html(failed, input_mesh=box, reconstruction=box).decode()
    assert "FAILED: a; b" in page


def test_one_number_format():
    from pipeline.verify.report_html import fmt_number

    assert fmt_number(21_980.4) == "21,980" and fmt_number(21_912) == "21,912"
    assert fmt_number(1.66, "mm") == "1.660 mm" and fmt_number(0.0028) == "0.002800"
    assert fmt_number(True) == "yes" and fmt_number(None) == "—"
    assert fmt_number(2.5e-7) == "2.500e-07"
