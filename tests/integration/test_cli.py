"""``to2cad reconstruct`` as a subprocess: outputs and exit codes 0 / 2 / 1, bad input
refused before the pipeline's heavy modules load, ``--version``."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from tests.integration.conftest import TIMINGS, TO2CAD, service_env
from tests.integration.samples import (
    bad_inputs,
    binary_stl,
    box_stl,
    box_triangles,
    tetrahedron_stl,
)

pytestmark = pytest.mark.integration
EXPECTED = {"model.step", "preview.glb", "mesh.msh", "mesh.inp", "mesh.bdf", "mesh.vtu",
            "report.json", "report.html", "skeleton.ply", "medial.npz"}


#: what a bad input must be refused without: the stages' numba, OCC and SciPy
HEAVY_MODULES = ("numba", "OCP", "scipy", "gmsh", "pymeshlab", "trimesh", "pipeline.run")


def _run(tmp_path: Path, *args: str, python_flags: tuple[str, ...] = (),
         **settings: str) -> subprocess.CompletedProcess[str]:
    env = service_env(data_dir=str(tmp_path / "unused-data"), **settings)
    command = [sys.executable, *python_flags, *TO2CAD[1:], "reconstruct", *args]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)


def test_success_exit_0_writes_the_contract_outputs(tmp_path: Path, knuckle_stl: Path) -> None:
    import time

    out = tmp_path / "out"
    t0 = time.perf_counter()
    proc = _run(tmp_path, str(knuckle_stl), "--out", str(out), "--strategy", "faceted")
    wall_s = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert {p.name for p in out.iterdir()} == EXPECTED | {"state"}  # state: for variants
    assert (out / "model.step").read_bytes().startswith(b"ISO-10303-21")
    report = json.loads((out / "report.json").read_text())
    assert report["valid_solid"] is True
    assert "reconstruct" in proc.stderr  # the progress bar names the stages
    summary = proc.stderr.strip().splitlines()[-1]  # the run ends with its summary line
    assert summary.startswith("to2cad: done in ") and "faceted, " in summary
    assert f"{report['n_faces']} faces, valid solid" in summary
    assert str(out / "model.step") in proc.stdout.splitlines()  # stdout: the files
    TIMINGS.append(f"CLI reconstruct {knuckle_stl.name}: {wall_s:.1f} s wall, exit 0")


def _flat_box() -> bytes:
    flat = box_triangles()
    flat[:, :, 2] = 0.0
    return binary_stl(flat)


#: case -> (file bytes or None for a path that does not exist, settings, error code,
#: a text the error line must hold)
REFUSED = {
    **{case: (bad_inputs()[case][0], {}, bad_inputs()[case][2], "")
       for case in ("truncated", "png", "zero_triangles")},
    "missing": (None, {}, "input_not_found", "does not exist"),
    "flat": (_flat_box(), {}, "degenerate_mesh", "no volume"),
    # the API's limit, from the same setting: the box has 12 triangles
    "over_the_limit": (box_stl(), {"max_triangles": "10"}, "too_many_triangles",
                       "the limit is 10"),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_invalid_input_exit_2_one_line_before_the_heavy_imports(tmp_path: Path,
                                                                 case: str) -> None:
    data, settings, code, text = REFUSED[case]
    model = tmp_path / "bad.stl"
    if data is not None:
        model.write_bytes(data)
    proc = _run(tmp_path, str(model), "--out", str(tmp_path / "out"), "-q", "--json",
                python_flags=("-X", "importtime"), **settings)
    assert proc.returncode == 2
    imported = {line.rsplit("|", 1)[1].strip() for line in proc.stderr.splitlines()
                if line.startswith("import time:")}
    assert "pipeline.ingest.screen" in imported or case == "missing"  # the report is real
    assert imported.isdisjoint(HEAVY_MODULES), imported & set(HEAVY_MODULES)
    lines = [line for line in proc.stderr.strip().splitlines()
             if not line.startswith("import time:")]
    assert len(lines) == 1 and lines[0].startswith(f"to2cad: error: {code}: ")
    assert text in lines[0] and "Traceback" not in proc.stderr
    assert json.loads(proc.stdout)["error"]["code"] == code  # --json: for scripts
    assert not (tmp_path / "out").exists()


def test_version_is_the_installed_distributions(tmp_path: Path) -> None:
    proc = subprocess.run([*TO2CAD, "--version"], capture_output=True, text=True, timeout=60,
                          env=service_env(), cwd=tmp_path)
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"to2cad {metadata.version('to2cad')}"


def test_other_failure_exit_1(tmp_path: Path) -> None:
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("a file where the output folder should go")
    proc = _run(tmp_path, str(model), "--out", str(blocker / "out"), "-q")
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "cannot write outputs" in proc.stderr and "Traceback" not in proc.stderr


def _timed_run(tmp_path: Path, *args: str) -> tuple[subprocess.CompletedProcess[str], float,
                                                     float]:
    """``_run`` and the (CPU, wall) seconds it took (the process and its children)."""
    import resource
    import time

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = _run(tmp_path, *args)
    wall_s = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return proc, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), wall_s


@pytest.mark.parametrize("strategy", ["auto", "analytical"])
def test_tetrahedron_ends_within_a_minute(tmp_path: Path, strategy: str) -> None:
    # Issue 17 (F5): this 284-byte input hung `auto` at "reconstruct: analytical build
    # sheet" for more than 13 minutes. `auto` now builds it faceted at once (a polyhedron
    # of 4 planar faces: its faceted solid is exact; polygonal had spent 45 CPU-s on it),
    # so the analytical strategy that hung is run on its own too. The minute is CPU time
    # (the process and its gmsh children), not wall time: that is the machine's load.
    model = tmp_path / "tet.stl"
    model.write_bytes(tetrahedron_stl())
    assert model.stat().st_size == 284
    out = tmp_path / "out"
    proc, cpu_s, wall_s = _timed_run(tmp_path, str(model), "--out", str(out), "-q",
                                     "--strategy", strategy)
    assert proc.returncode in (0, 1), proc.stderr[-3000:]  # succeeded, or failed cleanly
    assert "Traceback" not in proc.stderr
    assert cpu_s < 60.0, f"the tetrahedron took {cpu_s:.0f} s CPU, {wall_s:.0f} s wall"
    if strategy == "auto":
        assert proc.returncode == 0, proc.stderr[-3000:]
        report = json.loads((out / "report.json").read_text())
        assert report["valid_solid"] is True and report["n_faces"] == 4
        assert [a["strategy"] for a in report["attempts"]] == ["faceted"]
        assert abs(report["volume_deviation_pct"]) < 1e-6
    TIMINGS.append(f"CLI reconstruct ({strategy}) of the 284-byte tetrahedron: {wall_s:.1f} s "
                   f"wall, {cpu_s:.1f} s CPU, exit {proc.returncode}")


def test_stage_that_stops_reporting_ends_the_cli_with_exit_1(tmp_path: Path) -> None:
    # The hang (tests/integration/faultinject) sleeps in "prepare" without reporting;
    # the stage budget's timer (faulthandler: a C thread) ends the process.
    import os
    import time

    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    flag = tmp_path / "hang-flag"
    flag.touch()
    env = service_env(data_dir=str(tmp_path / "unused-data"),
                      stage_timeouts_s='{"prepare": 3}')
    env.update(FAULT_HANG_AT="prepare", FAULT_HANG_FLAG=str(flag),
               PYTHONPATH=os.pathsep.join([str(Path(__file__).parent / "faultinject"),
                                           env.get("PYTHONPATH", "")]))
    t0 = time.perf_counter()
    proc = subprocess.run([*TO2CAD, "reconstruct", str(model), "--out", str(tmp_path / "out"),
                           "-q", "--strategy", "faceted"], env=env, capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    wall_s = time.perf_counter() - t0
    assert not flag.exists()  # the hang was reached
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Timeout (0:00:03)!" in proc.stderr and "faultinject" in proc.stderr
    assert not (tmp_path / "out" / "model.step").exists()
    TIMINGS.append(f"CLI with a stage silent past its 3 s budget: exit 1 after {wall_s:.1f} s")
