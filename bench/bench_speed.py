"""Per-stage seconds of whole jobs and their variants: a simple box, the largest corpus case.

The cases of issue #19's goals: a 60 x 40 x 10 mm box with a d = 10 mm through hole
triangulated like a CAD export (large slivers: the MAT input remesh has to refine them),
fine (about 20,000 triangles) and coarse (about 1,280), and the largest STL of the
corpus (by file size; no companion files, so no load case). Each case runs in its own
process after ``to2cad warmup`` (a warm kernel cache): ``run_pipeline``, then its
``thickness_scale`` variant from the stored analysis, both timed in the same process
(``bench/bench_variants.py``'s child).

Usage::

    python bench/bench_speed.py [CORPUS] [--scale 1.25] [--out docs/benchmarks.md]

The table goes between ``<!-- bench:speed -->`` and ``<!-- /bench:speed -->``; raw JSON
to ``bench/results/speed-<timestamp>.json``. Exits 1 (and leaves ``--out`` untouched)
when the corpus is missing or a case fails.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(REPO))
from bench_variants import _in_child  # noqa: E402
from sections import put_section  # noqa: E402

DEFAULT_CORPUS = REPO.parent / "shared" / "corpus"
BEGIN, END = "<!-- bench:speed -->", "<!-- /bench:speed -->"
STAGES = ("ingest", "prepare", "medial", "decompose", "reconstruct", "export", "verify")


def _box_files(folder: Path) -> list[Path]:
    from tests.unit.pipeline.medial.box_hole_shapes import (
        COARSE_AROUND,
        FINE_AROUND,
        box_with_hole_mesh,
    )

    files = []
    for name, n_around in (("box_hole_fine", FINE_AROUND), ("box_hole_coarse", COARSE_AROUND)):
        path = folder / f"{name}.stl"
        path.write_bytes(box_with_hole_mesh(n_around).to_trimesh().export(file_type="stl"))
        files.append(path)
    return files


def _largest(corpus: Path) -> Path:
    files = [p for p in corpus.glob("*.stl")
             if not p.name.endswith(("_design_space.stl", "_non_design.stl"))]
    if not files:
        raise FileNotFoundError(f"no corpus STL in {corpus}")
    return max(files, key=lambda p: p.stat().st_size)


def _n_triangles(path: Path) -> int:
    with path.open("rb") as handle:
        head = handle.read(84)
    return int.from_bytes(head[80:84], "little")


def _table(rows: list[dict], scale: float) -> str:
    head = ("| case | triangles | first job s | " + " | ".join(f"{s} s" for s in STAGES)
            + " | first: strategy, faces | variant s | variant / first | variant stages s "
            "(reconstruct / export / verify) |\n|" + "---|" * (len(STAGES) + 7) + "\n")
    lines = []
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | {r.get('triangles', '')} | error: "
                         f"{r['error'][:300]!r} |" + " |" * (len(STAGES) + 4))
            continue
        first = r["first_stages"]
        var = r["variant_stages"]
        lines.append(
            f"| {r['case']} | {r['triangles']} | {r['first_s']:.1f} | "
            + " | ".join(f"{first.get(s, 0.0):.2f}" for s in STAGES)
            + f" | {r['first_strategy']}, {r['first_faces']} | {r['variant_s']:.1f} "
            f"| {r['variant_s'] / r['first_s']:.2f} "
            f"| {var.get('reconstruct', 0):.1f} / {var.get('export', 0):.1f} / "
            f"{var.get('verify', 0):.1f} |")
    return (f"Each case in its own process after `to2cad warmup` (warm kernel cache); 'first "
            "job s' is `run_pipeline` alone (imports excluded), the stage columns are "
            f"report.json's; the variant is thickness_scale = {scale} from the stored analysis, "
            "in the same process.\n\n" + head + "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", nargs="?", type=Path, default=DEFAULT_CORPUS)
    ap.add_argument("--scale", type=float, default=1.25)
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    ap.add_argument("--reports", type=Path, default=None,
                    help="write each case's first and variant report.json there")
    ap.add_argument("--only", default=None,
                    help="comma-separated case names to run (box_hole_fine, box_hole_coarse, "
                         "largest)")
    args = ap.parse_args(argv)
    try:
        largest = _largest(args.corpus)
    except FileNotFoundError as exc:
        print(f"bench_speed: {exc}", file=sys.stderr)
        return 1
    warm = subprocess.run([sys.executable, "-m", "cli.main", "warmup"], cwd=REPO, check=False)
    if warm.returncode != 0:
        print("bench_speed: to2cad warmup failed", file=sys.stderr)
        return 1
    load = os.getloadavg()[0]
    child_args = SimpleNamespace(strategy="auto", scale=args.scale, companions=False,
                                 reports=args.reports, timeout=args.timeout)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [*_box_files(Path(tmp)), largest]
        if args.only:
            wanted = set(args.only.split(","))
            cases = [p for p in cases if p.stem in wanted
                     or ("largest" in wanted and p == largest)]
        for stl in cases:
            row = {**_in_child(stl, child_args), "triangles": _n_triangles(stl)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    results = REPO / "bench" / "results"
    results.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now()
    (results / f"speed-{stamp:%Y%m%d-%H%M%S}.json").write_text(json.dumps(rows, indent=1))
    if any("error" in r for r in rows):
        print("bench_speed: a case failed; --out left untouched", file=sys.stderr)
        return 1
    put_section(args.out, BEGIN, END,
                f"## Job and variant speed (bench/bench_speed.py, {stamp:%Y-%m-%d %H:%M}, "
                f"{platform.machine()}, {os.cpu_count()} cores, load {load:.2f} at the start)"
                f"\n\n{_table(rows, args.scale)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
