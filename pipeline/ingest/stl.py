"""STL reading with numpy only (binary fast path + ASCII parser + sniffing).

This module is imported by the API at the door to sniff uploads, so it must
not import trimesh, OCP, pymeshlab or gmsh.

Binary STL layout: 80-byte header, little-endian uint32 triangle count, then
per triangle 12 float32 (normal, three corners) and a uint16 attribute = 50
bytes. A binary header may itself begin with the word ``solid``; the format is
therefore decided by size consistency first, and only then by the text test.
"""

from __future__ import annotations

import re

import numpy as np

from pipeline.errors import InvalidInput
from pipeline.tolerances import MAX_TRIANGLES_DEFAULT

__all__ = ["read_stl", "sniff_stl", "sniff_head", "BINARY_RECORD_DTYPE", "SNIFF_BYTES"]

_HEADER_BYTES = 80
_PREFIX_BYTES = 84
_RECORD_BYTES = 50

BINARY_RECORD_DTYPE = np.dtype(
    [("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")]
)
assert BINARY_RECORD_DTYPE.itemsize == _RECORD_BYTES
#: records whose values sniffing judges, and the bytes of a file sniffing reads
_PLAUSIBLE_RECORDS = 256
SNIFF_BYTES = _PREFIX_BYTES + _PLAUSIBLE_RECORDS * _RECORD_BYTES

# Signatures of common non-mesh files people rename to .stl.
_FOREIGN_MAGIC = (
    b"\x89PNG",
    b"\xff\xd8\xff",  # JPEG
    b"GIF8",
    b"%PDF",
    b"PK\x03\x04",  # zip / 3MF / docx
    b"\x1f\x8b",  # gzip
    b"BM",
    b"ply",
    b"glTF",
    b"ISO-10303",
    b"\x7fELF",
)

_NUM = r"[-+]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf(?:inity)?)"
_VERTEX = rf"vertex\s+({_NUM})\s+({_NUM})\s+({_NUM})\s+"
#: one facet; ``facet normal …`` / ``endfacet`` are optional (ToOptix and
#: pytopo3d's voxel export write bare ``outer loop … endloop`` blocks)
_FACET_RE = re.compile(
    rf"(?:facet\s+normal\s+{_NUM}\s+{_NUM}\s+{_NUM}\s+)?outer\s+loop\s+"
    rf"{_VERTEX}{_VERTEX}{_VERTEX}endloop\b\s*(?:endfacet\b\s*)?",
    re.IGNORECASE,
)
_SOLID_RE = re.compile(r"solid\b[^\n]*\n?\s*", re.IGNORECASE)
_ENDSOLID_RE = re.compile(r"endsolid\b[^\n]*(?:\n|$)\s*", re.IGNORECASE)


def sniff_stl(data: bytes | memoryview) -> str:
    """Classify ``data`` as ``"binary"`` or ``"ascii"`` STL without parsing it fully.

    Raises
    ------
    InvalidInput
        ``empty_file``, ``unsupported_format``, ``truncated_stl`` or
        ``triangle_count_mismatch`` when the bytes cannot be an STL of either kind.
    """
    view = memoryview(data).cast("B")
    return sniff_head(bytes(view[:SNIFF_BYTES]), view.nbytes)


