"""STL validation in bounded memory: the verdict of :func:`~pipeline.ingest.stl.read_stl`
without holding the file or its triangles (the API checks uploads with it).

``read_stl`` needs the whole file in memory and returns a float64 copy of every
corner: 100 MB of binary STL cost about 250 MB. :func:`check_stl_stream` reads
a binary, seekable stream in chunks of ``chunk_bytes`` (binary records; ASCII
text) and keeps only counts, so its memory does not grow with the file. It
accepts what ``read_stl`` accepts and refuses what it refuses with the same
code (tests/fuzz compares the two), with one addition: an ASCII facet (or a
run of whitespace, or a ``solid`` name line) longer than ``window_chars`` is
``malformed_ascii_stl``, where ``read_stl`` would read on.

ASCII is read twice: first to count ``endloop`` (the limit comes first, as in
``read_stl``) and to check that the bytes are UTF-8 (a decoding error anywhere
comes before any grammar error), then to parse, facet by facet, with the same
regular expressions, in a window that slides over the text.
"""

from __future__ import annotations

import codecs
import re
from collections.abc import Callable
from typing import BinaryIO

import numpy as np

from pipeline.errors import InvalidInput
from pipeline.ingest import stl
from pipeline.tolerances import MAX_TRIANGLES_DEFAULT

__all__ = ["check_stl_stream", "STREAM_CHUNK_BYTES", "STREAM_WINDOW_CHARS"]

#: bytes of one read (a multiple of the 50-byte binary record)
STREAM_CHUNK_BYTES = 50 * 20_480
#: characters of ASCII text the parser sees past its position before it decides
STREAM_WINDOW_CHARS = 1 << 20
_RECORD = stl.BINARY_RECORD_DTYPE.itemsize
_PREFIX = 84
_WHITESPACE = re.compile(r"\s*")
_BATCH_FACETS = 1024


def check_stl_stream(handle: BinaryIO, *, max_triangles: int = MAX_TRIANGLES_DEFAULT,
                     chunk_bytes: int = STREAM_CHUNK_BYTES,
                     window_chars: int = STREAM_WINDOW_CHARS,
                     on_triangles: Callable[[np.ndarray], None] | None = None) -> int:
    """Validate the STL in ``handle`` (binary, seekable, read from its start).

    Returns
    -------
    n_triangles : int
        Triangles in the file, as ``len(read_stl(data))`` would be.

    ``on_triangles`` receives the corners block by block ((k, 3, 3) float64, file
    units, in file order), e.g. a :class:`pipeline.ingest.screen.SoupScreen`'s ``add``.

    Raises
    ------
    InvalidInput
        With the code ``read_stl`` would raise for the same bytes.
    """
    chunk_bytes = max(_RECORD, chunk_bytes - chunk_bytes % _RECORD)
    handle.seek(0, 2)
    size = handle.tell()
    handle.seek(0)
    kind = stl.sniff_head_with_limit(handle.read(stl.SNIFF_BYTES), size, max_triangles)
    if kind == "binary":
        n, n_bad = _check_binary(handle, size, chunk_bytes, on_triangles)
    else:
        _count_and_decode(handle, max_triangles, chunk_bytes)
        n, n_bad = _AsciiChecker(handle, chunk_bytes, window_chars, on_triangles).run()
    if n == 0:
        raise InvalidInput("The STL contains no triangles.", code="no_triangles")
    if n_bad:
        raise InvalidInput(f"The STL has {n_bad} triangles with NaN or infinite coordinates.",
                           code="non_finite_coordinates")
    return n


def _chunks(handle: BinaryIO, start: int, chunk_bytes: int):  # type: ignore[no-untyped-def]
    handle.seek(start)
    while chunk := handle.read(chunk_bytes):
        yield chunk


def _check_binary(handle: BinaryIO, size: int, chunk_bytes: int,
                  on_triangles: Callable[[np.ndarray], None] | None = None) -> tuple[int, int]:
    """(records, records with a non-finite corner); the size matched the header."""
    n = n_bad = 0
    carry = b""
    for chunk in _chunks(handle, _PREFIX, chunk_bytes):
        data = carry + chunk
        whole = len(data) - len(data) % _RECORD
        carry = data[whole:]
        corners = np.frombuffer(data[:whole], dtype=stl.BINARY_RECORD_DTYPE)["corners"]
        n += corners.shape[0]
        n_bad += int((~np.isfinite(corners)).any(axis=(1, 2)).sum())
        if on_triangles is not None and not n_bad and len(corners):
            on_triangles(corners.astype(np.float64))
    if n != (size - _PREFIX) // _RECORD:  # the file changed under us
        raise InvalidInput("The STL changed while it was being read.", code="truncated_stl")
    return n, n_bad


