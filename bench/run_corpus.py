"""Benchmark the pipeline over a corpus of TO results.

Each case runs in its own subprocess so that its peak resident memory is its
own. Results go to ``docs/benchmarks.md`` (one table per run, newest first)
and, as raw JSON, to ``bench/results/<timestamp>.json``.

Usage::

    python bench/run_corpus.py [PATH ...] [--strategy auto] [--companions]
                               [--out docs/benchmarks.md]

PATH is a folder (every ``*.stl`` in it except ``*_design_space.stl`` and
``*_non_design.stl``) or single files; the default is ``../shared/corpus``.
With ``--companions`` each case also gets the files that sit next to it:
``<case>_design_space.stl``, ``<case>_non_design.stl`` and the load cases
``cases.json`` (the case is picked by the model's file name).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
from sections import require_inputs  # noqa: E402

DEFAULT_CORPUS = REPO.parent / "shared" / "corpus"
AUXILIARY_SUFFIXES = ("_design_space.stl", "_non_design.stl")
MARKER_BEGIN = "<!-- bench:corpus -->"


def _case_files(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            files += sorted(
                p for p in path.glob("*.stl") if not p.name.endswith(AUXILIARY_SUFFIXES)
            )
        else:
            files.append(path)
    return files


def _companions(stl: Path) -> dict[str, bytes]:
    """The design-space / non-design meshes and load case stored next to ``stl``."""
    found = {}
    for role, path in (("design_space", stl.with_name(f"{stl.stem}_design_space.stl")),
                       ("non_design", stl.with_name(f"{stl.stem}_non_design.stl")),
                       ("load_case", stl.with_name("cases.json"))):
        if path.exists():
            found[role] = path.read_bytes()
    return found


def _attempts(report: dict) -> str:
    """'analytical: failed gates a, b (12 s); polygonal: passed (40 s: 31 + 9)' — why each
    strategy won or lost, its seconds and, for polygonal, each of its attempts' seconds."""
    parts = []
    for a in report.get("attempts", []):
        inner = [f"{x.get('seconds', 0):.0f}" for x in a.get("attempts", [])]
        took = f" ({a.get('seconds', 0):.0f} s{': ' + ' + '.join(inner) if inner else ''})"
        if a.get("passed"):
            parts.append(f"{a['strategy']}: passed{took}")
        elif a.get("error"):
            parts.append(f"{a['strategy']}: {str(a['error'])[:60]}{took}")
        else:
            failed = [g["name"] for g in a.get("gates", []) if not g.get("passed")]
            parts.append(f"{a['strategy']}: failed {', '.join(failed)}{took}")
    return "; ".join(parts)


def _run_one(stl: Path, strategy: str, companions: bool) -> dict:
    """Run one case in this process (called in the child) and return its figures."""
    from pipeline.params import ReconstructParams, Strategy
    from pipeline.run import JobInputs, run_pipeline

    extra = _companions(stl) if companions else {}
    started = time.perf_counter()
    output = run_pipeline(
        JobInputs(model=stl.read_bytes(), model_filename=stl.name, **extra),
        ReconstructParams(strategy=Strategy(strategy)),
    )
    wall_s = time.perf_counter() - started
    report = dict(output.report)
    return {
        "case": stl.stem,
        "input_bytes": stl.stat().st_size,
        "wall_s": wall_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "stages": {k: v["seconds"] for k, v in report.get("stages", {}).items()},
        "strategy": report.get("strategy"),
        "valid_solid": report.get("valid_solid"),
        "n_faces": report.get("n_faces"),
        "volume_deviation_pct": report.get("volume_deviation_pct"),
        "p95_mm": report.get("distance", {}).get("p95_mm"),
        "p95_pct_diag": report.get("distance", {}).get("p95_pct_diag"),
        "artifact_bytes": {name: len(data) for name, data in output.artifacts.items()},
        "companions": sorted(extra),
        "n_primitives": len(report.get("ideal_geometry", {}).get("primitives", [])),
        "attempts": _attempts(report),
    }


