"""Benchmark variant jobs: a first job, then its ``thickness_scale`` variant, per case.

Per case (each in its own subprocess, first job and variant in the same process, so
the ratio is measured in one run): ``run_pipeline`` with the chosen strategy (and,
with ``--companions``, the case's design-space / non-design / load-case files), then
``run_variant`` from the first job's stored analysis (the bytes a worker keeps in
``state/analysis.npz``) with ``thickness_scale`` = S. Reported: both wall times and
their ratio, the stage seconds each ran, the winning strategies and face counts,
whether the variant reused the parent's quad layout, and the variant's volume change.

Usage::

    python bench/bench_variants.py [PATH ...] [--scale 1.25] [--strategy auto]
        [--companions] [--timeout 900] [--out docs/benchmarks.md] [--reports DIR]

PATH is a folder or single STL files (default ``../shared/corpus``). The table is
written between ``<!-- bench:variants -->`` and ``<!-- /bench:variants -->``; raw
JSON goes to ``bench/results/variants-<timestamp>.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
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
BEGIN, END = "<!-- bench:variants -->", "<!-- /bench:variants -->"


def run_case(stl: Path, strategy: str, scale: float, companions: bool,
             reports: Path | None = None) -> dict:
    """First job and its variant in this process; the JSON-ready row (with ``reports``,
    both report.json files are written there as ``<case>.first.json`` /
    ``<case>.variant.json``, to compare runs)."""
    from pipeline.analysis import analysis_from_bytes
    from pipeline.params import ReconstructParams, Strategy
    from pipeline.run import JobInputs, run_pipeline, run_variant

    inputs = JobInputs(model=stl.read_bytes(), model_filename=stl.name,
                       **(_companions(stl) if companions else {}))
    params = ReconstructParams(strategy=Strategy(strategy))
    t0 = time.perf_counter()
    first = run_pipeline(inputs, params)
    first_s = time.perf_counter() - t0
    assert first.state is not None
    t0 = time.perf_counter()
    analysis = analysis_from_bytes(first.state)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    variant = run_variant(analysis, inputs, ReconstructParams(strategy=Strategy(strategy),
                                                              thickness_scale=scale))
    variant_s = time.perf_counter() - t0
    a, b = dict(first.report), dict(variant.report)
    if reports is not None:
        reports.mkdir(parents=True, exist_ok=True)
        (reports / f"{stl.stem}.first.json").write_bytes(first.artifacts["report.json"])
        (reports / f"{stl.stem}.variant.json").write_bytes(variant.artifacts["report.json"])
    polygonal = [x for x in b.get("attempts", []) if x.get("strategy") == "polygonal"]
    tries = [inner for x in polygonal for inner in x.get("attempts", [])]
    reused = any(t.get("params", {}).get("quads") == "parent layout" for t in tries)
    # what each polygonal attempt started from, and whether it passed every gate
    quads = [f"{t.get('params', {}).get('quads')}"
             f" {'ok' if t.get('gates') and all(g['passed'] for g in t['gates']) else 'failed'}"
             for t in tries]
    scaling = b.get("thickness_scale", {})
    return {
        "case": stl.stem, "first_s": first_s, "variant_s": variant_s,
        "state_load_s": load_s, "state_bytes": len(first.state),
        "first_stages": {k: v["seconds"] for k, v in a["stages"].items()},
        "variant_stages": {k: v["seconds"] for k, v in b["stages"].items()},
        "first_steps": {k: v.get("steps", {}) for k, v in a["stages"].items()},
        "variant_steps": {k: v.get("steps", {}) for k, v in b["stages"].items()},
        "first_strategy": a.get("strategy"), "variant_strategy": b.get("strategy"),
        "first_faces": a.get("n_faces"), "variant_faces": b.get("n_faces"),
        "quad_layout_reused": reused, "has_quad_layout": analysis.quad_layout is not None,
        "variant_polygonal_attempts": quads, "variant_shape_method": scaling.get("method"),
        "variant_warnings": list(b.get("warnings", [])),
        "variant_valid": b.get("valid_solid"),
        "variant_volume_change_pct": scaling.get("volume_change_vs_input_pct"),
        "variant_p95_pct_diag": b.get("distance", {}).get("p95_pct_diag"),
    }


def _in_child(stl: Path, args: argparse.Namespace) -> dict:
    cmd = [sys.executable, __file__, "--child", str(stl), "--strategy", args.strategy,
           "--scale", str(args.scale), *(["--companions"] if args.companions else []),
           *(["--reports", str(args.reports)] if args.reports else [])]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout,
                              cwd=REPO, check=False)
    except subprocess.TimeoutExpired:
        return {"case": stl.stem, "error": f"timeout after {args.timeout:.0f} s"}
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
    return {"case": stl.stem, "error": last[:2000]}


def _table(rows: list[dict], scale: float) -> str:
    head = ("| case | first job s | variant s | ratio | stage-s ratio | first: strategy, faces "
            "| variant: strategy, faces | scaled shape | polygonal attempts "
            "| variant volume change % | variant p95 %diag |\n|" + "---|" * 11 + "\n")
    lines = []
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | error: {r['error'][:400]!r} |" + " |" * 9)
            continue
        stage_ratio = sum(r["variant_stages"].values()) / sum(r["first_stages"].values())
        change = r["variant_volume_change_pct"]
        p95 = r["variant_p95_pct_diag"]
        lines.append(
            f"| {r['case']} | {r['first_s']:.1f} | {r['variant_s']:.1f} "
            f"| {r['variant_s'] / r['first_s']:.2f} | {stage_ratio:.2f} "
            f"| {r['first_strategy']}, {r['first_faces']} "
            f"| {r['variant_strategy']}, {r['variant_faces']} "
            f"| {(r.get('variant_shape_method') or '').replace('_', ' ')} "
            f"| {' → '.join(r.get('variant_polygonal_attempts', []))} "
            f"| {'' if change is None else f'{change:+.1f}'} "
            f"| {'' if p95 is None else f'{p95:.3f}'} |")
    return (f"thickness_scale = {scale}; 'ratio' = variant wall / first-job wall in the same "
            "process; 'stage-s ratio' = the same for the sums of report.json's stage seconds; "
            "'scaled shape' = how the thicker shape was made (displacement along the medial "
            "spokes, or the union of the scaled balls where that folds); 'polygonal attempts' "
            "= what each polygonal attempt started from (the parent's quad layout or a new "
            "QuadriFlow run) and whether it passed every gate.\n\n" + head + "\n".join(lines)
            + "\n")


def _write(out: Path, body: str, args: argparse.Namespace) -> None:
    stamp = dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    put_section(out, BEGIN, END,
                f"## Variant jobs (bench/bench_variants.py, {stamp}, {platform.machine()}, "
                f"strategy={args.strategy}"
                f"{', with companion files' if args.companions else ''})\n\n{body}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", type=Path, default=[DEFAULT_CORPUS])
    ap.add_argument("--scale", type=float, default=1.25)
    ap.add_argument("--strategy", default="auto")
    ap.add_argument("--companions", action="store_true")
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    ap.add_argument("--reports", type=Path, default=None,
                    help="also write each case's two report.json files into this folder")
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_case(args.child, args.strategy, args.scale, args.companions,
                                  args.reports)))
        return 0
    files = _case_files(args.paths)
    require_inputs(ap, args.paths, files)
    rows = []
    for stl in files:
        rows.append(_in_child(stl, args))
        print(json.dumps(rows[-1]), flush=True)
    results = REPO / "bench" / "results"
    results.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    (results / f"variants-{stamp}.json").write_text(json.dumps(rows, indent=1))
    _write(args.out, _table(rows, args.scale), args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
