"""Benchmark the medial axis: shrinking ball vs Voronoi poles.

Synthetic shapes with a known MAT (plate 100 x 60 x 4 mm → mid-plane z = 2,
r = 2; torus R 30 r 6 → core circle, r = 6) at 10k / 50k / 200k / 1M
samples, and corpus cases (ingest → prepare → MAT remesh → balls). Every
(shape, size, method) runs in its own subprocess, so its peak RSS is its own;
the time is the ball computation alone — the issue's "MAT computation": input
checks, kd-tree build, warm-start levels and the ball search of every point
(``shrinking_ball`` / ``voronoi_poles``) — with the compiled code warmed up on
a small input first (numba compile time, sampling and imports excluded). Each
row records ``os.getloadavg()`` when it starts, the CPU seconds of the process
(all threads; less sensitive to other jobs on the shared machine than the wall
time) and, for the shrinking ball from 200k points on, a single-thread run
(``NUMBA_NUM_THREADS=1``). A second table times the whole ``medial_axis``
(balls → regularisation incl. the importance measure → medial mesh →
classification) on a meshed torus. Corpus cases run both methods and the whole
``medial_axis`` in one child (peak RSS is the larger of the runs' process peak).

Usage::

    python bench/bench_medial.py [PATH ...] [--sizes 10000 50000 200000 1000000]
        [--voronoi-max 200000] [--out docs/benchmarks.md]

Voronoi poles above ``--voronoi-max`` points are skipped for the torus (200k
already takes ~40 s and 1.3 GB, so 1M would need > 2 min and > 3 GB); the table
says so.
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
sys.path.insert(0, str(REPO / "bench"))
from sections import require_inputs  # noqa: E402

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


def _warm_up(whole: bool = False) -> None:
    """Load every compiled kernel from numba's cache (or compile it) before timing."""
    pts, nrm = torus_samples(2000, np.random.default_rng(0))
    _balls("sb", pts, nrm)
    if whole:
        from pipeline.medial.compute import medial_axis

        mesh, normals = torus_mesh(160, 40)
        medial_axis(mesh, normals + 1e-3 * np.random.default_rng(0).normal(size=normals.shape))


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


