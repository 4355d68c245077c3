"""Benchmark the ingest stage against ``trimesh.load(process=True)`` (issue #19).

Cases (binary STLs written to a temporary folder): a subdivided icosphere of 1.31M and
5.24M triangles, and a multi-body model of ~1.2M / ~4.7M triangles: a sphere with a
spherical cavity holding a solid sphere with its own cavity, a separate sphere, and 20
small islands the stage drops. Every case runs in its own subprocess: the compiled code
is warmed up on a small STL first (numba compile time and imports excluded), then

* peak memory of one ``ingest`` call: the resident-set high-water mark above the
  resident set just before it (reset through /proc/self/clear_refs; counts numba's
  arrays too), and tracemalloc's peak (numpy's arrays only), both also as a multiple
  of the file size;
* ``pipeline.ingest.stage.ingest`` (parse, units, weld, degenerate/duplicate faces,
  bodies, islands, edge report) and its parts, the median of ``--repeat`` runs;
* ``trimesh.load(file_type="stl", process=True)`` on the same bytes in the same
  process (merges vertices, removes nothing else), median of ``--trimesh-repeat``.

The results are checked (faces, vertices and volume against trimesh's, bodies and
cavities against the construction); a failed check or case makes the script exit 1
without touching ``--out``. Each row records ``os.getloadavg()`` when it starts.

Usage::

    python bench/bench_ingest.py [--cases sphere_1M bodies_1M sphere_5M bodies_5M]
        [--repeat 3] [--trimesh-repeat 1] [--timeout 1800] [--out docs/benchmarks.md]

The table goes between ``<!-- bench:ingest -->`` and ``<!-- /bench:ingest -->`` of
``--out``; raw JSON to ``bench/results/ingest-<timestamp>.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import io
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))
from sections import put_section  # noqa: E402

BEGIN, END = "<!-- bench:ingest -->", "<!-- /bench:ingest -->"
#: case -> (kind, icosphere subdivisions of the main sphere)
CASES = {"sphere_1M": ("sphere", 8), "bodies_1M": ("bodies", 7),
         "sphere_5M": ("sphere", 9), "bodies_5M": ("bodies", 8)}
#: the issue's target, seconds of ingest per million triangles
TARGET_S_PER_MTRI = 0.5


def _sphere(subdivisions: int, radius: float, centre=(0.0, 0.0, 0.0),
            inward: bool = False) -> np.ndarray:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    tris = np.asarray(s.vertices)[np.asarray(s.faces)] + np.asarray(centre)
    return tris[:, ::-1] if inward else tris


def case_triangles(kind: str, level: int) -> tuple[np.ndarray, dict]:
    """(m, 3, 3) triangles of a case and what ingest must find in it."""
    if kind == "sphere":
        return _sphere(level, 50.0), {"n_bodies": 1, "n_cavities": 0, "n_bodies_input": 1}
    parts = [_sphere(level, 50.0), _sphere(level, 40.0, inward=True),  # body 1 + cavity
             _sphere(level, 30.0), _sphere(level - 1, 20.0, inward=True),  # body 2 in it
             _sphere(level - 1, 25.0, (150.0, 0.0, 0.0))]  # body 3
    parts += [_sphere(2, 0.5, (-100.0, 3.0 * k, 0.0)) for k in range(20)]  # dropped
    return np.concatenate(parts), {"n_bodies": 3, "n_cavities": 2, "n_bodies_input": 23}


def binary_stl(triangles: np.ndarray) -> bytes:
    from pipeline.ingest.stl import BINARY_RECORD_DTYPE

    records = np.zeros(len(triangles), BINARY_RECORD_DTYPE)
    records["corners"] = triangles
    return b"\0" * 80 + np.uint32(len(triangles)).tobytes() + records.tobytes()


def _status_mb(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no {key} in /proc/self/status")


def _median_s(fn: Callable[..., Any], repeat: int, *args: Any) -> tuple[float, float, Any]:
    """(median wall seconds, median CPU seconds of ``fn(*args)`` over ``repeat`` runs, the
    last result)."""
    wall, cpu, out = [], [], None
    for _ in range(repeat):
        out = None  # the previous result is freed before the next run
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(*args)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), out


def run_case(path: Path, expect: dict, repeat: int, trimesh_repeat: int) -> dict:
    """One case in this process; the JSON-ready row."""
    import trimesh

    from pipeline.core.meshops import weld
    from pipeline.core.topology import edge_stats, mesh_shells
    from pipeline.ingest.stage import drop_bad_faces, ingest
    from pipeline.ingest.stl import read_stl
    from pipeline.params import ReconstructParams

    load = os.getloadavg()[0]
    params = ReconstructParams()
    t0 = time.perf_counter()
    ingest(binary_stl(_sphere(2, 5.0)), "warm.stl", params)  # compile / load the kernels
    warm_s = time.perf_counter() - t0
    data = path.read_bytes()
    rss_before = _status_mb("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")  # VmHWM := VmRSS
    result = ingest(data, path.name, params)
    peak_rss = _status_mb("VmHWM") - rss_before
    del result
    tracemalloc.start()
    ingest(data, path.name, params)
    peak_traced = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()

    ingest_s, cpu_s, result = _median_s(ingest, repeat, data, path.name, params)
    report = result.report
    del result
    parts, parts_cpu = {}, {}
    parts["parse"], parts_cpu["parse"], triangles = _median_s(read_stl, repeat, data)
    parts["weld"], parts_cpu["weld"], welded = _median_s(weld, repeat, triangles)
    del triangles
    parts["clean"], parts_cpu["clean"], (cleaned, _, _) = _median_s(drop_bad_faces, repeat,
                                                                    welded)
    del welded
    parts["bodies"], parts_cpu["bodies"], _ = _median_s(lambda m: mesh_shells(m).bodies(),
                                                        repeat, cleaned)
    parts["edges"], parts_cpu["edges"], _ = _median_s(edge_stats, repeat, cleaned.faces)
    del cleaned
    trimesh_s, trimesh_cpu_s, loaded = _median_s(
        lambda b: trimesh.load(io.BytesIO(b), file_type="stl", process=True), trimesh_repeat,
        data)
    n_tri = int(report["n_triangles_file"])
    row = {
        "case": path.stem, "load_avg_1min": load, "n_triangles": n_tri,
        "file_mb": len(data) / 2**20, "warmup_s": warm_s, "ingest_s": ingest_s,
        "ingest_cpu_s": cpu_s, "s_per_mtri": ingest_s / (n_tri / 1e6), "parts_s": parts,
        "parts_cpu_s": parts_cpu, "trimesh_s": trimesh_s, "trimesh_cpu_s": trimesh_cpu_s,
        "peak_rss_mb": peak_rss, "peak_traced_mb": peak_traced,
        "n_vertices": report["n_vertices"], "n_faces": report["n_faces"],
        "n_bodies": report["n_bodies"], "n_bodies_input": report["n_bodies_input"],
        "n_cavities": report["n_cavities"], "volume_mm3": report["volume_mm3"],
        "dropped_volume_mm3": report["islands_dropped"]["volume_mm3"],
        "trimesh_n_vertices": len(loaded.vertices), "trimesh_n_faces": len(loaded.faces),
        "trimesh_volume_mm3": float(loaded.volume),
    }
    row["problems"] = _check(row, expect)
    return row


def _check(row: dict, expect: dict) -> list[str]:
    problems = [f"{key} = {row[key]}, expected {value}" for key, value in expect.items()
                if row[key] != value]
    total = row["volume_mm3"] + row["dropped_volume_mm3"]
    if abs(total - row["trimesh_volume_mm3"]) > 1e-9 * abs(row["trimesh_volume_mm3"]):
        problems.append(f"volume {total!r} mm^3, trimesh {row['trimesh_volume_mm3']!r}")
    if row["n_bodies_input"] == row["n_bodies"] and (
            row["n_vertices"], row["n_faces"]) != (row["trimesh_n_vertices"],
                                                   row["trimesh_n_faces"]):
        problems.append(f"{row['n_vertices']} vertices / {row['n_faces']} faces, trimesh "
                        f"{row['trimesh_n_vertices']} / {row['trimesh_n_faces']}")
    return problems


def _in_child(case: str, folder: Path, args: argparse.Namespace) -> dict:
    cmd = [sys.executable, __file__, "--child", case, "--tmp", str(folder),
           "--repeat", str(args.repeat), "--trimesh-repeat", str(args.trimesh_repeat)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout,
                              cwd=REPO, check=False)
    except subprocess.TimeoutExpired:
        return {"case": case, "error": f"timeout after {args.timeout:.0f} s"}
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
    return {"case": case, "error": last[:2000]}


def _child(case: str, folder: Path, repeat: int, trimesh_repeat: int) -> dict:
    kind, level = CASES[case]
    path = folder / f"{case}.stl"
    triangles, expect = case_triangles(kind, level)
    path.write_bytes(binary_stl(triangles))
    del triangles
    return run_case(path, expect, repeat, trimesh_repeat)


def _table(rows: list[dict]) -> str:
    head = ("| case | triangles | file MB | load | ingest s (CPU s) | s / 1M tri | trimesh s "
            "| trimesh / ingest | parse | weld | clean | bodies | edges "
            "| peak RSS MB (× file) | traced MB (× file) | vertices | bodies (input) "
            "| cavities |\n|" + "---|" * 18 + "\n")
    lines = []
    for r in rows:
        p, mb = r["parts_s"], r["file_mb"]
        lines.append(
            f"| {r['case']} | {r['n_triangles']:,} | {mb:.0f} | {r['load_avg_1min']:.1f} "
            f"| {r['ingest_s']:.2f} ({r['ingest_cpu_s']:.2f}) | {r['s_per_mtri']:.2f} "
            f"| {r['trimesh_s']:.2f} "
            f"| {r['trimesh_s'] / r['ingest_s']:.1f} "
            + "".join(f"| {p[k]:.3f} " for k in ("parse", "weld", "clean", "bodies", "edges"))
            + f"| {r['peak_rss_mb']:.0f} ({r['peak_rss_mb'] / mb:.2f}) "
            f"| {r['peak_traced_mb']:.0f} ({r['peak_traced_mb'] / mb:.2f}) "
            f"| {r['n_vertices']:,} | {r['n_bodies']} ({r['n_bodies_input']}) "
            f"| {r['n_cavities']} |")
    return ("Median of the runs after a warm-up (numba cache warm), wall seconds (CPU seconds "
            "of the process in brackets); 'load' = "
            "1-minute load average when the case started (2 cores); parts = the stage's steps "
            "run alone (parse = read_stl, clean = drop_bad_faces, bodies = mesh_shells + "
            "bodies, edges = edge_stats); peak RSS = resident-set high-water mark above the "
            "resident set before one ingest (all allocations), traced = tracemalloc's peak "
            f"(numpy arrays only). Target: <= {TARGET_S_PER_MTRI} s per 1M triangles, "
            "faster than trimesh, peak <= 3 × the file.\n\n" + head + "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--trimesh-repeat", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=1800.0)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    ap.add_argument("--tmp", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child, args.tmp, args.repeat, args.trimesh_repeat)))
        return 0
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_ingest_") as folder:
        for case in args.cases:
            rows.append(_in_child(case, Path(folder), args))
            print(json.dumps(rows[-1]), flush=True)
    results = REPO / "bench" / "results"
    results.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    (results / f"ingest-{stamp}.json").write_text(json.dumps(rows, indent=1))
    failed = [r for r in rows if "error" in r or r.get("problems")]
    if failed:
        for r in failed:
            print(f"{r['case']}: {r.get('error') or '; '.join(r['problems'])}", file=sys.stderr)
        return 1
    when = dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    put_section(args.out, BEGIN, END,
                f"## Ingest (bench/bench_ingest.py, {when}, {platform.machine()}, "
                f"{os.cpu_count()} cores)\n\n{_table(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
