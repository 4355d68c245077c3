"""Artifact and input storage: one interface, a local folder or an S3-compatible store.

Layout: ``<root>/<job_id>/<area>/<name>`` (S3: the key
``<prefix><job_id>/<area>/<name>``, :mod:`jobs.s3storage`) with ``area`` ``inputs``,
``artifacts`` or ``state`` (private intermediate results a variant job reuses,
e.g. the pipeline's stored analysis; never listed as artifacts). Every write
goes to a temporary file in the destination folder and is published with
``os.replace``, so a reader sees either the old complete file or the new
complete file, never a partial one (an S3 object, single-part or multipart,
is visible only once complete). Names are checked against
a strict pattern: no separators, no ``..``, no hidden files.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from jobs.settings import Settings

Area = Literal["inputs", "artifacts", "state"]
AREAS: tuple[Area, ...] = ("inputs", "artifacts", "state")
#: the pipeline's analysis (``pipeline.analysis``) in a job's ``state`` area
ANALYSIS_STATE = "analysis.npz"

_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
_JOB_ID = re.compile(r"^[0-9a-f]{32}$")
_CHUNK = 1 << 20
#: mkstemp creates 0600 files; published artifacts are world-readable like any other file
FILE_MODE = 0o644

MEDIA_TYPES: dict[str, str] = {
    ".step": "model/step",
    ".stp": "model/step",
    ".glb": "model/gltf-binary",
    ".json": "application/json",
    ".msh": "text/plain",
    ".inp": "text/plain",
    ".bdf": "text/plain",
    ".vtu": "application/octet-stream",
    ".stl": "model/stl",
    ".ply": "application/octet-stream",
    ".html": "text/html",
    ".txt": "text/plain",
}


class UnsafeName(ValueError):
    """A job id or file name that could escape the storage root."""


class StorageUnavailable(OSError):
    """The store could not be reached or refused a request (after its retries).

    An ``OSError``, so that a failed artifact write takes the same path as a full disk.
    """


def media_type_for(name: str) -> str:
    return MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def check_name(name: str) -> str:
    if not _SAFE_NAME.fullmatch(name) or ".." in name:
        raise UnsafeName(f"unsafe file name: {name!r}")
    return name


def check_job_id(job_id: str) -> str:
    if not _JOB_ID.fullmatch(job_id):
        raise UnsafeName(f"unsafe job id: {job_id!r}")
    return job_id


@dataclass(frozen=True)
class StoredObject:
    name: str
    size: int
    media_type: str
    sha256: str


@dataclass(frozen=True)
class Download:
    """How the API hands one stored file to a client: exactly one of ``path`` (a local
    file, served with ranges), ``chunks`` (a stream from the store) or ``url`` (a
    presigned URL to redirect to) is set."""

    size: int | None
    path: Path | None = None
    chunks: Iterator[bytes] | None = None
    url: str | None = None


class Storage(ABC):
    """Where job inputs and artifacts live."""

    @abstractmethod
    def put_bytes(self, job_id: str, area: Area, name: str, data: bytes) -> StoredObject: ...

    @abstractmethod
    def put_file(self, job_id: str, area: Area, name: str, source: Path, *, move: bool = False
                 ) -> StoredObject: ...

    @abstractmethod
    def read_bytes(self, job_id: str, area: Area, name: str) -> bytes: ...

    @abstractmethod
    def download(self, job_id: str, area: Area, name: str, *, media_type: str) -> Download:
        """What the API serves for one file (raises FileNotFoundError if absent)."""

    @abstractmethod
    def exists(self, job_id: str, area: Area, name: str) -> bool: ...

    @abstractmethod
    def delete_job(self, job_id: str) -> None: ...

    @abstractmethod
    def delete_area(self, job_id: str, area: Area) -> None:
        """Remove every file of one area of a job (best effort)."""

    @abstractmethod
    def ping(self) -> None:
        """Raise if the store cannot be used (the readiness probe)."""


def open_storage(settings: Settings) -> Storage:
    """The store the settings name: S3 for ``storage_url``, else ``data_dir/jobs``."""
    if settings.storage_url is None:
        return LocalStorage(settings.storage_dir)
    from jobs.s3storage import S3Storage  # boto3 only where it is used

    return S3Storage.from_settings(settings)


class LocalStorage(Storage):
    """Per-job folders under ``root`` on a local or shared filesystem."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    def _path(self, job_id: str, area: Area, name: str | None = None) -> Path:
        if area not in AREAS:
            raise UnsafeName(f"unknown storage area: {area!r}")
        folder = self.root / check_job_id(job_id) / area
        path = folder / check_name(name) if name is not None else folder
        if not path.resolve().is_relative_to(self.root):  # symlinks pointing outside
            raise UnsafeName(f"path escapes the storage root: {path}")
        return path

    def put_bytes(self, job_id: str, area: Area, name: str, data: bytes) -> StoredObject:
        target = self._path(job_id, area, name)
        target.parent.mkdir(parents=True, exist_ok=True)
        digest = hashlib.sha256(data).hexdigest()
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".tmp-", suffix=".part")
        try:
            os.fchmod(fd, FILE_MODE)
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, target)
        except BaseException:
            unlink_quietly(Path(tmp))
            raise
        return StoredObject(name, len(data), media_type_for(name), digest)

    def put_file(self, job_id: str, area: Area, name: str, source: Path, *, move: bool = False
                 ) -> StoredObject:
        """Store the file at ``source``; with ``move`` it is renamed into place if possible."""
        target = self._path(job_id, area, name)
        target.parent.mkdir(parents=True, exist_ok=True)
        digest, size = hash_file(Path(source))
        if move:
            try:
                os.replace(source, target)
                return StoredObject(name, size, media_type_for(name), digest)
            except OSError:
                pass  # another filesystem: fall back to copy + replace
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".tmp-", suffix=".part")
        try:
            os.fchmod(fd, FILE_MODE)
            with os.fdopen(fd, "wb") as out, open(source, "rb") as src:
                shutil.copyfileobj(src, out, _CHUNK)
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp, target)
        except BaseException:
            unlink_quietly(Path(tmp))
            raise
        if move:
            unlink_quietly(Path(source))
        return StoredObject(name, size, media_type_for(name), digest)

    def read_bytes(self, job_id: str, area: Area, name: str) -> bytes:
        return self._path(job_id, area, name).read_bytes()

    def local_path(self, job_id: str, area: Area, name: str) -> Path:
        """The file's path (raises FileNotFoundError if absent)."""
        path = self._path(job_id, area, name)
        if not path.is_file():
            raise FileNotFoundError(path)
        return path

    def download(self, job_id: str, area: Area, name: str, *, media_type: str) -> Download:
        path = self.local_path(job_id, area, name)
        return Download(size=path.stat().st_size, path=path)

    def exists(self, job_id: str, area: Area, name: str) -> bool:
        return self._path(job_id, area, name).is_file()

    def delete_job(self, job_id: str) -> None:
        shutil.rmtree(self.root / check_job_id(job_id), ignore_errors=True)

    def delete_area(self, job_id: str, area: Area) -> None:
        shutil.rmtree(self._path(job_id, area), ignore_errors=True)

    def ping(self) -> None:
        if not os.access(self.root, os.W_OK | os.X_OK):
            raise StorageUnavailable(f"storage folder {self.root} is not writable")


def hash_file(path: Path) -> tuple[str, int]:
    """SHA-256 (hex) and size in bytes of a file, read in 1 MiB chunks."""
    digest, size = hashlib.sha256(), 0
    with open(path, "rb") as handle:
        while chunk := handle.read(_CHUNK):
            digest.update(chunk)
            size += len(chunk)
    return digest.hexdigest(), size


def unlink_quietly(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass
