"""Fuzzing ``pipeline.ingest.stl.read_stl`` (the parser at the API's door) with hypothesis.

10,000 generated inputs across four families: raw bytes, a valid binary STL
with a lying count, flipped bytes, cuts or padding, the same mesh as ASCII
with replaced characters, inserted tokens or cuts, and binary headers
announcing up to four billion triangles. The only exception allowed
is ``InvalidInput`` with a documented code; a success must be an (m, 3, 3)
float64 array of finite corners.
"""

from __future__ import annotations

import io
import struct
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.errors import InvalidInput
from pipeline.ingest.stl import read_stl
from pipeline.ingest.stl_stream import check_stl_stream
from tests.integration.samples import binary_stl, box_triangles

CODES = {"empty_file", "unsupported_format", "malformed_ascii_stl", "truncated_stl",
         "triangle_count_mismatch", "too_many_triangles", "no_triangles",
         "non_finite_coordinates"}
MAX_TRIANGLES = 10_000
N_EXAMPLES = 10_000

_BOX = binary_stl(box_triangles())
_BOX_ASCII = "solid box\n" + "".join(
    "facet normal 0 0 1\n outer loop\n"
    + "".join(f"  vertex {x:g} {y:g} {z:g}\n" for x, y, z in tri)
    + " endloop\nendfacet\n" for tri in box_triangles()) + "endsolid box\n"
_TOKENS = ["solid", "endsolid", "facet", "normal", "outer", "loop", "vertex", "endloop",
           "endfacet", "0", "1.5", "-2e3", "nan", "inf", "1e309", ".5", "x", "\n", " ", "\0"]


def _mutate(draw: st.DrawFn, data: bytearray, alphabet: st.SearchStrategy[int]) -> None:
    for _ in range(draw(st.integers(0, 6))):
        data[draw(st.integers(0, len(data) - 1))] = draw(alphabet)


@st.composite
def binary_stls(draw: st.DrawFn) -> bytes:
    """The valid box STL with a lying count, random bytes, a cut or extra bytes."""
    data = bytearray(_BOX)
    if draw(st.booleans()):
        data[80:84] = struct.pack("<I", draw(st.integers(0, 2**32 - 1)))
    _mutate(draw, data, st.integers(0, 255))
    cut = draw(st.integers(-60, 60))
    return bytes(data[:len(data) - cut]) if cut >= 0 else bytes(data) + b"\0" * -cut


@st.composite
def ascii_stls(draw: st.DrawFn) -> bytes:
    """The box as ASCII STL with characters replaced, a token inserted, or a cut."""
    data = bytearray(_BOX_ASCII.encode())
    _mutate(draw, data, st.integers(0, 255))
    if draw(st.booleans()):
        at = draw(st.integers(0, len(data)))
        data[at:at] = f" {draw(st.sampled_from(_TOKENS))} ".encode()
    return bytes(data[:draw(st.integers(1, len(data)))]) if draw(st.booleans()) else bytes(data)


inputs = st.one_of(st.binary(max_size=400), binary_stls(), ascii_stls(),
                   st.integers(MAX_TRIANGLES + 1, 2**32 - 1).map(
                       lambda n: _BOX[:80] + struct.pack("<I", n) + _BOX[84:]))


@settings(max_examples=N_EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=inputs)
def test_read_stl_raises_only_invalid_input(data: bytes) -> None:
    try:
        triangles = read_stl(data, max_triangles=MAX_TRIANGLES)
    except InvalidInput as exc:
        assert exc.code in CODES, exc.code
        return
    assert triangles.dtype == np.float64 and triangles.ndim == 3
    assert triangles.shape[1:] == (3, 3) and 0 < len(triangles) <= MAX_TRIANGLES
    assert np.isfinite(triangles).all()


def test_the_seeds_of_the_mutations_are_valid() -> None:
    assert read_stl(_BOX).shape == read_stl(_BOX_ASCII.encode()).shape == (12, 3, 3)


@pytest.mark.parametrize("count", [4_000_000_000, 2**32 - 1, 1_000_000_000])
def test_billions_of_triangles_refused_before_allocation(count: int) -> None:
    data = binary_stl(box_triangles()[:4], count=count)  # four plausible records follow
    tracemalloc.start()
    try:
        with pytest.raises(InvalidInput) as info:
            read_stl(data, max_triangles=5_000_000)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert info.value.code in {"too_many_triangles", "truncated_stl"}
    assert peak < 1 << 20  # nothing proportional to the announced count (50 * 4e9 bytes)


@settings(max_examples=N_EXAMPLES // 4, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=inputs, chunk=st.sampled_from([50, 150, 4096]))
def test_streaming_check_gives_the_verdict_of_read_stl(data: bytes, chunk: int) -> None:
    """check_stl_stream (the API's constant-memory check) accepts what read_stl accepts
    and refuses the rest with the same code, with tiny chunks and a window of 512
    characters (four facets of the box), so every chunk and window border is crossed."""
    try:
        expected: str | int = len(read_stl(data, max_triangles=MAX_TRIANGLES))
    except InvalidInput as exc:
        expected = exc.code
    try:
        got: str | int = check_stl_stream(io.BytesIO(data), max_triangles=MAX_TRIANGLES,
                                          chunk_bytes=chunk, window_chars=512)
    except InvalidInput as exc:
        got = exc.code
    assert got == expected