def sniff_head(head: bytes, size: int) -> str:
    """:func:`sniff_stl` from the first :data:`SNIFF_BYTES` of a file of ``size`` bytes
    (all that sniffing reads), so a caller can classify a file it streams."""
    if size == 0:
        raise InvalidInput("The file is empty.", code="empty_file")
    text_head = head[:1024]
    if size >= _PREFIX_BYTES:
        count = int(np.frombuffer(head[_HEADER_BYTES:_PREFIX_BYTES], "<u4")[0])
        if size == _PREFIX_BYTES + _RECORD_BYTES * count:
            return "binary"
    if text_head.lstrip()[:5].lower() == b"solid" and _looks_like_text(text_head):
        return "ascii"
    if any(text_head.startswith(magic) for magic in _FOREIGN_MAGIC) or _looks_like_text(text_head):
        raise InvalidInput(
            "The file is not an STL mesh (neither binary STL nor ASCII STL).",
            code="unsupported_format",
        )
    if size < _PREFIX_BYTES:
        raise InvalidInput(
            f"The file has {size} bytes, too short for a binary STL header (84 bytes).",
            code="unsupported_format",
        )
    count = int(np.frombuffer(head[_HEADER_BYTES:_PREFIX_BYTES], "<u4")[0])
    if not _records_look_plausible(head, size):
        raise InvalidInput(
            "The file is not an STL mesh (its records are not triangle data).",
            code="unsupported_format",
        )
    expected = _PREFIX_BYTES + _RECORD_BYTES * count
    if size < expected:
        raise InvalidInput(
            f"Binary STL is truncated: the header announces {count} triangles "
            f"({expected} bytes) but the file has only {size} bytes.",
            code="truncated_stl",
        )
    raise InvalidInput(
        f"Binary STL size does not match its header: {count} triangles need "
        f"{expected} bytes but the file has {size} bytes.",
        code="triangle_count_mismatch",
    )


def read_stl(
    data: bytes | memoryview, *, max_triangles: int = MAX_TRIANGLES_DEFAULT
) -> np.ndarray:
    """Parse a binary or ASCII STL.

    Parameters
    ----------
    data : bytes or memoryview
        The whole file.
    max_triangles : int
        Refuse files announcing more triangles than this (checked before any
        allocation proportional to the count).

    Returns
    -------
    triangles : (m, 3, 3) float64
        Triangle corners in file units; ``triangles[i, j]`` is corner ``j`` of
        triangle ``i``. Facet normals and attributes are ignored.

    Raises
    ------
    InvalidInput
        With code ``empty_file``, ``unsupported_format``, ``malformed_ascii_stl``,
        ``truncated_stl``, ``triangle_count_mismatch``, ``too_many_triangles``,
        ``no_triangles`` or ``non_finite_coordinates``.
    """
    kind = _sniff_with_limit(data, max_triangles)
    if kind == "binary":
        triangles = _read_binary(data)
    else:
        triangles = _read_ascii(data, max_triangles)
    if triangles.shape[0] == 0:
        raise InvalidInput("The STL contains no triangles.", code="no_triangles")
    if not np.isfinite(triangles).all():
        n_bad = int((~np.isfinite(triangles)).any(axis=(1, 2)).sum())
        raise InvalidInput(
            f"The STL has {n_bad} triangles with NaN or infinite coordinates.",
            code="non_finite_coordinates",
        )
    return triangles


def _sniff_with_limit(data: bytes | memoryview, max_triangles: int) -> str:
    view = memoryview(data).cast("B")
    return sniff_head_with_limit(bytes(view[:SNIFF_BYTES]), view.nbytes, max_triangles)


def sniff_head_with_limit(head: bytes, size: int, max_triangles: int) -> str:
    """Sniff, but answer ``too_many_triangles`` first for a plausible binary header."""
    if size >= _PREFIX_BYTES:
        count = int(np.frombuffer(head[_HEADER_BYTES:_PREFIX_BYTES], "<u4")[0])
        text_head = head[:1024]
        is_text = text_head.lstrip()[:5].lower() == b"solid" and _looks_like_text(text_head)
        foreign = any(text_head.startswith(m) for m in _FOREIGN_MAGIC)
        consistent = size == _PREFIX_BYTES + _RECORD_BYTES * count
        # with no complete record there is nothing to judge the header by: 84 random
        # bytes are a truncated (or foreign) file, not a billion-triangle STL
        has_record = size >= _PREFIX_BYTES + _RECORD_BYTES
        plausible = (has_record and not is_text and not foreign
                     and _records_look_plausible(head, size))
        if count > max_triangles and (consistent or plausible):
            raise InvalidInput(
                f"The STL announces {count} triangles; the limit is {max_triangles}.",
                code="too_many_triangles",
            )
    return sniff_head(head, size)


