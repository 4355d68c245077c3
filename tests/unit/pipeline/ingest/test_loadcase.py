"""Load-case JSON: the corpus schema, case selection, and InvalidInput codes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InvalidInput
from pipeline.ingest.loadcase import parse_load_case
from pipeline.params import ReconstructParams
from pipeline.run import JobInputs, run_pipeline

DATA = Path(__file__).resolve().parents[3] / "data"
GOOD = {"supports": [{"type": "fixed", "region": {"box": [0, 0, 0, 1, 1, 1]}}],
        "loads": [{"region": {"box": [9, 0, 0, 10, 1, 1], "surface": "top (+z facing)"},
                   "force_N": [0, 0, -5]}],
        "material": {"E_MPa": 1000, "nu": 0.3}}


def dumps(d) -> bytes:
    return json.dumps(d).encode()


def test_single_case():
    case = parse_load_case(dumps(GOOD))
    assert len(case.supports) == 1 and case.load_sets[0].loads[0].force_N == (0, 0, -5)
    assert case.load_sets[0].loads[0].region.facing == (0.0, 0.0, 1.0)
    assert case.material.E_MPa == 1000


def test_knuckle_copy_has_three_load_sets():
    case = parse_load_case((DATA / "sktopt_steering_knuckle_load_case.json").read_bytes())
    assert [s.loads[0].force_N for s in case.load_sets] == [
        (0, 0, 6000), (-3000, 0, 0), (0, 2500, 0)]
    cyl = case.supports[0].region.cylinder
    assert cyl is not None and cyl.axis_dir == (0.0, 0.0, 1.0)


def test_whole_file_picked_by_model_filename_or_name():
    doc = {"schema": {}, "cases": [dict(GOOD, case="a", files={"stl": "a.stl"}),
                                   dict(GOOD, case="b", material={"E_MPa": 7, "nu": 0.2})]}
    assert parse_load_case(dumps(doc), model_filename="dir/a.stl").name == "a"
    assert parse_load_case(dumps(doc), case_name="b").material.E_MPa == 7
    with pytest.raises(InvalidInput) as info:
        parse_load_case(dumps(doc), model_filename="c.stl")
    assert info.value.code == "load_case_not_found" and "'c'" in info.value.message


def test_region_cylinder_contains():
    region = dict(GOOD["supports"][0]["region"], box=[-10, -10, 0, 10, 10, 5],
                  cylinder={"axis_point": [0, 0, 0], "axis_dir": [0, 0, 2],
                            "r_min": 3, "r_max": 5})
    case = parse_load_case(dumps(dict(GOOD, supports=[{"region": region}])))
    pts = np.array([[4, 0, 1], [2, 0, 1], [0, 6, 1], [4, 0, 6]])
    assert case.supports[0].region.contains(pts).tolist() == [True, False, False, False]


@pytest.mark.parametrize("raw,fragment", [
    (b"[1", "not valid JSON"),
    (b"\xff\xfe", "not valid JSON"),
    (b"[]", "JSON object"),
    (dumps({k: v for k, v in GOOD.items() if k != "material"}), "material"),
    (dumps(dict(GOOD, supports=[])), "supports"),
    (dumps(dict(GOOD, loads=[{"region": {"box": [0, 0, 0]}, "force_N": [0, 0, 1]}])), "box"),
    (dumps(dict(GOOD, loads=[{"region": {"box": [1, 0, 0, 0, 1, 1]}, "force_N": [0, 0, 1]}])),
     "min <= max"),
    (dumps(dict(GOOD, loads=[{"region": {"box": [0, 0, 0, 1, 1, 1]}, "force_n": [0, 0, 1]}])),
     "force_N"),
    (dumps(dict(GOOD, loads=[{"region": {"box": [0, 0, 0, 1, 1, 1], "surface": "sideways"},
                              "force_N": [0, 0, 1]}])), "direction"),
    (dumps(dict(GOOD, material={"E_MPa": -1, "nu": 0.3})), "E_MPa"),
    (dumps(dict(GOOD, material={"E_MPa": 1, "nu": 0.5})), "nu"),
    (dumps(dict(GOOD, supports=[{"type": "pinned", "region": {"box": [0, 0, 0, 1, 1, 1]}}])),
     "fixed"),
    (dumps({"cases": []}), "cases"),
])
def test_bad_load_case_codes(raw, fragment):
    with pytest.raises(InvalidInput) as info:
        parse_load_case(raw)
    assert info.value.code == "invalid_load_case" and fragment in info.value.message


def test_run_pipeline_refuses_a_bad_load_case_before_any_work(box_stl):
    calls = []
    with pytest.raises(InvalidInput) as info:
        run_pipeline(JobInputs(model=box_stl, load_case=b'{"loads": []}'), ReconstructParams(),
                     on_progress=lambda s, f: calls.append(s))
    assert info.value.code == "invalid_load_case" and calls == []


def test_widened_grows_every_region_and_keeps_the_rest() -> None:
    from pipeline.ingest.loadcase import (
        CylinderShell,
        Load,
        LoadCase,
        LoadSet,
        Material,
        Region,
        Support,
    )

    ring = Region((2.0, 2.0, -0.5, 22.0, 22.0, 0.5),
                  CylinderShell((12.0, 12.0, 0.0), (0.0, 0.0, 1.0), 4.5, 10.0), (0.0, 0.0, -1.0))
    face = Region((55.5, 30.0, 39.5, 63.5, 38.0, 40.5))
    case = LoadCase("c", (Support(ring),), (LoadSet("LC1", (Load(face, (0.0, 800.0, 0.0)),)),),
                    Material(70000.0, 0.33))
    wide = case.widened(0.75)
    support, load = wide.supports[0].region, wide.load_sets[0].loads[0]
    assert support.box == (1.25, 1.25, -1.25, 22.75, 22.75, 1.25)
    assert support.cylinder is not None
    assert (support.cylinder.r_min, support.cylinder.r_max) == (3.75, 10.75)
    assert support.facing == (0.0, 0.0, -1.0) and load.force_N == (0.0, 800.0, 0.0)
    assert load.region.box == (54.75, 29.25, 38.75, 64.25, 38.75, 41.25)
    # a face moved 0.6 mm up out of the thin box is inside the widened one
    moved = np.array([[60.0, 34.0, 41.1]])
    assert not face.contains(moved)[0] and load.region.contains(moved)[0]
    assert case.widened(0.0) == case
