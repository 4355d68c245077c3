"""``to2cad medial``: writes skeleton.ply + medial.json; exit codes 0 / 2 / 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli.main import build_parser, main
from pipeline.medial.axis import read_skeleton_ply
from tests.integration.samples import bad_inputs, box_stl


def test_parser_medial_defaults() -> None:
    args = build_parser().parse_args(["medial", "in.stl", "--out", "o"])
    assert (args.units, args.mat_method) == ("mm", "shrinking_ball")


def test_medial_writes_skeleton_and_summary(tmp_path: Path,
                                            capsys: pytest.CaptureFixture) -> None:
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    out = tmp_path / "out"
    assert main(["medial", str(model), "--out", str(out)]) == 0
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("to2cad: done in ") and " medial points, " in last
    assert {p.name for p in out.iterdir()} == {"skeleton.ply", "medial.json"}
    summary = json.loads((out / "medial.json").read_text())
    assert summary["n_points"] > 0 and summary["seconds_mat"] > 0
    assert set(summary["stages"]) == {"ingest", "prepare", "medial"}
    ply = read_skeleton_ply((out / "skeleton.ply").read_bytes())
    assert len(ply["radius"]) == summary["n_points"]
    assert f"{summary['n_points']} medial points" in last


@pytest.mark.parametrize("case", ["empty", "nan"])
def test_medial_invalid_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture,
                                      case: str) -> None:
    data, _, code = bad_inputs()[case]
    model = tmp_path / "bad.stl"
    model.write_bytes(data)
    assert main(["medial", str(model), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and code in err[0]
    assert not (tmp_path / "o").exists()
    assert main(["medial", str(tmp_path / "missing.stl"), "--out", str(tmp_path / "o")]) == 2


def test_medial_other_failure_exits_1(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture) -> None:
    import pipeline.run as module
    from pipeline.errors import ReconstructionFailed

    def boom(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise ReconstructionFailed("no luck")

    monkeypatch.setattr(module, "run_medial", boom)
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    assert main(["medial", str(model), "--out", str(tmp_path / "o")]) == 1
    assert "reconstruction_failed" in capsys.readouterr().err
