"""``to2cad variant DIR`` and ``to2cad reconstruct … --reuse DIR``: a thickness variant from
the analysis a first ``reconstruct`` left in ``DIR/state/``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli.main import main
from tests.integration.samples import box_stl


@pytest.fixture(scope="module")
def first(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("cli-variant")
    model = folder / "box.stl"
    model.write_bytes(box_stl())
    out = folder / "first"
    assert main(["reconstruct", str(model), "--out", str(out), "-q", "--strategy", "faceted",
                 "--target-faces", "400"]) == 0
    return model, out


def test_variant_thickens_from_the_stored_analysis(first: tuple[Path, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    _, out = first
    capsys.readouterr()
    variant = tmp_path / "thick"
    assert main(["variant", str(out), "--thickness-scale", "1.25", "--out", str(variant),
                 "-q"]) == 0
    report = json.loads((variant / "report.json").read_text())
    assert report["params"]["thickness_scale"] == 1.25
    assert report["params"]["target_faces"] == 400  # inherited
    assert list(report["stages"]) == ["reconstruct", "export", "verify"]
    assert report["thickness_scale"]["volume_change_vs_input_pct"] > 20
    assert str(variant / "model.step") in capsys.readouterr().out
    assert (variant / "state" / "analysis.npz").read_bytes() == \
        (out / "state" / "analysis.npz").read_bytes()  # variants chain


def test_reuse_refuses_another_model_or_analysis_options(first: tuple[Path, Path],
                                                         tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    model, out = first
    assert main(["reconstruct", str(model), "--reuse", str(out), "--out", str(tmp_path / "a"),
                 "-q", "--target-faces", "900"]) == 2
    assert "target_faces" in capsys.readouterr().err
    other = tmp_path / "other.stl"
    other.write_bytes(box_stl()[:-50] + b"\0" * 50)
    assert main(["reconstruct", str(other), "--reuse", str(out), "--out", str(tmp_path / "b"),
                 "-q", "--target-faces", "400"]) == 2
    assert "not the model" in capsys.readouterr().err
    assert main(["variant", str(tmp_path), "--out", str(tmp_path / "c"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid_state" in err[0]


def test_a_variant_that_changes_nothing_says_so_and_exits_2(first: tuple[Path, Path],
                                                            tmp_path: Path,
                                                            capsys: pytest.CaptureFixture) -> None:
    model, out = first
    for argv in (["variant", str(out)],  # no option at all
                 ["variant", str(out), "--thickness-scale", "1", "--strategy", "faceted"],
                 ["reconstruct", str(model), "--reuse", str(out), "--strategy", "faceted",
                  "--target-faces", "400"]):  # the stored run's own parameters
        assert main([*argv, "--out", str(tmp_path / "same"), "-q"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("to2cad: error: no_change: nothing to change")
        assert "--thickness-scale" in err[0] and "thickness_scale=1.0" in err[0]
        assert not (tmp_path / "same").exists()
