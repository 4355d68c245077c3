"""Benchmark strategy=polygonal over a corpus of TO results.

Per case (each in its own subprocess): the time of every stage (ingest, prepare,
medial, and the polygonal sub-steps quad remesh / limit points / layout /
patches / sew / judge), faces before and after patch merging, p95 two-sided
deviation (% of the bbox diagonal), volume deviation, validity. Then one whole
job (``run_pipeline``, strategy=polygonal: STEP + GLB + linear FEA + report) on
the largest case, with report.json's ``stages``.

Usage::

    python bench/bench_polygonal.py [CORPUS] [--out docs/benchmarks.md] [--no-e2e]

CORPUS defaults to ``../shared/corpus`` relative to the repository. The table is
written between ``<!-- bench:polygonal -->`` and ``<!-- /bench:polygonal -->``;
raw JSON goes to ``bench/results/polygonal-<timestamp>.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import put_section, require_inputs  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CORPUS = REPO.parent / "shared" / "corpus"
AUXILIARY_SUFFIXES = ("_design_space.stl", "_non_design.stl")
BEGIN, END = "<!-- bench:polygonal -->", "<!-- /bench:polygonal -->"
METHOD = (
    "Route (pipeline/polygonal): QuadriFlow pure quads on the welded MAT surface, quad edge = "
    "20th percentile of the medial radii (up to 3 QuadriFlow seeds per shell, each asking 1.5x "
    "the quads, until one keeps the shell's Euler characteristic) → one Catmull-Clark step "
    "with every sample projected back onto the surface → rectangular patch layout (greedy "
    "rectangles from the regular regions, then whole-side merges; T-junctions allowed, max 24 "
    "quads a side) → one tensor-product B-spline per patch with a C0 knot line per quad, so "
    "neighbours share boundaries exactly, edges split at corners and irregular vertices → "
    "sewn per shell (again at 0.1x the quad size where 0.02x left free edges; still open: the "
    "attempt fails before the judge) → solid → Judge (STEP without p-curves). 'faces before "
    "merge' = quads (one patch per quad); 'attempts' = retry-loop rounds (quads x0.7 after a "
    "failed gate). Wall times under a load average of 5-8 from other engineers' jobs on 2 "
    "cores.")


def run_case(path: Path) -> dict:
    """Stages of one case in this process; the JSON-ready row."""
    from pipeline.ingest.stage import ingest
    from pipeline.medial.stage import run_medial
    from pipeline.params import ReconstructParams, Strategy
    from pipeline.prepare import prepare
    from pipeline.reconstruct.contract import ReconstructInputs
    from pipeline.reconstruct.gates import Judge
    from pipeline.reconstruct.polygonal.build import polygonal

    params = ReconstructParams(strategy=Strategy.POLYGONAL)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    ingested = ingest(path.read_bytes(), path.name, params)
    seconds["ingest"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    prepared = prepare(ingested.mesh, params.target_faces)
    seconds["prepare"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    medial = run_medial(prepared.reference, params.mat_method)
    seconds["medial"] = time.perf_counter() - t0
    inputs = ReconstructInputs(mesh=prepared.mesh, bodies=prepared.bodies,
                               reference=prepared.reference, params=params,
                               medial=medial.axis, mat_surface=medial.surface)
    judge = Judge(prepared.reference, len(prepared.bodies))
    t0 = time.perf_counter()
    result = polygonal(inputs, judge, lambda step, fraction: None)
    judged, report = result.judged, result.as_dict()
    seconds["polygonal"] = time.perf_counter() - t0
    last = report["attempts"][-1]
    volume = next((g.value for g in judged.gates if g.name == "volume_deviation_pct"), None)
    return {
        "case": path.stem, "triangles": ingested.mesh.n_faces,
        "seconds": seconds, "steps": last.get("seconds_by_step", {}),
        "judge_seconds": judged.seconds, "n_attempts": len(report["attempts"]),
        "faces_before": report["n_faces_before_merge"],
        "faces_after": judged.check.n_faces,
        "p95_pct_diag": judged.distance.get("p95_pct_diag"),
        "volume_dev_pct": volume, "valid": judged.check.valid,
        "closed": judged.check.closed, "passed": judged.passed,
        "failed_gates": judged.failed_gates, "step_bytes": len(judged.step),
    }


def run_e2e(path: Path) -> dict:
    """One whole job through run_pipeline with strategy=polygonal."""
    from pipeline.params import ReconstructParams, Strategy
    from pipeline.run import JobInputs, run_pipeline

    t0 = time.perf_counter()
    out = run_pipeline(JobInputs(model=path.read_bytes(), model_filename=path.name),
                       ReconstructParams(strategy=Strategy.POLYGONAL))
    total = time.perf_counter() - t0
    r = out.report
    inner = [a for a in r.get("reconstruction", {}).get("attempts", r.get("attempts", []))
             if isinstance(a, dict)]
    attempts = [{"params": a.get("params"), "seconds": a.get("seconds"),
                 "failed": [g["name"] for g in a.get("gates", []) if not g["passed"]],
                 "error": a.get("error")}
                for outer in inner for a in outer.get("attempts", [])]
    return {"case": path.stem, "seconds": total, "strategy": r.get("strategy"),
            "n_faces": r.get("n_faces"), "stages": r.get("stages"),
            "polygonal_attempts": attempts}


def _in_subprocess(mode: str, path: Path) -> dict:
    cmd = [sys.executable, __file__, f"--{mode}-one", str(path)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return {"case": path.stem, "error": (proc.stderr or proc.stdout)[-600:]}


def _table(rows: list[dict], e2e: dict | None) -> str:
    head = ("| case | tris | faces before merge | faces after | p95 %diag | vol dev % | valid "
            "| gates | attempts | ingest+prepare+medial s | quad remesh s | limit pts s "
            "| layout s | patches s | sew s | judge s | polygonal s |\n|" + "---|" * 17 + "\n")
    lines = []
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | error: {r['error'][-120:]!r} |" + " |" * 15)
            continue
        s, st = r["seconds"], r["steps"]
        pre = s["ingest"] + s["prepare"] + s["medial"]
        gates = "all pass" if r["passed"] else "failed: " + ", ".join(r["failed_gates"])
        lines.append(
            f"| {r['case']} | {r['triangles']} | {r['faces_before']} | {r['faces_after']} "
            f"| {r['p95_pct_diag']:.3f} | {r['volume_dev_pct']:+.2f} | {r['valid']} | {gates} "
            f"| {r['n_attempts']} | {pre:.1f} | {st.get('quad_remesh', 0):.1f} "
            f"| {st.get('limit_points', 0):.1f} | {st.get('layout', 0):.2f} "
            f"| {st.get('patches', 0):.1f} | {st.get('sew', 0):.1f} | {r['judge_seconds']:.1f} "
            f"| {s['polygonal']:.1f} |")
    ok = [r["faces_after"] for r in rows if "error" not in r and r["valid"] and r["closed"]]
    text = head + "\n".join(lines) + "\n\n"
    if ok:
        text += (f"Median face count over the {len(ok)} valid closed solids: "
                 f"{statistics.median(ok):g} (faces before merging = one patch per quad).\n\n")
    if e2e:
        if "error" in e2e:
            text += f"End-to-end job on {e2e['case']}: error {e2e['error'][-300:]!r}\n"
        else:
            stages = ", ".join(f"{k} {v['seconds']:.1f} s"
                               for k, v in (e2e["stages"] or {}).items())
            text += (f"End-to-end job (run_pipeline, strategy=polygonal: STEP + GLB + linear "
                     f"FEA + report) on {e2e['case']}: {e2e['seconds']:.1f} s (target <= 60 s), "
                     f"{e2e['n_faces']} faces; stages: {stages}.\n")
    return text


def _write(out: Path, body: str) -> None:
    stamp = dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    put_section(out, BEGIN, END,
                f"## Polygonal strategy (bench/bench_polygonal.py, {stamp}, "
                f"{platform.machine()}, 2 shared cores: times are upper bounds)\n\n{METHOD}\n\n"
                f"{body}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", nargs="?", type=Path, default=DEFAULT_CORPUS)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    ap.add_argument("--no-e2e", action="store_true")
    ap.add_argument("--from-json", type=Path, help="rewrite the section from a results JSON")
    ap.add_argument("--case-one", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--e2e-one", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case_one:
        print(json.dumps(run_case(args.case_one)))
        return 0
    if args.e2e_one:
        print(json.dumps(run_e2e(args.e2e_one)))
        return 0
    if args.from_json:
        require_inputs(ap, [args.from_json])
        data = json.loads(args.from_json.read_text())
        _write(args.out, _table(data["cases"], data.get("e2e")))
        return 0
    cases = sorted(p for p in args.corpus.glob("*.stl") if not p.name.endswith(AUXILIARY_SUFFIXES))
    require_inputs(ap, [args.corpus], cases)
    rows = []
    for path in cases:
        rows.append(_in_subprocess("case", path))
        print(json.dumps(rows[-1]), flush=True)
    e2e = None
    if not args.no_e2e and cases:
        largest = max(cases, key=lambda p: p.stat().st_size)
        e2e = _in_subprocess("e2e", largest)
        print(json.dumps(e2e), flush=True)
    results = REPO / "bench" / "results"
    results.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now().strftime("%Y%m%dT%H%M%S")
    (results / f"polygonal-{stamp}.json").write_text(json.dumps({"cases": rows, "e2e": e2e},
                                                                 indent=1))
    _write(args.out, _table(rows, e2e))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
