"""Benchmark the stiffness check (issue 16): the faceted ratio, the auto ratio with its
error bar, the tets, and the verify seconds, per corpus case with a load case; and the
P2 analysis' assembly / solve seconds at about 50k and 100k tets.

Per case (its own subprocess, one case at a time): ``run_pipeline`` with the faceted
strategy and the case's companion files (load case, design space, non-design), then
``run_variant`` of that job's stored analysis with strategy auto (it reuses the
proposal's analysis: same tet size, order and load case). Reported from report.json:
energy ratios with their uncertainty, both sides' tets and discretisation errors, the
verify stage's seconds and its steps.

``--speed``: a 60 x 40 x 30 mm box (and a 200 x 10 x 10 cantilever) filled by gmsh at
sizes that give about 50k and 100k tets, P2 analysis under a cantilever load: assembly,
solve seconds and iterations.

Usage::

    python bench/bench_stiffness.py [PATH ...] [--timeout 1200] [--speed]
        [--out docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_corpus import _case_files, _companions  # noqa: E402
from sections import put_section, require_inputs  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CORPUS = REPO.parent / "shared" / "corpus"
BEGIN, END = "<!-- bench:stiffness -->", "<!-- /bench:stiffness -->"
SPEED_BEGIN, SPEED_END = "<!-- bench:stiffness-speed -->", "<!-- /bench:stiffness-speed -->"


def _side(st: dict, name: str) -> dict:
    s = st.get(name) or {}
    return {"tets": (s.get("mesh") or {}).get("n_tets"),
            "tet_mm": (s.get("mesh") or {}).get("element_size_mm"),
            "error_pct": s.get("discretisation_error_pct"),
            "assembly_s": s.get("assembly_seconds"),
            "solve_s": (s.get("solver") or {}).get("seconds"),
            "iterations": (s.get("solver") or {}).get("iterations"),
            "seconds": s.get("seconds")}


def _stiffness_row(report: dict) -> dict:
    st = report.get("stiffness") or {}
    verify = report.get("stages", {}).get("verify", {})
    return {"status": st.get("status"), "reason": st.get("reason"),
            "strategy": report.get("strategy"), "ratio": st.get("energy_ratio"),
            "uncertainty": st.get("energy_ratio_uncertainty"),
            "error_pct": st.get("discretisation_error_pct"), "differs": st.get("differs"),
            "volume_ratio": st.get("volume_ratio"),
            "proposal": _side(st, "proposal"), "reconstruction": _side(st, "reconstruction"),
            "reused": (st.get("proposal") or {}).get("reused"),
            "asked_mm": (st.get("like_with_like") or {}).get("element_size_mm"),
            "verify_s": verify.get("seconds"), "verify_steps": verify.get("steps", {}),
            "min_sicn": (report.get("mesh_quality") or {}).get("min_sicn")}


def run_case(stl: Path) -> dict:
    """The case's faceted job and its auto variant; the faceted row is printed (one JSON
    line) as soon as it is known, so that a variant over the time limit leaves it."""
    from pipeline.analysis import analysis_from_bytes
    from pipeline.params import ReconstructParams, Strategy
    from pipeline.run import JobInputs, run_pipeline, run_variant

    inputs = JobInputs(model=stl.read_bytes(), model_filename=stl.name, **_companions(stl))
    t0 = time.perf_counter()
    first = run_pipeline(inputs, ReconstructParams(strategy=Strategy.FACETED))
    row: dict = {"case": stl.stem, "first_s": time.perf_counter() - t0,
                 "faceted": _stiffness_row(dict(first.report))}
    print(json.dumps(row), flush=True)
    assert first.state is not None
    t0 = time.perf_counter()
    auto = run_variant(analysis_from_bytes(first.state), inputs,
                       ReconstructParams(strategy=Strategy.AUTO))
    return {**row, "auto_s": time.perf_counter() - t0, "auto": _stiffness_row(dict(auto.report))}


def _in_child(stl: Path, timeout: float) -> dict:
    cmd = [sys.executable, __file__, "--child", str(stl)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO,
                              check=False)
        stdout, stderr, late = proc.stdout, proc.stderr, None
    except subprocess.TimeoutExpired as exc:
        stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        stderr, late = "", f"timeout after {timeout:.0f} s"
    for line in reversed(stdout.splitlines()):
        if line.startswith("{"):
            row = json.loads(line)
            if late is not None:
                row["auto_error"] = late
            return row
    last = late or (stderr.strip().splitlines() or ["(no output)"])[-1]
    return {"case": stl.stem, "error": last[:2000]}


def _ratio(r: dict) -> str:
    if r.get("ratio") is None:
        return f"— ({r.get('status')}: {(r.get('reason') or '')[:80]})"
    unc = r.get("uncertainty")
    return f"{r['ratio']:.3f}" + ("" if unc is None else f" ± {unc:.3f}")


def _fmt(value: float | None, spec: str) -> str:
    return "" if value is None else format(value, spec)


def _sizes(f: dict, a: dict) -> str:
    """The tet size both analyses were asked for, and each mesh's mean tet edge."""
    asked = (f.get("asked_mm") or {}).get("reconstruction")
    means = [f["proposal"].get("tet_mm"), f["reconstruction"].get("tet_mm"),
             (a.get("reconstruction") or {}).get("tet_mm")]
    return f"{_fmt(asked, '.2f')}; " + " / ".join(_fmt(m, ".2f") for m in means)


