"""``to2cad`` in-process: argument parsing, the exit-code contract (0 / 2 / 1), the
warnings and the summary a run prints."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from cli import warmup
from cli.main import build_parser, main
from jobs.params import JobParams
from tests.integration.samples import bad_inputs, binary_stl, box_stl, box_triangles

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


def _subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    found = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                found += _subparsers(child)
    return found


def test_every_option_says_its_default_and_the_ranges_are_the_apis() -> None:
    undocumented = []
    for parser in _subparsers(build_parser()):
        text = parser.format_help()
        for action in parser._actions:
            if not action.option_strings or action.help == argparse.SUPPRESS:
                continue
            if not action.help:
                undocumented.append(f"{parser.prog} {action.option_strings[0]}: no help")
            elif not (action.required or action.nargs == 0 or "default" in action.help
                      or f"(default: {action.default})" in " ".join(text.split())):
                undocumented.append(f"{parser.prog} {action.option_strings[0]}: no default")
    assert undocumented == []
    help_text = " ".join(build_parser()._subparsers._group_actions[0]  # type: ignore[union-attr]
                         .choices["reconstruct"].format_help().split())
    low, high = (JobParams.model_fields["target_faces"].metadata[i] for i in (1, 2))
    assert f"{low.ge:,} to {high.le:,} (default: 3000)" in help_text


FIELDS = {"--target-faces": ("target_faces", int), "--thickness-scale": ("thickness_scale", float),
          "--fea-element-size-mm": ("fea_element_size_mm", float)}


@pytest.mark.parametrize(("option", "value"), [("--target-faces", "5"),
                                               ("--thickness-scale", "11"),
                                               ("--fea-element-size-mm", "0"),
                                               ("--thickness-scale", "nan")])
def test_out_of_range_options_exit_2_naming_the_range(option: str, value: str,
                                                      capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as info:
        main(["reconstruct", "x.stl", "--out", "o", option, value])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"to2cad reconstruct: error: argument {option}: ") and value in err
    field, kind = FIELDS[option]
    with pytest.raises(ValueError):  # the API's schema refuses it too
        JobParams.model_validate({field: kind(value)})


def test_success_warns_as_it_goes_and_ends_with_a_summary(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    # the box and a 0.1 mm cube far away: an island the ingest stage drops with a warning
    island = box_triangles(0.1, 0.1, 0.1) + 100.0
    model = tmp_path / "box.stl"
    model.write_bytes(binary_stl(np.concatenate([box_triangles(), island])))
    out = tmp_path / "out"
    monkeypatch.setattr(warmup, "_cache_dir", lambda: tmp_path / "cache")  # a cold install
    assert main(["reconstruct", str(model), "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    # the first run says it compiles the kernels, before it does
    assert f"to2cad: {warmup.ANNOUNCEMENT}" in captured.err
    assert warmup.kernels_warm(tmp_path / "cache")
    assert {p.name for p in out.iterdir()} == EXPECTED | {"state"}
    assert {p.name for p in (out / "state").iterdir()} == {"analysis.npz", "params.json"}
    report = json.loads((out / "report.json").read_text())
    assert report["valid_solid"] is True
    assert (out / "model.step").read_bytes().startswith(b"ISO-10303-21")
    # every warning of report.json on stderr, each once, the ingest one before the
    # progress bar reached the reconstruct stage
    warned = [line.split("to2cad: warning: ", 1)[1]
              for line in captured.err.replace("\r", "\n").splitlines()
              if "to2cad: warning: " in line]
    assert sorted(warned) == sorted(report["warnings"]) and len(warned) >= 1
    assert captured.err.index("to2cad: warning: dropped 1 island") < \
        captured.err.index("reconstruct")
    # --json: stdout is one JSON object, the summary; stderr ends with its line
    summary = json.loads(captured.out)
    assert summary["ok"] is True and summary["islands_dropped"] == 1
    assert summary["islands_dropped_mm3"] == pytest.approx(0.001, rel=1e-3)  # float32 STL
    assert summary["edit_check"] is report["edit_check"]["passed"] is True
    assert (summary["strategy"], summary["n_faces"], summary["valid_solid"]) == (
        report["strategy"], report["n_faces"], True)
    assert summary["p95_pct_diag"] == report["distance"]["p95_pct_diag"]
    assert summary["warnings"] == report["warnings"] and summary["seconds"] > 0
    assert {Path(p).name for p in summary["outputs"]} == EXPECTED
    last = captured.err.strip().splitlines()[-1]
    assert last.startswith("to2cad: done in ") and f"{report['n_faces']} faces" in last
    assert "1 island dropped (0.001 mm³)" in last and f"{len(report['warnings'])} warning" in last
    assert "edit check passed" in last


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
    assert "input_not_found" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["reconstruct", "x.stl", "--out", "o", "--strategy", "magic"])
    assert info.value.code == 2


def _obj(triangles: np.ndarray) -> bytes:
    lines = [f"v {x} {y} {z}" for x, y, z in triangles.reshape(-1, 3)]
    lines += [f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}" for i in range(len(triangles))]
    return ("\n".join(lines) + "\n").encode()


@pytest.mark.parametrize("case", ["flat", "degenerate", "flat_obj"])
def test_a_mesh_without_volume_is_refused_before_the_pipeline(
        tmp_path: Path, capsys: pytest.CaptureFixture, case: str) -> None:
    box = box_triangles()
    if case.startswith("flat"):  # a closed-looking soup, every triangle in z = 0
        box[:, :, 2] = 0.0
    else:  # every triangle collapsed onto a line
        box[:, :, 1:] = 0.0
    model = tmp_path / ("bad.obj" if case.endswith("obj") else "bad.stl")
    model.write_bytes(_obj(box) if case.endswith("obj") else binary_stl(box))
    assert main(["reconstruct", str(model), "--out", str(tmp_path / "o"), "-q", "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip().startswith("to2cad: error: degenerate_mesh: ")
    assert len(captured.err.strip().splitlines()) == 1
    assert json.loads(captured.out)["error"]["code"] == "degenerate_mesh"
    assert not (tmp_path / "o").exists()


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
