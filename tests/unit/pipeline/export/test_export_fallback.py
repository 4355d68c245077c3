"""export(): when neither the STEP nor its tessellation can be filled with tets,
the FEA mesh comes from the prepared mesh (real gmsh, no fakes)."""

from __future__ import annotations

import pytest
from pipeline_shapes import box_triangles

from pipeline.core.meshops import weld
from pipeline.errors import ExportFailed
from pipeline.export.stage import export
from pipeline.ingest.loadcase import parse_load_case


def _box(size, origin=(0.0, 0.0, 0.0)):
    return weld(box_triangles(size, origin))


def _open_box():
    """A tessellation gmsh cannot fill (two triangles missing)."""
    return weld(box_triangles((10, 10, 10))[2:])


_CASE = b"""{"supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 0.01, 21, 21]}}],
 "loads": [{"region": {"box": [19.99, -1, -1, 21, 21, 21]}, "force_N": [-10, 0, 0]}],
 "material": {"E_MPa": 70000, "nu": 0.3}}"""


def test_prepared_mesh_is_the_last_fea_fallback():
    clean, broken = _box((20, 20, 20)), _open_box()
    out = export(b"not a STEP file", broken, clean, fea_element_size_mm=4.0,
                 fallback_surface=clean, load_case=parse_load_case(_CASE))
    fea = out.report["fea"]
    assert fea["n_tets"] > 0 and any("prepared input mesh" in w for w in fea["warnings"])
    assert out.fea.nodes.min(axis=0) == pytest.approx([0, 0, 0], abs=1e-6)
    assert out.fea.nodes.max(axis=0) == pytest.approx([20, 20, 20], abs=1e-6)
    assert out.fea.tets.shape[1] == 4 and len(out.fea.tets) == fea["n_tets"]
    # the FEA files are written here, once, with the load case's regions as groups
    assert {"preview.glb", "mesh.msh", "mesh.inp", "mesh.bdf", "mesh.vtu"} == set(out.artifacts)
    assert {"skin", "support_1", "load_1"} <= set(out.fea_groups)
    assert out.fea_groups["support_1"]["n_triangles"] > 0
    assert b"*SURFACE, NAME=load_1" in out.artifacts["mesh.inp"]


def test_without_a_fallback_surface_the_failure_is_reported():
    with pytest.raises(ExportFailed):
        export(b"not a STEP file", _open_box(), _box((20, 20, 20)),
               fea_element_size_mm=4.0)