def _run_in_child(stl: Path, strategy: str, timeout_s: float, companions: bool) -> dict:
    cmd = [sys.executable, __file__, "--child", str(stl), "--strategy", strategy,
           *(["--companions"] if companions else [])]
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout_s, cwd=REPO, check=False
        )
    except subprocess.TimeoutExpired:
        return {"case": stl.stem, "error": f"timeout after {timeout_s:.0f} s"}
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"case": stl.stem, "error": last[:200]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _fmt(value: object, spec: str) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return format(value, spec) if isinstance(value, int | float) else str(value)


def _table(results: list[dict], stage_names: list[str]) -> str:
    head = (
        ["case", "wall s"]
        + [f"{s} s" for s in stage_names]
        + ["peak RSS MB", "strategy", "valid", "faces", "vol dev %", "p95 mm", "p95 % diag",
           "STEP kB", "GLB kB", "msh kB", "ideal primitives", "attempts"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        if "error" in r:
            lines.append(f"| {r['case']} | failed: {r['error']} |" + " |" * (len(head) - 2))
            continue
        sizes = r["artifact_bytes"]
        row = (
            [r["case"], _fmt(r["wall_s"], ".1f")]
            + [_fmt(r["stages"].get(s), ".2f") for s in stage_names]
            + [
                _fmt(r["peak_rss_mb"], ".0f"), _fmt(r["strategy"], ""), _fmt(r["valid_solid"], ""),
                _fmt(r["n_faces"], "d"), _fmt(r["volume_deviation_pct"], ".2f"),
                _fmt(r["p95_mm"], ".3f"), _fmt(r["p95_pct_diag"], ".3f"),
                _fmt(sizes.get("model.step", 0) / 1024, ".0f"),
                _fmt(sizes.get("preview.glb", 0) / 1024, ".0f"),
                _fmt(sizes.get("mesh.msh", 0) / 1024, ".0f"),
                _fmt(r.get("n_primitives"), "d"), r.get("attempts", "") or "–",
            ]
        )
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _write_markdown(out: Path, section: str) -> None:
    title = "# Benchmarks\n\nWritten by `bench/run_corpus.py`; newest run first.\n"
    old = out.read_text() if out.exists() else title
    if MARKER_BEGIN in old:
        head, _, rest = old.partition(MARKER_BEGIN)
        new = head + MARKER_BEGIN + "\n\n" + section + rest
    else:
        new = old.rstrip() + "\n\n" + MARKER_BEGIN + "\n\n" + section
    out.write_text(new)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", type=Path, default=[DEFAULT_CORPUS])
    parser.add_argument("--strategy", default="auto")
    parser.add_argument("--companions", action="store_true",
                        help="pass <case>_design_space/_non_design.stl and cases.json too")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    parser.add_argument("--timeout", type=float, default=1800.0, help="per case, seconds")
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.child:
        print(json.dumps(_run_one(args.child, args.strategy, args.companions)))
        return 0

    files = _case_files(args.paths)
    require_inputs(parser, args.paths, files)
    results = []
    for stl in files:
        print(f"{stl.name} …", flush=True)
        result = _run_in_child(stl, args.strategy, args.timeout, args.companions)
        print("   ", result.get("error") or f"{result['wall_s']:.1f} s", flush=True)
        results.append(result)

    stage_names: list[str] = []
    for r in results:
        for s in r.get("stages", {}):
            if s not in stage_names:
                stage_names.append(s)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=REPO
    ).stdout.strip()
    section = (
        f"## Corpus run {stamp} (commit {commit or '?'}, strategy `{args.strategy}`"
        f"{', with design-space/non-design/load-case files' if args.companions else ''})\n\n"
        f"Machine: {machine}. Each case in its own process; 'wall s' is `run_pipeline` "
        "alone (imports excluded); peak RSS is the whole child process.\n\n"
        + _table(results, stage_names)
        + "\n\n"
    )
    _write_markdown(args.out, section)
    raw_dir = REPO / "bench" / "results"
    raw_dir.mkdir(exist_ok=True)
    (raw_dir / f"{dt.datetime.now(dt.UTC):%Y%m%dT%H%M%S}.json").write_text(
        json.dumps(results, indent=2)
    )
    print(f"wrote {args.out}")
    return 0 if all("error" not in r for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
