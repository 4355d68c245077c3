"""Benchmark the medial axis: shrinking ball vs Voronoi poles.

Synthetic shapes with a known MAT (plate 100 x 60 x 4 mm → mid-plane z = 2,
r = 2; torus R 30 r 6 → core circle, r = 6) at 10k / 50k / 200k / 1M
samples, and corpus cases (ingest → prepare → MAT remesh → balls). Every
(shape, size, method) runs in its own subprocess, so its peak RSS is its own;
the time is the ball computation alone (the compiled code is warmed up on a
small input first, sampling and imports excluded). Corpus cases run both
methods in one child (peak RSS is the larger of the two runs' process peak).

Usage::

    python bench/bench_medial.py [PATH ...] [--sizes 10000 50000 200000 1000000]
        [--voronoi-max 200000] [--out docs/benchmarks.md]

Voronoi poles above ``--voronoi-max`` points are skipped (1M takes ~80 s and
~2.4 GB, DESIGN §5 — too much on the shared 2-core machine); the table says so.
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

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DEFAULT_CORPUS = REPO.parent / "shared" / "corpus"
MARKER = "<!-- bench:medial -->"
MARKER_END = "<!-- /bench:medial -->"


def plate_samples(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Jittered-grid samples of the 100 x 60 x 4 plate with ~n points, outward normals."""
    size = np.array([100.0, 60.0, 4.0])
    area = 2 * (100 * 60 + 100 * 4 + 60 * 4)
    spacing = np.sqrt(area / n)
    points, normals = [], []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        nu, nv = (max(2, int(round(size[a] / spacing))) for a in (u, v))
        gu, gv = np.meshgrid((np.arange(nu) + 0.5) / nu, (np.arange(nv) + 0.5) / nv)
        for side in (0.0, 1.0):  # each side its own jitter: no exactly opposite pairs
            jitter = 0.2 * (rng.random((2, gu.size)) - 0.5)
            p = np.zeros((gu.size, 3))
            p[:, u] = (gu.ravel() + jitter[0] / nu) * size[u]
            p[:, v] = (gv.ravel() + jitter[1] / nv) * size[v]
            p[:, axis] = side * size[axis]
            nrm = np.zeros_like(p)
            nrm[:, axis] = 1.0 if side else -1.0
            points.append(p)
            normals.append(nrm)
    return np.vstack(points), np.vstack(normals)


def torus_samples(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    u = rng.random(4 * n) * 2 * np.pi
    v = rng.random(4 * n) * 2 * np.pi
    keep = rng.random(4 * n) < (30.0 + 6.0 * np.cos(v)) / 36.0
    u, v = u[keep][:n], v[keep][:n]
    normals = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], axis=1)
    core = np.stack([30.0 * np.cos(u), 30.0 * np.sin(u), np.zeros_like(u)], axis=1)
    return core + 6.0 * normals, normals


def _balls(method: str, points: np.ndarray, normals: np.ndarray):  # noqa: ANN202
    from pipeline.medial.shrinking_ball import shrinking_ball
    from pipeline.medial.voronoi_poles import voronoi_poles

    return (shrinking_ball if method == "sb" else voronoi_poles)(points, normals)


def _warm_up() -> None:
    pts, nrm = torus_samples(2000, np.random.default_rng(0))
    _balls("sb", pts, nrm)


def _accuracy(shape: str, points: np.ndarray, normals: np.ndarray, balls) -> dict:  # noqa: ANN001
    c, r, ok = balls.centers, balls.radii, balls.valid
    if shape == "plate":
        inner = ok & (np.abs(points[:, 0] - 50) < 40) & (np.abs(points[:, 1] - 30) < 20) & (
            np.abs(normals[:, 2]) > 0.5)
        return {"z_p95_pct_t": 100 * float(np.percentile(np.abs(c[inner, 2] - 2.0), 95)) / 4.0,
                "r_p95_pct": 100 * float(np.percentile(np.abs(r[inner] - 2.0), 95)) / 2.0}
    diag = float(np.linalg.norm(points.max(0) - points.min(0)))
    core = np.hypot(np.hypot(c[ok, 0], c[ok, 1]) - 30.0, c[ok, 2])
    return {"core_p95_pct_diag": 100 * float(np.percentile(core, 95)) / diag,
            "r_p95_pct": 100 * float(np.percentile(np.abs(r[ok] - 6.0), 95)) / 6.0}


def _child_synthetic(shape: str, n: int, method: str) -> dict:
    _warm_up()
    rng = np.random.default_rng(1)
    points, normals = (plate_samples if shape == "plate" else torus_samples)(n, rng)
    t0 = time.perf_counter()
    balls = _balls(method, points, normals)
    seconds = time.perf_counter() - t0
    return {"seconds": seconds, "n": len(points),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            **_accuracy(shape, points, normals, balls)}


def _child_corpus(stl: Path) -> dict:
    from pipeline.ingest import ingest
    from pipeline.params import ReconstructParams
    from pipeline.prepare import prepare
    from pipeline.remesh import remesh_for_mat

    _warm_up()
    params = ReconstructParams()
    ingested = ingest(stl.read_bytes(), stl.name, params)
    prepared = prepare(ingested.mesh, params.target_faces)
    mat_in = remesh_for_mat(prepared.reference)
    points, normals = np.asarray(mat_in.mesh.vertices), mat_in.normals
    out: dict = {"n": len(points)}
    results = {}
    for method in ("sb", "vp"):
        t0 = time.perf_counter()
        results[method] = _balls(method, points, normals)
        out[f"{method}_seconds"] = time.perf_counter() - t0
    sb, vp = results["sb"], results["vp"]
    both = sb.valid & vp.valid & (vp.radii > 0)
    out["r_agree_p95_pct"] = 100 * float(np.percentile(
        np.abs(sb.radii[both] - vp.radii[both]) / vp.radii[both], 95))
    out["r_agree_median_pct"] = 100 * float(np.median(
        np.abs(sb.radii[both] - vp.radii[both]) / vp.radii[both]))
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def _in_child(args: list[str], timeout_s: float) -> dict:
    cmd = [sys.executable, __file__, "--child", *args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=REPO,
                              check=False)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout_s:.0f} s"}
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1][:160]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _acc(r: dict) -> str:
    if "error" in r or "skipped" in r:
        return "–"
    if "z_p95_pct_t" in r:
        return f"z {r['z_p95_pct_t']:.2f} % t, r {r['r_p95_pct']:.2f} %"
    return f"core {r['core_p95_pct_diag']:.4f} % diag, r {r['r_p95_pct']:.3f} %"