def _child_synthetic(shape: str, n: int, method: str, slack: float | None = None) -> dict:
    if slack is not None:  # read at call time by _solve_levels: no recompile needed
        import pipeline.medial.shrinking_ball as sb

        sb.MAT_CONVERGENCE_FRACTION = slack
    _warm_up()
    rng = np.random.default_rng(1)
    points, normals = (plate_samples if shape == "plate" else torus_samples)(n, rng)
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    balls = _balls(method, points, normals)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"seconds": seconds, "cpu_seconds": cpu, "n": len(points), "load": load,
            "threads": _threads(),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            **_accuracy(shape, points, normals, balls)}


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def torus_mesh(n_u: int, n_v: int, major: float = 30.0, minor: float = 6.0):  # noqa: ANN201
    """Grid-triangulated torus (n_u x n_v vertices) and its exact outward normals."""
    from pipeline.core.mesh import Mesh

    u, v = np.meshgrid(np.arange(n_u) * 2 * np.pi / n_u, np.arange(n_v) * 2 * np.pi / n_v,
                       indexing="ij")
    normals = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)],
                       axis=-1).reshape(-1, 3)
    core = np.stack([major * np.cos(u), major * np.sin(u), np.zeros_like(u)],
                    axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    a, b = i * n_v + j, ((i + 1) % n_u) * n_v + j
    c, d = ((i + 1) % n_u) * n_v + (j + 1) % n_v, i * n_v + (j + 1) % n_v
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    return Mesh(core + minor * normals, faces), normals


def _child_whole(n: int) -> dict:
    """The whole medial_axis on a meshed torus of ~n vertices, step by step."""
    import pipeline.medial.compute as compute

    steps: dict[str, float] = {}

    def timed(name: str, fn):  # noqa: ANN001, ANN202
        def run(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            t = time.perf_counter()
            out = fn(*args, **kwargs)
            steps[name] = steps.get(name, 0.0) + time.perf_counter() - t
            return out
        return run

    for name in ("compute_balls", "regularise", "medial_faces", "merge_close", "smooth",
                 "classify"):
        setattr(compute, name, timed(name, getattr(compute, name)))
    _warm_up(whole=True)
    steps.clear()
    n_v = max(8, int(round(np.sqrt(n / 5.0))))
    mesh, normals = torus_mesh(int(round(n / n_v)), n_v)
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    result = compute.medial_axis(mesh, normals)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    c = result.axis.centers
    diag = mesh.bbox_diagonal_mm
    core = np.hypot(np.hypot(c[:, 0], c[:, 1]) - 30.0, c[:, 2])
    return {"n": mesh.n_vertices, "load": load, "seconds": seconds, "cpu_seconds": cpu,
            "steps": steps, "n_points": result.axis.n_points,
            "removed": result.report["removed_by_regularisation"],
            "core_p95_pct_diag": 100 * float(np.percentile(core, 95)) / diag,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _child_corpus(stl: Path) -> dict:
    from pipeline.ingest.stage import ingest
    from pipeline.medial.compute import medial_axis
    from pipeline.medial.remesh import remesh_for_mat
    from pipeline.params import ReconstructParams
    from pipeline.prepare import prepare

    _warm_up(whole=True)
    params = ReconstructParams()
    ingested = ingest(stl.read_bytes(), stl.name, params)
    prepared = prepare(ingested.mesh, params.target_faces)
    mat_in = remesh_for_mat(prepared.reference)
    points, normals = np.asarray(mat_in.mesh.vertices), mat_in.normals
    out: dict = {"n": len(points), "load": os.getloadavg()[0]}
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
    t0 = time.perf_counter()
    whole = medial_axis(mat_in.mesh, normals)
    out["whole_seconds"] = time.perf_counter() - t0
    out["n_points"] = whole.axis.n_points
    out["removed"] = whole.report["removed_by_regularisation"]
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def _in_child(args: list[str], timeout_s: float, env: dict[str, str] | None = None) -> dict:
    cmd = [sys.executable, __file__, "--child", *args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=REPO,
                              check=False, env={**os.environ, **(env or {})})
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


def _synthetic_table(rows: list[tuple[str, int, dict, dict, dict]]) -> str:
    head = ["shape", "points", "load (1 min)", "SB s", "SB CPU s", "SB 1-thread s",
            "SB peak MB", "SB accuracy (p95)", "VP s", "VP peak MB", "VP accuracy (p95)",
            "VP / SB time"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for shape, n, sb, one, vp in rows:
        ratio = (f"{vp['seconds'] / sb['seconds']:.1f}x"
                 if "seconds" in vp and "seconds" in sb else "–")
        load = f"{sb['load']:.1f}" if "load" in sb else "–"
        if "load" in vp:
            load += f" / {vp['load']:.1f}"
        lines.append("| " + " | ".join([
            shape, f"{sb.get('n', n):,}", load, _cell(sb, "seconds", ".2f"),
            _cell(sb, "cpu_seconds", ".2f"),
            _cell(one, "seconds", ".2f") if one else "–",
            _cell(sb, "peak_rss_mb", ".0f"), _acc(sb), _cell(vp, "seconds", ".2f"),
            _cell(vp, "peak_rss_mb", ".0f"), _acc(vp), ratio]) + " |")
    return "\n".join(lines)


def _slack_table(rows: list[tuple[int, float, dict, dict]]) -> str:
    head = ["torus points", "slack", "load (1 min)", "SB s", "SB CPU s", "SB accuracy (p95)",
            "VP / SB time (CPU)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n, slack, r, vp in rows:
        ratio = "–"
        if "seconds" in vp and "seconds" in r:
            ratio = (f"{vp['seconds'] / r['seconds']:.1f}x "
                     f"({vp['cpu_seconds'] / r['cpu_seconds']:.1f}x)")
        lines.append("| " + " | ".join([
            f"{r.get('n', n):,}", f"{slack:g}", f"{r['load']:.1f}" if "load" in r else "–",
            _cell(r, "seconds", ".2f"), _cell(r, "cpu_seconds", ".2f"), _acc(r), ratio]) + " |")
    return "\n".join(lines)


def _whole_table(rows: list[dict]) -> str:
    head = ["torus mesh vertices", "load (1 min)", "medial_axis s", "CPU s", "balls s",
            "regularise s (incl. importance)", "medial mesh s (faces, merge, smooth)",
            "classify s", "peak MB", "kept points", "removed (angle / radius / importance)",
            "core p95 % diag"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        if "error" in r:
            lines.append(f"| failed: {r['error']} |" + " |" * (len(head) - 1))
            continue
        st, rm = r["steps"], r["removed"]
        mesh_s = st.get("medial_faces", 0) + st.get("merge_close", 0) + st.get("smooth", 0)
        lines.append("| " + " | ".join([
            f"{r['n']:,}", f"{r['load']:.1f}", f"{r['seconds']:.2f}", f"{r['cpu_seconds']:.2f}",
            f"{st.get('compute_balls', 0):.2f}", f"{st.get('regularise', 0):.2f}",
            f"{mesh_s:.2f}", f"{st.get('classify', 0):.2f}", f"{r['peak_rss_mb']:.0f}",
            f"{r['n_points']:,}",
            f"{rm['separation_angle']} / {rm['min_radius']} / {rm.get('importance', 0)}",
            f"{r['core_p95_pct_diag']:.4f}"]) + " |")
    return "\n".join(lines)


def _corpus_table(rows: list[tuple[str, dict]]) -> str:
    head = ["case", "MAT points", "load (1 min)", "SB s", "VP s", "VP / SB time",
            "medial_axis s (SB, whole)", "peak MB (all)", "|r_SB - r_VP| / r_VP median",
            "p95", "kept", "removed (angle / radius / importance)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for case, r in rows:
        if "error" in r:
            lines.append(f"| {case} | failed: {r['error']} |" + " |" * (len(head) - 2))
            continue
        rm = r["removed"]
        lines.append("| " + " | ".join([
            case, f"{r['n']:,}", f"{r['load']:.1f}", f"{r['sb_seconds']:.2f}",
            f"{r['vp_seconds']:.2f}", f"{r['vp_seconds'] / r['sb_seconds']:.1f}x",
            f"{r['whole_seconds']:.2f}", f"{r['peak_rss_mb']:.0f}",
            f"{r['r_agree_median_pct']:.2f} %", f"{r['r_agree_p95_pct']:.1f} %",
            f"{r['n_points']:,}",
            f"{rm['separation_angle']} / {rm['min_radius']} / {rm.get('importance', 0)}"]) + " |")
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
    parser.add_argument("--whole-sizes", nargs="*", type=int, default=[200_000, 1_000_000])
    parser.add_argument("--voronoi-max", type=int, default=1_000_000, help="plate")
    parser.add_argument("--voronoi-max-torus", type=int, default=200_000)
    parser.add_argument("--single-thread-min", type=int, default=200_000)
    parser.add_argument("--slack-sizes", nargs="*", type=int, default=[200_000, 1_000_000])
    parser.add_argument("--slacks", nargs="*", type=float, default=[1e-3, 3e-4])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    parser.add_argument("--raw", type=Path, default=None, help="also dump raw rows as JSON")
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        if args.child[0] == "corpus":
            print(json.dumps(_child_corpus(Path(args.child[1]))))
        elif args.child[0] == "whole":
            print(json.dumps(_child_whole(int(args.child[1]))))
        else:
            shape, n, method, *slack = args.child
            print(json.dumps(_child_synthetic(shape, int(n), method,
                                              float(slack[0]) if slack else None)))
        return 0
    require_inputs(parser, args.paths)  # before the synthetic cases' minutes
    raw: dict = {"synthetic": [], "whole": [], "corpus": []}

    def dump() -> None:
        if args.raw:
            args.raw.write_text(json.dumps(raw, indent=1))

    rows = []
    for shape in ("plate", "torus"):
        vp_max = args.voronoi_max if shape == "plate" else args.voronoi_max_torus
        for n in args.sizes:
            sb = _in_child([shape, str(n), "sb"], args.timeout)
            one = (_in_child([shape, str(n), "sb"], args.timeout, {"NUMBA_NUM_THREADS": "1"})
                   if n >= args.single_thread_min else {})
            vp = (_in_child([shape, str(n), "vp"], args.timeout) if n <= vp_max
                  else {"skipped": f"skipped (> {vp_max:,} pts: > 2 min and > 3 GB)"})
            print(shape, n, sb, one, vp, flush=True)
            rows.append((shape, n, sb, one, vp))
            raw["synthetic"].append([shape, n, sb, one, vp])
            dump()
    slack_rows = []
    vp_ref = {n: vp for shape, n, _, _, vp in rows if shape == "torus"}
    for n in args.slack_sizes:
        for slack in args.slacks:
            r = _in_child(["torus", str(n), "sb", str(slack)], args.timeout)
            print("slack", n, slack, r, flush=True)
            slack_rows.append((n, slack, r, vp_ref.get(n, {})))
            raw.setdefault("slack", []).append([n, slack, r])
            dump()
    whole = []
    for n in args.whole_sizes:
        r = _in_child(["whole", str(n)], args.timeout)
        print("whole", n, r, flush=True)
        whole.append(r)
        raw["whole"].append(r)
        dump()
    corpus = []
    for path in args.paths:
        files = sorted(p for p in path.glob("*.stl") if "design" not in p.name) \
            if path.is_dir() else [path]
        for stl in files:
            r = _in_child(["corpus", str(stl)], args.timeout)
            print(stl.stem, r, flush=True)
            corpus.append((stl.stem, r))
            raw["corpus"].append([stl.stem, r])
            dump()
    section = _section(rows, slack_rows, whole, corpus)
    _write_markdown(args.out, section)
    print(section)
    return 0


def _section(rows: list, slack_rows: list, whole: list, corpus: list) -> str:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=REPO).stdout.strip()
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    return (
        f"## Medial axis: shrinking ball (SB) vs Voronoi poles (VP), {stamp} (commit {commit})\n\n"
        f"Machine: {machine}, shared with other engineers' jobs: the *load* column is "
        "`os.getloadavg()` (1 min) when the SB / VP child started; with load > 2 the wall "
        "times are upper bounds, and *SB CPU s* (process CPU time, all threads) and the "
        "*1-thread* run (`NUMBA_NUM_THREADS=1`, wall) are the load-robust figures. Written "
        "by `bench/bench_medial.py`. *SB s / VP s* = the issue's MAT computation: one call "
        "of `shrinking_ball` (input checks, kd-tree build, warm-start levels, the ball "
        "search of every point, results back in input order) or `voronoi_poles` (jitter, "
        "Qhull Delaunay, poles); numba compile time is excluded (each child warms the "
        "compiled cache up on 2k points first), as are sampling and imports. Peak MB = "
        "the child process's peak RSS. Accuracy vs the known MAT: plate — p95 |z − 2| in "
        "% of the thickness and p95 |r − 2| in % of r, away from the rims; torus — p95 "
        "distance of the centres from the core circle in % of the bbox diagonal and p95 "
        "|r − 6| in % of r. Targets (issue 3): 200k ≤ 1 s (≤ 2 s tubular), 1M ≤ 5 s "
        "and ≤ 1 GB, ≥ 10× faster than VP at equal accuracy.\n\n"
        + _synthetic_table(rows)
        + "\n\nAccuracy against speed: the shrinking ball stops when no sample lies "
        "deeper than a fraction (the convergence slack, `MAT_CONVERGENCE_FRACTION`, "
        "default 3e-3) of r inside the ball; a tighter slack matches the Voronoi poles' "
        "accuracy on the torus at this cost (VP / SB against the VP row of the same size "
        "above; CPU ratio in brackets):\n\n"
        + _slack_table(slack_rows)
        + "\n\nThe whole `medial_axis` (what the medial stage runs after the remesh) on a "
        "grid-meshed torus (R 30, r 6, exact normals): balls (as above) → regularisation "
        "(separation angle, min radius, global importance) → medial mesh (faces, merge, "
        "smooth) → classification; seconds per step (wall):\n\n"
        + _whole_table(whole)
        + "\n\nCorpus cases (ingest → prepare → MAT remesh; both methods on the same "
        "samples; agreement of the radii instead of a known answer; the whole "
        "`medial_axis` with SB and what its regularisation removed):\n\n"
        + _corpus_table(corpus) + "\n"
    )


if __name__ == "__main__":
    sys.exit(main())
