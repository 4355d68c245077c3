"""Streaming multipart parsing with the upload limit enforced while the body arrives.

FastAPI's ``UploadFile`` would read the whole body before our code runs, so
``POST /v1/jobs`` feeds ``request.stream()`` to python-multipart's push parser
and writes each part to a temporary file in the data directory (named after
the process that owns it: app/staging.py). A declared
``Content-Length`` over the limit is refused before reading anything; without
one, the byte count is checked chunk by chunk and the request is refused (413)
as soon as it passes the limit. On any error every temporary file is removed.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import ClientDisconnect

from app.errors import ApiError
from app.staging import PART_PREFIX, PART_SUFFIX

#: bytes a text part (``params``) may have
TEXT_PART_LIMIT = 1 << 20
#: longest multipart boundary accepted: python-multipart's own limit (RFC 2046 says 70;
#: some clients use more)
MAX_BOUNDARY_LENGTH = 256


@dataclass
class Part:
    name: str
    filename: str | None
    path: Path
    size: int = 0

    def read_text(self) -> str:
        try:
            return self.path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            message = f"Part {self.name!r} is not UTF-8 text."
            raise ApiError(422, "invalid_request", message) from exc


class MultipartUpload:
    """Collects the parts of one request into temporary files; use as a context manager."""

    def __init__(self, tmp_dir: Path, *, file_parts: set[str], text_parts: set[str],
                 max_bytes: int, part_prefix: str = PART_PREFIX) -> None:
        self.tmp_dir, self.max_bytes, self.part_prefix = tmp_dir, max_bytes, part_prefix
        self.file_parts, self.text_parts = file_parts, text_parts
        self.parts: dict[str, Part] = {}
        self._current: Part | None = None
        self._handle: Any = None
        self._header_field = b""
        self._header_value = b""
        self._headers: dict[bytes, bytes] = {}
        self._ended = False

    def __enter__(self) -> MultipartUpload:
        return self

    def __exit__(self, *_: object) -> None:
        self.cleanup()

    def cleanup(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None
        for part in self.parts.values():
            part.path.unlink(missing_ok=True)

    async def read(self, content_type: str | None, content_length: str | None,
                   stream: AsyncIterator[bytes]) -> dict[str, Part]:
        boundary = _boundary(content_type)
        _check_declared_length(content_length, self.max_bytes)
        received = 0
        try:
            parser = MultipartParser(boundary, callbacks=self._callbacks())  # type: ignore[arg-type]
            async for chunk in stream:
                received += len(chunk)
                if received > self.max_bytes:
                    raise _too_large(self.max_bytes)
                parser.write(chunk)
            parser.finalize()
        except FormParserError as exc:  # every parser error, also a refused boundary
            raise ApiError(422, "invalid_request", f"Malformed multipart body: {exc}") from exc
        except ClientDisconnect as exc:
            message = "The client disconnected during the upload."
            raise ApiError(400, "bad_request", message) from exc
        if self._current is not None or not self._ended:
            raise ApiError(422, "invalid_request",
                           "The multipart body is incomplete (no closing boundary).")
        return self.parts

    # -- parser callbacks ----------------------------------------------------

    def _callbacks(self) -> dict[str, Any]:
        return {
            "on_part_begin": self._on_part_begin, "on_header_field": self._on_header_field,
            "on_header_value": self._on_header_value, "on_header_end": self._on_header_end,
            "on_headers_finished": self._on_headers_finished, "on_part_data": self._on_part_data,
            "on_part_end": self._on_part_end, "on_end": self._on_end,
        }

    def _on_end(self) -> None:
        self._ended = True

    def _on_part_begin(self) -> None:
        self._headers = {}

    def _on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._header_field += data[start:end]

    def _on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._header_value += data[start:end]

    def _on_header_end(self) -> None:
        self._headers[self._header_field.lower()] = self._header_value
        self._header_field = self._header_value = b""

    def _on_headers_finished(self) -> None:
        _, options = parse_options_header(self._headers.get(b"content-disposition", b""))
        name = options.get(b"name", b"").decode("utf-8", "replace")
        if name not in self.file_parts | self.text_parts:
            allowed = ", ".join(sorted(self.file_parts | self.text_parts))
            raise ApiError(422, "unexpected_part", f"Unexpected part {name!r}; allowed: {allowed}.")
        if name in self.parts:
            raise ApiError(422, "duplicate_part", f"Part {name!r} was sent twice.")
        raw_filename = options.get(b"filename")
        filename = raw_filename.decode("utf-8", "replace") if raw_filename is not None else None
        fd, path = tempfile.mkstemp(dir=self.tmp_dir, prefix=f"{self.part_prefix}{name}-",
                                    suffix=PART_SUFFIX)
        self._handle = os.fdopen(fd, "wb")
        self._current = self.parts[name] = Part(name, filename, Path(path))

    def _on_part_data(self, data: bytes, start: int, end: int) -> None:
        assert self._current is not None and self._handle is not None
        self._current.size += end - start
        if self._current.name in self.text_parts and self._current.size > TEXT_PART_LIMIT:
            raise ApiError(413, "upload_too_large", f"Part {self._current.name!r} is too large.")
        self._handle.write(data[start:end])

    def _on_part_end(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None
        self._current = None


def _boundary(content_type: str | None) -> bytes:
    media_type, options = parse_options_header(content_type or "")
    if media_type != b"multipart/form-data":
        raise ApiError(415, "unsupported_media_type",
                       "POST /v1/jobs expects multipart/form-data.")
    boundary = options.get(b"boundary")
    if not boundary:
        raise ApiError(422, "invalid_request", "The multipart Content-Type has no boundary.")
    if len(boundary) > MAX_BOUNDARY_LENGTH:
        raise ApiError(422, "invalid_request", f"The multipart boundary has {len(boundary)} "
                       f"characters; at most {MAX_BOUNDARY_LENGTH} (RFC 2046 allows 70).")
    return boundary


def _check_declared_length(content_length: str | None, max_bytes: int) -> None:
    if content_length is None:
        return
    if not re.fullmatch(r"\d{1,18}", content_length.strip()):
        raise ApiError(400, "bad_request", "Invalid Content-Length header.")
    if int(content_length) > max_bytes:
        raise _too_large(max_bytes)


def _too_large(max_bytes: int) -> ApiError:
    return ApiError(413, "upload_too_large",
                    f"The upload exceeds the limit of {max_bytes / (1024 * 1024):g} MB.",
                    headers={"Connection": "close"})


def safe_filename(name: str | None, default: str) -> str:
    """A display-safe base name of an uploaded file (never used as a storage path)."""
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(name or "").name).strip("._")
    return base[:128] or default
