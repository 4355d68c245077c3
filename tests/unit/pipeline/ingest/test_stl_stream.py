"""check_stl_stream: read_stl's verdict in bounded memory, read in bounded chunks.

(tests/fuzz/test_stl_fuzz.py compares the two verdicts on generated inputs.)"""

from __future__ import annotations

import io
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InvalidInput
from pipeline.ingest.stl import BINARY_RECORD_DTYPE, SNIFF_BYTES, read_stl
from pipeline.ingest.stl_stream import check_stl_stream
from tests.integration.samples import box_triangles

N_BIG = 200_000  # 10 MB of binary STL


class CountingReader(io.FileIO):
    """A real file that remembers how many bytes each read asked for."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, "rb")
        self.requests: list[int] = []

    def read(self, size: int = -1) -> bytes:  # type: ignore[override]
        self.requests.append(size)
        return super().read(size)


def _binary_file(path: Path, n: int, *, bad: int = 0) -> Path:
    records = np.zeros(n, dtype=BINARY_RECORD_DTYPE)
    rng = np.random.default_rng(7)
    records["corners"] = rng.uniform(-50, 50, (n, 3, 3)).astype(np.float32)
    records["corners"][:bad, 1, 2] = np.inf
    with open(path, "wb") as handle:
        handle.write(b"\0" * 80 + np.uint32(n).tobytes())
        handle.write(records.tobytes())
    return path


def _ascii_file(path: Path, repeats: int) -> Path:
    body = "".join("facet normal 0 0 1\n outer loop\n"
                   + "".join(f"  vertex {x:g} {y:g} {z:g}\n" for x, y, z in tri)
                   + " endloop\nendfacet\n" for tri in box_triangles())
    with open(path, "w") as handle:
        handle.write("solid big\n")
        for _ in range(repeats):
            handle.write(body)
        handle.write("endsolid big\n")
    return path


def test_binary_is_read_in_bounded_chunks_with_bounded_memory(tmp_path: Path) -> None:
    path = _binary_file(tmp_path / "big.stl", N_BIG)
    chunk = 50 * 4096
    with CountingReader(path) as reader:
        tracemalloc.start()
        try:
            n = check_stl_stream(reader, chunk_bytes=chunk)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert n == N_BIG
    assert max(reader.requests) <= max(chunk, SNIFF_BYTES) and -1 not in reader.requests
    assert len(reader.requests) >= path.stat().st_size // chunk
    # read_stl would hold the 10 MB file and a 14 MB float64 copy; the stream holds chunks
    assert peak < 4 * chunk + (2 << 20), peak


def test_ascii_is_read_in_bounded_chunks_with_bounded_memory(tmp_path: Path) -> None:
    path = _ascii_file(tmp_path / "big_ascii.stl", 1000)  # 12,000 facets, 1.2 MB
    chunk, window = 1 << 14, 1 << 15
    with CountingReader(path) as reader:
        tracemalloc.start()
        try:
            n = check_stl_stream(reader, chunk_bytes=chunk, window_chars=window)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert n == 12 * 1000 == len(read_stl(path.read_bytes()))
    assert max(reader.requests) <= max(chunk, SNIFF_BYTES) and -1 not in reader.requests
    assert peak < (1 << 20), peak  # read_stl holds the 1.2 MB twice, and a string per number


def test_non_finite_and_count_refusals_match_read_stl(tmp_path: Path) -> None:
    path = _binary_file(tmp_path / "nan.stl", 5000, bad=3)
    for check in (lambda: check_stl_stream(open(path, "rb"), chunk_bytes=50 * 7),
                  lambda: read_stl(path.read_bytes())):
        with pytest.raises(InvalidInput) as info:
            check()
        assert info.value.code == "non_finite_coordinates" and " 3 triangles" in str(info.value)
    with pytest.raises(InvalidInput) as info:
        check_stl_stream(open(path, "rb"), max_triangles=4999)
    assert info.value.code == "too_many_triangles"
    ascii_path = _ascii_file(tmp_path / "a.stl", 10)
    with pytest.raises(InvalidInput) as info:
        check_stl_stream(open(ascii_path, "rb"), max_triangles=119, chunk_bytes=100)
    assert info.value.code == "too_many_triangles"
    assert check_stl_stream(open(ascii_path, "rb"), max_triangles=120, chunk_bytes=100) == 120


def test_a_facet_longer_than_the_window_is_malformed() -> None:
    facet = ("facet normal 0 0 1 outer loop" + " " * 5000 + "vertex 0 0 0 vertex 1 0 0 "
             "vertex 0 1 0 endloop endfacet\n")
    data = f"solid x\n{facet}endsolid x\n".encode()
    assert len(read_stl(data)) == 1
    assert check_stl_stream(io.BytesIO(data), window_chars=8192) == 1
    with pytest.raises(InvalidInput) as info:
        check_stl_stream(io.BytesIO(data), chunk_bytes=250, window_chars=1024)
    assert info.value.code == "malformed_ascii_stl"