def _count_and_decode(handle: BinaryIO, max_triangles: int, chunk_bytes: int) -> None:
    """First pass over ASCII: the facet limit, then UTF-8 (as ``read_stl`` orders them)."""
    n_facets, tail = 0, b""
    decoder = codecs.getincrementaldecoder("utf-8")()
    offset, bad_at = 0, None
    for chunk in _chunks(handle, 0, chunk_bytes):
        lowered = tail + chunk.lower()
        n_facets += lowered.count(b"endloop")  # every facet has one; endfacet is optional
        tail = lowered[-6:]  # a word cut by the chunk border is counted once, next time
        if n_facets > max_triangles:
            raise InvalidInput(f"The STL has more than {max_triangles} facets; the limit is "
                               f"{max_triangles}.", code="too_many_triangles")
        if bad_at is None:
            pending = len(decoder.getstate()[0])
            try:
                decoder.decode(chunk)
            except UnicodeDecodeError as exc:
                bad_at = offset - pending + exc.start
        offset += len(chunk)
    if bad_at is None:
        try:
            decoder.decode(b"", final=True)
        except UnicodeDecodeError as exc:
            bad_at = offset - len(exc.object) + exc.start
    if bad_at is not None:
        raise stl._malformed(f"it is not valid text (byte {bad_at})")


class _AsciiChecker:
    """Second pass: ``read_stl``'s grammar over a window sliding along the text."""

    def __init__(self, handle: BinaryIO, chunk_bytes: int, window_chars: int,
                 on_triangles: Callable[[np.ndarray], None] | None = None) -> None:
        self.on_triangles = on_triangles
        self.source = _chunks(handle, 0, chunk_bytes)
        self.decoder = codecs.getincrementaldecoder("utf-8")()
        self.window = window_chars
        self.text, self.pos, self.eof = "", 0, False
        self.line = 1  # line number of text[0]
        self.n = self.n_bad = 0
        self.batch: list[tuple[str, ...]] = []

    def _fill(self) -> None:
        """Keep at least ``window`` characters past ``pos`` (or everything left)."""
        if self.eof or len(self.text) - self.pos >= self.window:
            return
        self.line += self.text.count("\n", 0, self.pos)
        parts = [self.text[self.pos:]]
        have = len(parts[0])
        while have < 2 * self.window:
            chunk = next(self.source, None)
            if chunk is None:
                parts.append(self.decoder.decode(b"", final=True))
                self.eof = True
                break
            parts.append(self.decoder.decode(chunk))
            have += len(parts[-1])
        self.text, self.pos = "".join(parts), 0

    def _match(self, pattern: re.Pattern[str]) -> re.Match[str] | None:
        """``pattern`` at ``pos``, decided as on the whole text; None if it does not match."""
        self._fill()
        m = pattern.match(self.text, self.pos)
        if m is None or self.eof or m.end() < len(self.text):
            return m  # a failure with a full window ahead is final: no facet is that long
        if self.text[m.end() - 1].isspace():
            return m  # the pattern's trailing whitespace; the caller skips the rest
        # The match runs to the window's end inside a word: it might go on. Nothing sane
        # is that long.
        raise stl._malformed(f"a token run longer than {self.window} characters at "
                             f"{self._where()}")

    def _skip_whitespace(self) -> None:
        while True:
            self._fill()
            m = _WHITESPACE.match(self.text, self.pos)
            assert m is not None
            self.pos = m.end()
            if self.eof or self.pos < len(self.text):
                return

    def _where(self) -> str:
        line = self.line + self.text.count("\n", 0, self.pos)
        snippet = self.text[self.pos:self.pos + 30].split("\n")[0]
        return f"line {line} ({snippet!r})"

    def _at_end(self) -> bool:
        self._fill()
        return self.eof and self.pos >= len(self.text)

    def _flush(self) -> None:
        if self.batch:
            values = np.array(self.batch, dtype=np.float64).reshape(-1, 3, 3)
            self.n += values.shape[0]
            self.n_bad += int((~np.isfinite(values)).any(axis=(1, 2)).sum())
            self.batch = []
            if self.on_triangles is not None and not self.n_bad:
                self.on_triangles(values)

    def run(self) -> tuple[int, int]:
        self._skip_whitespace()
        n_solids = 0
        while not self._at_end():
            m = self._match(stl._SOLID_RE)
            if m is None:
                raise stl._malformed(f"expected 'solid' at {self._where()}")
            self.pos = m.end()
            self._skip_whitespace()
            n_solids += 1
            while (f := self._match(stl._FACET_RE)) is not None:
                self.batch.append(f.groups())
                self.pos = f.end()
                self._skip_whitespace()
                if len(self.batch) >= _BATCH_FACETS:
                    self._flush()
            e = self._match(stl._ENDSOLID_RE)
            if e is None:
                raise stl._malformed(f"expected 'facet' or 'endsolid' at {self._where()}")
            self.pos = e.end()
            self._skip_whitespace()
        if n_solids == 0:
            raise stl._malformed("no 'solid' block")
        self._flush()
        return self.n, self.n_bad
