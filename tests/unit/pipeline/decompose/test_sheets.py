"""Decomposition of the medial surface into sheets and struts."""

from __future__ import annotations

import numpy as np
import pytest
from sheet_shapes import plate_thickness, varying_plate_mesh

from pipeline.decompose.sheets import Decomposition, decompose
from pipeline.errors import InvalidInput
from pipeline.medial.axis import MedialAxis
from pipeline.medial.stage import run_medial


@pytest.fixture(scope="module")
def plate_medial():
    return run_medial(varying_plate_mesh())


def test_plate_is_one_sheet_with_its_thickness(plate_medial):
    axis = plate_medial.axis
    dec = decompose(axis)
    assert dec.report["n_sheets"] >= 1
    sheet = dec.sheets[0]
    assert len(sheet.points) >= 0.95 * axis.n_points
    assert dec.report["strut_points_fraction"] < 0.01
    # the radius field is half the plate's thickness at the sheet's points
    c = sheet.centers
    inner = (c[:, 0] > 10) & (c[:, 0] < 90) & (c[:, 1] > 10) & (c[:, 1] < 50)
    expected = 0.5 * plate_thickness(c[inner, 0], c[inner, 1])
    assert np.median(np.abs(sheet.radii[inner] - expected)) < 0.05
    assert sheet.loops and len(sheet.loops) == len(sheet.loop_kinds) == len(sheet.loop_closed)
    assert set(sheet.loop_kinds) <= {"junction", "boundary"}
    assert sheet.area_mm2 == pytest.approx(100 * 60, rel=0.1)


def test_npz_round_trip(plate_medial):
    dec = decompose(plate_medial.axis)
    back = Decomposition.from_npz_bytes(dec.to_npz_bytes())
    assert back.report == dec.report
    assert len(back.sheets) == len(dec.sheets) and len(back.struts) == len(dec.struts)
    for a, b in zip(dec.sheets, back.sheets, strict=True):
        assert np.array_equal(a.points, b.points) and np.array_equal(a.faces, b.faces)
        assert np.array_equal(a.radii, b.radii) and a.loop_kinds == b.loop_kinds
        assert all(np.array_equal(x, y) for x, y in zip(a.loops, b.loops, strict=True))
    assert not back.sheets[0].radii.flags.writeable
    with pytest.raises(InvalidInput):
        Decomposition.from_npz_bytes(b"not an npz")


def test_curve_points_make_a_strut_and_empty_axis():
    t = np.linspace(0, 20, 41)
    centers = np.c_[t, np.zeros_like(t), np.zeros_like(t)]
    k = len(t)
    axis = MedialAxis(centers=centers, radii=np.full(k, 1.5), feature_points=np.zeros((k, 2, 3)),
                      source_index=np.arange(k), faces=np.zeros((0, 3), np.int64),
                      labels=np.full(k, 3, np.int8))
    dec = decompose(axis)
    assert dec.report["n_sheets"] == 0 and len(dec.struts) == 1
    strut = dec.struts[0]
    assert strut.length_mm == pytest.approx(20.0)
    assert np.all(np.diff(strut.centers[:, 0]) > 0) or np.all(np.diff(strut.centers[:, 0]) < 0)
    empty = MedialAxis(centers=np.zeros((0, 3)), radii=np.zeros(0),
                       feature_points=np.zeros((0, 2, 3)), source_index=np.zeros(0, np.int64),
                       faces=np.zeros((0, 3), np.int64), labels=np.zeros(0, np.int8))
    assert decompose(empty).sheets == ()