def _table(rows: list[dict]) -> str:
    head = ("| case | faceted ratio | proposal / faceted tets | errors % (prop., fac.) "
            "| auto strategy | auto ratio | auto tets | auto error % | differs "
            "| verify s first job (proposal mesh + solve, recon.) | verify s auto "
            "variant | min SICN (faceted, auto) | tet mm asked; mean prop. / fac. / auto "
            "| load after |\n|" + "---|" * 14 + "\n")
    lines = []
    for row in rows:
        if "error" in row:
            lines.append(f"| {row['case']} | error: {row['error'][:300]!r} |" + " |" * 11
                         + f" {_fmt(row.get('load_after'), '.1f')} |")
            continue
        f = row["faceted"]
        a = row.get("auto") or {"status": "error", "reason": row.get("auto_error"),
                                "reconstruction": {}}
        steps = f.get("verify_steps") or {}
        proposal_s = sum(v for k, v in steps.items() if k.startswith("proposal"))
        recon_s = sum(v for k, v in steps.items() if k.startswith("reconstruction"))
        lines.append(
            f"| {row['case']} | {_ratio(f)} "
            f"| {f['proposal']['tets']} / {f['reconstruction']['tets']} "
            f"| {_fmt(f['proposal']['error_pct'], '.1f')}, "
            f"{_fmt(f['reconstruction']['error_pct'], '.1f')} "
            f"| {a.get('strategy')} | {_ratio(a)} | {a['reconstruction'].get('tets')} "
            f"| {_fmt(a['reconstruction'].get('error_pct'), '.1f')} | {a.get('differs')} "
            f"| {_fmt(f.get('verify_s'), '.1f')} ({proposal_s:.1f} + {recon_s:.1f}) "
            f"| {_fmt(a.get('verify_s'), '.1f')}{'' if a.get('reused') else ' (not reused)'} "
            f"| {_fmt(f.get('min_sicn'), '.3f')}, {_fmt(a.get('min_sicn'), '.3f')} "
            f"| {_sizes(f, a)} | {_fmt(row.get('load_after'), '.1f')} |")
    return "\n".join([head.rstrip("\n"), *lines]) + "\n"


