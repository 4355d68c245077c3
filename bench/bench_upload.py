"""Memory of the API while it takes uploads (issue 17, F7): resident set of a live
``to2cad api`` (embedded mode) before and at its peak during 100 MB STL uploads.

Cases: one 100 MB binary STL (2,000,000 triangles); four of them at once (with the
default cap of 2 concurrent validations: the other two wait for a slot, up to
``TO2CAD_VALIDATION_WAIT_S``); one ASCII STL of about 100 MB. The API is warmed up
with a small upload first; before each case ``/proc/<pid>/clear_refs`` resets the
high-water mark, so 'peak' is ``VmHWM`` during that case and 'growth' = peak − the
resident set just before it. Each upload streams the file from disk in 1 MiB pieces
(the client holds no copy either). Every upload must be accepted (202).

Usage::

    python bench/bench_upload.py [--out docs/benchmarks.md]

The table goes between ``<!-- bench:upload -->`` and ``<!-- /bench:upload -->``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))
from live_api import LiveApi  # noqa: E402
from sections import put_section  # noqa: E402

BEGIN, END = "<!-- bench:upload -->", "<!-- /bench:upload -->"
BOUNDARY = "benchBoundary7"


def write_binary(path: Path, n: int) -> Path:
    rng = np.random.default_rng(3)
    record = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
    with open(path, "wb") as handle:
        handle.write(b"\0" * 80 + np.uint32(n).tobytes())
        for start in range(0, n, 100_000):
            block = np.zeros(min(100_000, n - start), dtype=record)
            block["corners"] = rng.uniform(-100, 100, block["corners"].shape)
            handle.write(block.tobytes())
    return path


def write_ascii(path: Path, target_bytes: int) -> Path:
    facet = ("facet normal 0 0 1\n outer loop\n  vertex {0:.6f} 0.000000 0.000000\n"
             "  vertex {0:.6f} 10.000000 0.000000\n  vertex {0:.6f} 0.000000 10.000000\n"
             " endloop\nendfacet\n")
    with open(path, "w") as handle:
        handle.write("solid bench\n")
        i = 0
        while handle.tell() < target_bytes:
            handle.write("".join(facet.format(float(j)) for j in range(i, i + 1000)))
            i += 1000
        handle.write("endsolid bench\n")
    return path


def _body(path: Path) -> tuple[Iterator[bytes], int]:
    head = (f"--{BOUNDARY}\r\nContent-Disposition: form-data; name=\"file\"; "
            f"filename=\"{path.name}\"\r\nContent-Type: model/stl\r\n\r\n").encode()
    tail = f"\r\n--{BOUNDARY}--\r\n".encode()

    def chunks() -> Iterator[bytes]:
        yield head
        with open(path, "rb") as handle:
            while chunk := handle.read(1 << 20):
                yield chunk
        yield tail

    return chunks(), len(head) + path.stat().st_size + len(tail)


def upload(base_url: str, path: Path) -> int:
    content, length = _body(path)
    response = httpx.post(f"{base_url}/v1/jobs", content=content, timeout=600, headers={
        "Content-Type": f"multipart/form-data; boundary={BOUNDARY}",
        "Content-Length": str(length)})
    return response.status_code


def run_case(api: LiveApi, name: str, path: Path, uploads: int) -> dict[str, object]:
    load = os.getloadavg()[0]
    time.sleep(1.0)
    api.reset_peak()
    before = api.status_kb("VmRSS")
    t0 = time.monotonic()
    with ThreadPoolExecutor(uploads) as pool:
        statuses = list(pool.map(lambda _: upload(api.base_url, path), range(uploads)))
    seconds = time.monotonic() - t0
    peak = api.status_kb("VmHWM")
    return {"case": name, "uploads": uploads, "file_mb": path.stat().st_size / 1e6,
            "load": load, "before_mb": before / 1024, "peak_mb": peak / 1024,
            "growth_mb": (peak - before) / 1024, "seconds": seconds, "statuses": statuses}


def table(rows: list[dict[str, object]]) -> str:
    out = ["| case | uploads at once | file MB | load | RSS before MB | peak RSS MB | growth MB "
           "| wall s | answers |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['case']} | {r['uploads']} | {r['file_mb']:.0f} | {r['load']:.2f} | "
                   f"{r['before_mb']:.0f} | {r['peak_mb']:.0f} | {r['growth_mb']:.0f} | "
                   f"{r['seconds']:.1f} | {', '.join(map(str, r['statuses']))} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    args = ap.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="bench-upload-"))
    try:
        binary = write_binary(folder / "big_binary.stl", 2_000_000)
        ascii_ = write_ascii(folder / "big_ascii.stl", 100_000_000)
        small = write_binary(folder / "small.stl", 100)
        api = LiveApi(folder / "data", max_upload_mb="400", rate_limit_requests="0",
                      max_active_jobs_per_tenant="0").start()
        try:
            assert upload(api.base_url, small) == 202  # warm-up: imports, first request
            rows = [run_case(api, "binary", binary, 1), run_case(api, "binary", binary, 4),
                    run_case(api, "ascii", ascii_, 1)]
        finally:
            api.stop()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    text = table(rows)
    print(text)
    if any(s != 202 for r in rows for s in r["statuses"]):  # type: ignore[attr-defined]
        print("an upload was refused", file=sys.stderr)
        return 1
    when = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    put_section(args.out, BEGIN, END, (
        f"## Upload memory (bench/bench_upload.py, {when}, {platform.machine()}, "
        f"{os.cpu_count()} cores)\n\n"
        "A live `to2cad api` (embedded mode); 'growth' = the resident-set high-water mark "
        "during the case − the resident set just before it (issue 17 target: ≤ 50 MB for "
        "a 100 MB upload; before the streaming check: 123 → 373 MB for one, 971 MB for "
        "four). 'load' = 1-minute load average at the start of the case.\n\n" + text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
