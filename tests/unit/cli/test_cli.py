"""``to2cad`` in-process: argument parsing and the exit-code contract (0 / 2 / 1)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli import warmup
from cli.main import build_parser, main
from tests.integration.samples import bad_inputs, box_stl

EXPECTED = {"model.step", "preview.glb", "mesh.msh", "mesh.inp", "mesh.bdf", "mesh.vtu",
            "report.json", "report.html", "skeleton.ply", "medial.npz"}
#: a cantilever load case for the 20 x 10 x 5 mm box of ``box_stl``: clamped at x = 0,
#: pulled down at x = 20
BOX_LOAD_CASE = {"supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 0.01, 11, 6]}}],
                 "loads": [{"region": {"box": [19.99, -1, -1, 21, 11, 6]},
                            "force_N": [0, 0, -100]}],
                 "material": {"E_MPa": 70000, "nu": 0.3}}


def test_parser_defaults() -> None:
    args = build_parser().parse_args(["reconstruct", "in.stl", "--out", "o"])
    assert (args.strategy, args.units, args.thickness_scale, args.target_faces) == (
        "auto", "mm", 1.0, 3000)
    assert build_parser().parse_args(["serve"]).port == 8000
    assert build_parser().parse_args(["worker", "-c", "2"]).concurrency == 2


def test_success_writes_every_artifact(tmp_path: Path, capsys: pytest.CaptureFixture,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    out = tmp_path / "out"
    monkeypatch.setattr(warmup, "_cache_dir", lambda: tmp_path / "cache")  # a cold install
    assert main(["reconstruct", str(model), "--out", str(out), "--quiet"]) == 0
    # the first run says it compiles the kernels, before it does
    assert f"to2cad: {warmup.ANNOUNCEMENT}" in capsys.readouterr().err
    assert warmup.kernels_warm(tmp_path / "cache")
    assert {p.name for p in out.iterdir()} == EXPECTED | {"state"}
    assert {p.name for p in (out / "state").iterdir()} == {"analysis.npz", "params.json"}
    assert json.loads((out / "report.json").read_text())["valid_solid"] is True
    assert (out / "model.step").read_bytes().startswith(b"ISO-10303-21")


@pytest.mark.parametrize("case", ["empty", "png", "nan"])
def test_invalid_input_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                             case: str) -> None:
    data, _, code = bad_inputs()[case]
    model = tmp_path / "bad.stl"
    model.write_bytes(data)
    assert main(["reconstruct", str(model), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and code in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "o").exists()


def test_missing_file_and_bad_option_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["reconstruct", str(tmp_path / "nope.stl"), "--out", str(tmp_path)]) == 2
    assert main(["reconstruct", str(tmp_path / "nope.stl"), "--out", str(tmp_path),
                 "--target-faces", "1"]) == 2
    assert "invalid_params" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["reconstruct", "x.stl", "--out", "o", "--strategy", "magic"])
    assert info.value.code == 2


def test_load_case_end_to_end(tmp_path: Path) -> None:
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    case = tmp_path / "case.json"
    case.write_text(json.dumps(BOX_LOAD_CASE))
    out = tmp_path / "out"
    assert main(["reconstruct", str(model), "--out", str(out), "-q",
                 "--load-case", str(case)]) == 0
    stiffness = json.loads((out / "report.json").read_text())["stiffness"]
    assert stiffness["status"] == "ok"
    assert stiffness["proposal"]["strain_energy_J"] > 0
    assert stiffness["energy_ratio"] is not None and stiffness["energy_volume_ratio"] is not None
    inp = (out / "mesh.inp").read_text()
    assert "*SURFACE, NAME=support_1, TYPE=ELEMENT" in inp and "NSET=load_1" in inp
    assert (out / "report.html").read_bytes().startswith(b"<!DOCTYPE html>")


def test_bad_load_case_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    case = tmp_path / "case.json"
    case.write_text('{"supports": []}')
    assert main(["reconstruct", str(model), "--out", str(tmp_path / "o"), "-q",
                 "--load-case", str(case)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid_load_case" in err[0]