def speed_rows() -> list[dict]:
    """P2 analysis of gmsh-filled shapes at about 50k and 100k tets."""
    import numpy as np

    from pipeline.core.meshops import weld
    from pipeline.export.fea.surface import surface_tet_mesh
    from pipeline.ingest.loadcase import parse_load_case
    from pipeline.kernels.blas import blas_threads
    from pipeline.verify.extras import proposal_surface
    from pipeline.verify.stiffness import static_analysis

    sys.path.insert(0, str(REPO / "tests" / "unit" / "pipeline"))
    from pipeline_shapes import box_triangles

    rows = []
    # mean gmsh tet ~0.1 h³: 50k and 100k tets of each
    for size, h in (((60.0, 40.0, 30.0), 2.43), ((60.0, 40.0, 30.0), 1.93),
                    ((200.0, 10.0, 10.0), 1.59), ((200.0, 10.0, 10.0), 1.26)):
        case = parse_load_case(json.dumps({
            "supports": [{"region": {"box": [-1, -1, -1, 1e-6, 1e3, 1e3]}}],
            "loads": [{"region": {"box": [size[0] - 1e-6, -1, -1, 1e3, 1e3, 1e3]},
                       "force_N": [0, 0, -1000.0]}],
            "material": {"E_MPa": 70_000.0, "nu": 0.3}}).encode())
        t0 = time.perf_counter()
        surface = proposal_surface(weld(box_triangles(size)), h)  # edges split to ~h
        mesh = surface_tet_mesh(surface, element_size_mm=h)
        mesh_s = time.perf_counter() - t0
        cpu = time.process_time()
        with blas_threads(1):
            r = static_analysis(np.asarray(mesh.nodes), np.asarray(mesh.tets), case)
        cpu = time.process_time() - cpu
        rep = r.report
        rows.append({"shape": "x".join(f"{v:g}" for v in size), "h_mm": h,
                     "tets": rep["n_tets"], "unknowns": rep["n_dofs"], "mesh_s": mesh_s,
                     "assembly_s": rep["assembly_seconds"],
                     "solve_s": rep["solver"]["seconds"],
                     "iterations": rep["solver"].get("iterations"),
                     "total_s": rep["seconds"], "cpu_s": cpu,
                     "error_pct": rep["discretisation_error_pct"]})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _speed_table(rows: list[dict]) -> str:
    head = ("| shape (mm) | h mm | tets | P2 unknowns | gmsh s | assembly s | solve s "
            "(CG iterations) | static_analysis s | its CPU s | error estimate % |\n|"
            + "---|" * 10 + "\n")
    return head + "\n".join(
        f"| {r['shape']} | {r['h_mm']} | {r['tets']} | {r['unknowns']} | {r['mesh_s']:.1f} "
        f"| {r['assembly_s']:.1f} | {r['solve_s']:.1f} ({r['iterations']}) "
        f"| {r['total_s']:.1f} | {r['cpu_s']:.1f} | {r['error_pct']:.3f} |"
        for r in rows) + "\n"


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.1f} / {five:.1f} / {fifteen:.1f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", type=Path, default=[DEFAULT_CORPUS])
    ap.add_argument("--timeout", type=float, default=1200.0)
    ap.add_argument("--speed", action="store_true")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_case(args.child)))
        return 0
    stamp = dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    results = REPO / "bench" / "results"
    results.mkdir(parents=True, exist_ok=True)
    if args.speed:
        before = _load()
        rows = speed_rows()
        put_section(args.out, SPEED_BEGIN, SPEED_END,
                    f"### Stiffness check speed (bench/bench_stiffness.py --speed, {stamp}, "
                    f"{platform.machine()}, one thread; {before} before, {_load()} after)\n\n"
                    + _speed_table(rows))
        return 0
    files = [f for f in _case_files(args.paths) if "load_case" in _companions(f)]
    require_inputs(ap, args.paths, files)
    rows, loads = [], [_load()]
    for stl in files:
        rows.append(_in_child(stl, args.timeout))
        rows[-1]["load_after"] = os.getloadavg()[0]
        loads.append(_load())
        print(json.dumps(rows[-1]), flush=True)
    (results / f"stiffness-{dt.datetime.now():%Y%m%d-%H%M%S}.json").write_text(
        json.dumps(rows, indent=1))
    put_section(args.out, BEGIN, END,
                f"### Stiffness check per corpus case (bench/bench_stiffness.py, {stamp}, "
                f"{platform.machine()}, one case at a time; {loads[0]} at the start, "
                f"{loads[-1]} at the end)\n\n" + _table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