def _looks_like_text(head: bytes) -> bool:
    """True if the first bytes are printable ASCII/UTF-8 text (no NUL, few controls)."""
    if not head or b"\x00" in head:
        return False
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        # A multi-byte character may be cut at the 1024-byte boundary.
        if exc.start < len(head) - 4:
            return False
        text = head[: exc.start].decode("utf-8")
    controls = sum(1 for ch in text if ord(ch) < 32 and ch not in "\t\n\r\f\v")
    return controls == 0


def _records_look_plausible(head: bytes, size: int, n_check: int = _PLAUSIBLE_RECORDS) -> bool:
    """Heuristic: do the first complete 50-byte records hold finite, sane floats?

    Random bytes read as float32 give huge/denormal/NaN values in most records;
    a real (even truncated) STL gives finite coordinates of modest magnitude.
    With no complete record there is nothing to judge, so the answer is True.
    """
    n_avail = (size - _PREFIX_BYTES) // _RECORD_BYTES
    n = min(n_avail, n_check)
    if n <= 0:
        return True
    end = _PREFIX_BYTES + n * _RECORD_BYTES
    rec = np.frombuffer(head[_PREFIX_BYTES:end], BINARY_RECORD_DTYPE)
    with np.errstate(all="ignore"):
        values = np.concatenate([rec["normal"].reshape(n, 3), rec["corners"].reshape(n, 9)], axis=1)
        finite = np.isfinite(values).all(axis=1)
        sane = finite & (np.abs(values) < 1e9).all(axis=1)
        tiny = (values != 0) & (np.abs(values) < 1e-30)
        sane &= ~tiny.any(axis=1)
    return bool(sane.mean() >= 0.9)


def _read_binary(data: bytes | memoryview) -> np.ndarray:
    """Binary records → (m, 3, 3) float64 (size consistency already checked)."""
    view = memoryview(data).cast("B")
    records = np.frombuffer(view[_PREFIX_BYTES:], dtype=BINARY_RECORD_DTYPE)
    return records["corners"].astype(np.float64)


def _read_ascii(data: bytes | memoryview, max_triangles: int) -> np.ndarray:
    """Parse ASCII STL (one or several ``solid`` blocks) into (m, 3, 3) float64."""
    raw = bytes(data)
    n_facets = raw.lower().count(b"endloop")  # every facet has one, endfacet is optional
    if n_facets > max_triangles:
        raise InvalidInput(
            f"The STL has {n_facets} facets; the limit is {max_triangles}.",
            code="too_many_triangles",
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _malformed(f"it is not valid text (byte {exc.start})") from None
    numbers: list[tuple[str, ...]] = []
    pos = len(text) - len(text.lstrip())
    n_solids = 0
    while pos < len(text):
        m = _SOLID_RE.match(text, pos)
        if m is None:
            raise _malformed(f"expected 'solid' at {_where(text, pos)}")
        pos = m.end()
        n_solids += 1
        while True:
            f = _FACET_RE.match(text, pos)
            if f is None:
                break
            numbers.append(f.groups())
            pos = f.end()
        e = _ENDSOLID_RE.match(text, pos)
        if e is None:
            raise _malformed(f"expected 'facet' or 'endsolid' at {_where(text, pos)}")
        pos = e.end()
    if n_solids == 0:
        raise _malformed("no 'solid' block")
    if not numbers:
        return np.zeros((0, 3, 3), dtype=np.float64)
    return np.array(numbers, dtype=np.float64).reshape(-1, 3, 3)


def _where(text: str, pos: int) -> str:
    line = text.count("\n", 0, pos) + 1
    snippet = text[pos : pos + 30].split("\n")[0]
    return f"line {line} ({snippet!r})"


def _malformed(reason: str) -> InvalidInput:
    return InvalidInput(
        f"The file starts like an ASCII STL but is not valid: {reason}.",
        code="malformed_ascii_stl",
    )
