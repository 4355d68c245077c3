"""read_stl: golden parses and every documented bad-input code."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from pipeline.errors import InvalidInput
from pipeline.ingest.stl import read_stl, sniff_stl

TETRA = np.array(
    [
        [[0, 0, 0], [0, 1, 0], [1, 0, 0]],
        [[0, 0, 0], [1, 0, 0], [0, 0, 1]],
        [[0, 0, 0], [0, 0, 1], [0, 1, 0]],
        [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    ],
    dtype=np.float64,
)


def binary_stl(tris: np.ndarray, header: bytes = b"to2cad test", count: int | None = None) -> bytes:
    tris = np.asarray(tris, dtype="<f4").reshape(-1, 3, 3)
    n = len(tris) if count is None else count
    body = b"".join(
        struct.pack("<3f", 0, 0, 0) + t.tobytes() + struct.pack("<H", 0) for t in tris
    )
    return header.ljust(80, b"\0")[:80] + struct.pack("<I", n) + body


def ascii_stl(tris: np.ndarray, name: str = "part") -> bytes:
    lines = [f"solid {name}"]
    for t in tris:
        lines += ["  facet normal 0 0 0", "    outer loop"]
        lines += [f"      vertex {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in t]
        lines += ["    endloop", "  endfacet"]
    lines.append(f"endsolid {name}")
    return ("\n".join(lines) + "\n").encode()


def code_of(data: bytes, **kw) -> str:
    with pytest.raises(InvalidInput) as info:
        read_stl(data, **kw)
    return info.value.code


def test_binary_golden():
    tris = read_stl(binary_stl(TETRA))
    assert tris.shape == (4, 3, 3) and tris.dtype == np.float64
    np.testing.assert_array_equal(tris, TETRA)


def test_binary_with_solid_header_is_binary():
    data = binary_stl(TETRA, header=b"solid exported by some CAD tool")
    assert sniff_stl(data) == "binary"
    np.testing.assert_array_equal(read_stl(data), TETRA)


def test_memoryview_input():
    np.testing.assert_array_equal(read_stl(memoryview(binary_stl(TETRA))), TETRA)


def test_ascii_golden():
    tris = read_stl(ascii_stl(TETRA + 0.25))
    np.testing.assert_allclose(tris, TETRA + 0.25)


def test_ascii_scientific_crlf_and_multiple_solids():
    text = ascii_stl(TETRA[:2] * 1e-3, "a").decode().replace("\n", "\r\n")
    text += "SOLID b\n facet normal 0 0 1\n outer loop\n vertex 1E+0 0 0\n vertex 0 1 0\n"
    text += " vertex 0 0 -1.5e0\n endloop\n endfacet\nendsolid"
    tris = read_stl(text.encode())
    assert tris.shape == (3, 3, 3)
    np.testing.assert_allclose(tris[2], [[1, 0, 0], [0, 1, 0], [0, 0, -1.5]])


def test_empty_file():
    assert code_of(b"") == "empty_file"


def test_png_renamed():
    png = b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4
    assert code_of(png) == "unsupported_format"


def test_random_binary_junk():
    rng = np.random.default_rng(0)
    junk = rng.integers(0, 256, 5000, dtype=np.uint8).tobytes()
    assert code_of(junk) == "unsupported_format"


def test_short_binary_junk_and_plain_text():
    assert code_of(b"\x01\x02\x03") == "unsupported_format"
    assert code_of(b"hello, this is not a mesh\n" * 10) == "unsupported_format"


def test_malformed_ascii():
    assert code_of(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 1 2\nendsolid") == (
        "malformed_ascii_stl"
    )
    assert code_of(b"solid x\n this is garbage\n") == "malformed_ascii_stl"
    bad = ascii_stl(TETRA).replace(b"endsolid part", b"")
    assert code_of(bad) == "malformed_ascii_stl"


def test_truncated_binary():
    data = binary_stl(TETRA)
    assert code_of(data[:-30]) == "truncated_stl"
    assert code_of(data[:84]) == "truncated_stl"


def test_count_lies():
    assert code_of(binary_stl(TETRA, count=2)) == "triangle_count_mismatch"


def test_too_many_triangles_before_allocation():
    header_only = binary_stl(TETRA[:0], count=4_000_000_000)
    assert code_of(header_only) == "truncated_stl"  # no record to judge the header by
    assert code_of(binary_stl(TETRA, count=4_000_000_000)) == "too_many_triangles"
    assert code_of(binary_stl(TETRA), max_triangles=3) == "too_many_triangles"
    assert code_of(ascii_stl(TETRA), max_triangles=3) == "too_many_triangles"


def test_no_triangles():
    assert code_of(binary_stl(TETRA[:0])) == "no_triangles"
    assert code_of(b"solid empty\nendsolid empty\n") == "no_triangles"


def test_non_finite():
    bad = TETRA.copy()
    bad[1, 2, 0] = np.nan
    assert code_of(binary_stl(bad)) == "non_finite_coordinates"
    bad[1, 2, 0] = np.inf
    assert code_of(binary_stl(bad)) == "non_finite_coordinates"
    text = ascii_stl(TETRA).replace(b"vertex 1.0 0.0 0.0", b"vertex nan 0 0", 1)
    assert code_of(text) == "non_finite_coordinates"


def test_input_not_modified():
    data = bytearray(binary_stl(TETRA))
    before = bytes(data)
    tris = read_stl(memoryview(data))
    tris[:] = 7  # the result is a fresh array, not a view of the input
    assert bytes(data) == before


def test_stl_module_imports_no_geometry_kernels():
    import subprocess
    import sys

    code = ("import sys, pipeline.ingest.stl, pipeline.errors; "
            "heavy = {'OCP', 'trimesh', 'gmsh', 'pymeshlab', 'scipy', 'meshio'}; "
            "print(sorted(heavy & {m.split('.')[0] for m in sys.modules}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_truncated_binary_with_solid_header():
    data = binary_stl(np.tile(TETRA, (50, 1, 1)), header=b"solid binary-but-says-solid")
    assert code_of(data[:-7]) == "truncated_stl"
    assert code_of(data + b"\0" * 50) == "triangle_count_mismatch"