def _cell(r: dict, key: str, spec: str) -> str:
    if "skipped" in r:
        return r["skipped"]
    if "error" in r:
        return "failed: " + r["error"]
    return format(r[key], spec)


def _synthetic_table(rows: list[tuple[str, int, dict, dict]]) -> str:
    head = ["shape", "points", "SB s", "SB peak MB", "SB accuracy (p95)", "VP s", "VP peak MB",
            "VP accuracy (p95)", "VP / SB time"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for shape, n, sb, vp in rows:
        ratio = (f"{vp['seconds'] / sb['seconds']:.1f}x"
                 if "seconds" in vp and "seconds" in sb else "–")
        lines.append("| " + " | ".join([
            shape, f"{sb.get('n', n):,}", _cell(sb, "seconds", ".2f"),
            _cell(sb, "peak_rss_mb", ".0f"), _acc(sb), _cell(vp, "seconds", ".2f"),
            _cell(vp, "peak_rss_mb", ".0f"), _acc(vp), ratio]) + " |")
    return "\n".join(lines)


def _corpus_table(rows: list[tuple[str, dict]]) -> str:
    head = ["case", "MAT points", "SB s", "VP s", "VP / SB time", "peak MB (both)",
            "|r_SB - r_VP| / r_VP median", "p95"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for case, r in rows:
        if "error" in r:
            lines.append(f"| {case} | failed: {r['error']} |" + " |" * (len(head) - 2))
            continue
        lines.append("| " + " | ".join([
            case, f"{r['n']:,}", f"{r['sb_seconds']:.2f}", f"{r['vp_seconds']:.2f}",
            f"{r['vp_seconds'] / r['sb_seconds']:.1f}x", f"{r['peak_rss_mb']:.0f}",
            f"{r['r_agree_median_pct']:.2f} %", f"{r['r_agree_p95_pct']:.1f} %"]) + " |")
    return "\n".join(lines)


def _write_markdown(out: Path, section: str) -> None:
    old = out.read_text() if out.exists() else "# Benchmarks\n"
    block = f"{MARKER}\n\n{section}\n{MARKER_END}\n"
    if MARKER in old and MARKER_END in old:
        head, _, rest = old.partition(MARKER)
        _, _, tail = rest.partition(MARKER_END + "\n")
        new = head + block + tail
    else:
        new = old.rstrip() + "\n\n" + block
    out.write_text(new)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", type=Path, default=[DEFAULT_CORPUS])
    parser.add_argument("--sizes", nargs="*", type=int, default=[10_000, 50_000, 200_000,
                                                                 1_000_000])
    parser.add_argument("--voronoi-max", type=int, default=200_000)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        if args.child[0] == "corpus":
            print(json.dumps(_child_corpus(Path(args.child[1]))))
        else:
            shape, n, method = args.child
            print(json.dumps(_child_synthetic(shape, int(n), method)))
        return 0
    rows = []
    for shape in ("plate", "torus"):
        for n in args.sizes:
            sb = _in_child([shape, str(n), "sb"], args.timeout)
            vp = (_in_child([shape, str(n), "vp"], args.timeout) if n <= args.voronoi_max
                  else {"skipped": f"skipped (> {args.voronoi_max:,} pts)"})
            print(shape, n, sb, vp, flush=True)
            rows.append((shape, n, sb, vp))
    corpus = []
    for path in args.paths:
        files = sorted(p for p in path.glob("*.stl") if "design" not in p.name) \
            if path.is_dir() else [path]
        for stl in files:
            r = _in_child(["corpus", str(stl)], args.timeout)
            print(stl.stem, r, flush=True)
            corpus.append((stl.stem, r))
    stamp = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=REPO).stdout.strip()
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    section = (
        f"## Medial axis: shrinking ball (SB) vs Voronoi poles (VP), {stamp} (commit {commit})\n\n"
        f"Machine: {machine}, shared with other jobs (timings are upper bounds). Written by "
        "`bench/bench_medial.py`. Time = the ball computation alone (compiled code warmed "
        "up); peak MB = the child process's peak RSS. Accuracy vs the known MAT: plate — "
        "p95 |z − 2| in % of the thickness and p95 |r − 2| in % of r, away from the rims; "
        "torus — p95 distance of the centres from the core circle in % of the bbox "
        "diagonal and p95 |r − 6| in % of r. Targets (issue 3): 200k ≤ 1 s (≤ 2 s "
        "tubular), 1M ≤ 5 s and ≤ 1 GB, ≥ 10× faster than VP at equal accuracy.\n\n"
        + _synthetic_table(rows)
        + "\n\nCorpus cases (ingest → prepare → MAT remesh; both methods on the same "
        "samples; agreement of the radii instead of a known answer):\n\n"
        + _corpus_table(corpus) + "\n"
    )
    _write_markdown(args.out, section)
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
