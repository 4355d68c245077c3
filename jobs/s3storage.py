"""Job inputs and artifacts in an S3-compatible object store (AWS S3, MinIO, Ceph, ...).

Selected by ``TO2CAD_STORAGE_URL=s3://bucket/prefix``; the object key of a file
is ``<prefix><job_id>/<area>/<name>``, the local layout under a key prefix.
API and workers then share nothing but the store, the ledger and the broker:
they may run on different hosts with different data folders.

Publication is atomic: S3 makes an object visible only once its upload is
complete (a multipart upload only at ``CompleteMultipartUpload``, which
s3transfer aborts on failure), and the worker lists a job's artifacts in the
ledger only after every one was stored. Transient errors are retried by
botocore (``standard`` mode, ``s3_max_attempts`` tries with backoff); what
still fails is raised as :class:`~jobs.storage.StorageUnavailable` (an
``OSError``), a missing object as ``FileNotFoundError``.
"""

from __future__ import annotations

import errno
import hashlib
import logging
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import boto3
from boto3.s3.transfer import TransferConfig
from botocore.config import Config
from botocore.exceptions import BotoCoreError, ClientError

from jobs.storage import (
    AREAS,
    Area,
    Download,
    Storage,
    StorageUnavailable,
    StoredObject,
    UnsafeName,
    check_job_id,
    check_name,
    hash_file,
    media_type_for,
    unlink_quietly,
)

if TYPE_CHECKING:
    from jobs.settings import Settings

log = logging.getLogger(__name__)

_NOT_FOUND = {"404", "NoSuchKey", "NotFound"}
#: uploads above this go multipart (each part 16 MiB), so a 200 MB input needs no
#: single 200 MB request and a failed part is retried alone
_TRANSFER = TransferConfig(multipart_threshold=64 << 20, multipart_chunksize=16 << 20,
                           max_concurrency=4)
_CHUNK = 1 << 20
_DELETE_BATCH = 1000  # DeleteObjects takes at most 1000 keys


class S3Storage(Storage):
    """Per-job key prefixes in one bucket."""

    def __init__(self, bucket: str, prefix: str = "", *, client_kwargs: dict[str, Any],
                 public_endpoint_url: str | None = None, presign_expiry_s: int | None = None
                 ) -> None:
        """``prefix`` is "" or ends in "/"; ``presign_expiry_s`` set: downloads are
        presigned URLs (signed for ``public_endpoint_url`` if given)."""
        self.bucket = bucket
        self.prefix = prefix
        self._client_kwargs = client_kwargs
        self._public_endpoint_url = public_endpoint_url
        self._presign_expiry_s = presign_expiry_s
        self._local = threading.local()
        self._pid = os.getpid()

    @classmethod
    def from_settings(cls, settings: Settings) -> S3Storage:
        bucket, prefix = settings.s3_bucket_and_prefix
        secret = settings.s3_secret_access_key
        kwargs: dict[str, Any] = {
            "endpoint_url": settings.s3_endpoint_url,
            "region_name": settings.s3_region,
            "aws_access_key_id": settings.s3_access_key_id,
            "aws_secret_access_key": secret.get_secret_value() if secret else None,
            "config": Config(
                signature_version="s3v4", connect_timeout=5, read_timeout=60,
                retries={"mode": "standard", "max_attempts": settings.s3_max_attempts},
                s3={"addressing_style": settings.s3_addressing_style}),
        }
        return cls(bucket, prefix, client_kwargs=kwargs,
                   public_endpoint_url=settings.s3_public_endpoint_url,
                   presign_expiry_s=(settings.s3_presign_expiry_s
                                     if settings.s3_presign_downloads else None))

    # -- keys and clients ---------------------------------------------------

    def key(self, job_id: str, area: Area, name: str | None = None) -> str:
        """The object key of a file (``name``) or the key prefix of an area."""
        if area not in AREAS:
            raise UnsafeName(f"unknown storage area: {area!r}")
        base = f"{self.prefix}{check_job_id(job_id)}/{area}/"
        return base + check_name(name) if name is not None else base

    def _client(self, *, public: bool = False) -> Any:
        """A client per thread and process (a forked pool child must not reuse the
        parent's connections)."""
        if os.getpid() != self._pid:
            self._local, self._pid = threading.local(), os.getpid()
        attr = "public" if public else "client"
        client = getattr(self._local, attr, None)
        if client is None:
            kwargs = dict(self._client_kwargs)
            if public and self._public_endpoint_url:
                kwargs["endpoint_url"] = self._public_endpoint_url
            client = boto3.session.Session().client("s3", **kwargs)
            setattr(self._local, attr, client)
        return client

    def _fail(self, exc: Exception, doing: str, key: str) -> Exception:
        """The exception to raise for a failed request."""
        if isinstance(exc, ClientError):
            code = str(exc.response.get("Error", {}).get("Code", ""))
            if code in _NOT_FOUND:
                return FileNotFoundError(errno.ENOENT, f"no object s3://{self.bucket}/{key}")
            return StorageUnavailable(errno.EIO, f"S3 {doing} s3://{self.bucket}/{key}: "
                                      f"{code or type(exc).__name__}")
        return StorageUnavailable(errno.EIO, f"S3 {doing} s3://{self.bucket}/{key}: "
                                  f"{type(exc).__name__}: {exc}")

    # -- the Storage interface ----------------------------------------------

    def put_bytes(self, job_id: str, area: Area, name: str, data: bytes) -> StoredObject:
        key = self.key(job_id, area, name)
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise TypeError(f"put_bytes takes bytes, not {type(data).__name__}")
        digest = hashlib.sha256(data).hexdigest()
        media_type = media_type_for(name)
        try:
            self._client().put_object(Bucket=self.bucket, Key=key, Body=bytes(data),
                                      ContentType=media_type, Metadata={"sha256": digest})
        except (BotoCoreError, ClientError) as exc:
            raise self._fail(exc, "put", key) from exc
        return StoredObject(name, len(data), media_type, digest)

    def put_file(self, job_id: str, area: Area, name: str, source: Path, *, move: bool = False
                 ) -> StoredObject:
        """Upload the file at ``source`` (multipart above 64 MiB); ``move`` removes the
        source once the object is stored."""
        key = self.key(job_id, area, name)
        digest, size = hash_file(Path(source))
        media_type = media_type_for(name)
        try:
            self._client().upload_file(
                str(source), self.bucket, key, Config=_TRANSFER,
                ExtraArgs={"ContentType": media_type, "Metadata": {"sha256": digest}})
        except (BotoCoreError, ClientError) as exc:
            raise self._fail(exc, "upload", key) from exc
        except Exception as exc:  # s3transfer wraps failures of its own threads
            raise StorageUnavailable(errno.EIO, f"S3 upload s3://{self.bucket}/{key}: "
                                     f"{type(exc).__name__}: {exc}") from exc
        if move:
            unlink_quietly(Path(source))
        return StoredObject(name, size, media_type, digest)

    def read_bytes(self, job_id: str, area: Area, name: str) -> bytes:
        key = self.key(job_id, area, name)
        try:
            body = self._client().get_object(Bucket=self.bucket, Key=key)["Body"]
            with body:
                return bytes(body.read())
        except (BotoCoreError, ClientError) as exc:
            raise self._fail(exc, "get", key) from exc

    def download(self, job_id: str, area: Area, name: str, *, media_type: str) -> Download:
        key = self.key(job_id, area, name)
        try:
            if self._presign_expiry_s is not None:
                size = int(self._client().head_object(Bucket=self.bucket, Key=key)
                           ["ContentLength"])
                url = self._client(public=True).generate_presigned_url(
                    "get_object", ExpiresIn=self._presign_expiry_s,
                    Params={"Bucket": self.bucket, "Key": key,
                            "ResponseContentType": media_type,
                            "ResponseContentDisposition": f'attachment; filename="{name}"'})
                return Download(size=size, url=url)
            reply = self._client().get_object(Bucket=self.bucket, Key=key)
        except (BotoCoreError, ClientError) as exc:
            raise self._fail(exc, "get", key) from exc
        return Download(size=int(reply["ContentLength"]),
                        chunks=self._stream(reply["Body"], key))

    def _stream(self, body: Any, key: str) -> Iterator[bytes]:
        try:
            yield from body.iter_chunks(_CHUNK)
        except (BotoCoreError, ClientError) as exc:
            # the status line is gone already: the client sees a short body
            log.warning("S3 download of %s broke off: %s", key, exc)
            raise self._fail(exc, "stream", key) from exc
        finally:
            body.close()

    def exists(self, job_id: str, area: Area, name: str) -> bool:
        key = self.key(job_id, area, name)
        try:
            self._client().head_object(Bucket=self.bucket, Key=key)
            return True
        except (BotoCoreError, ClientError) as exc:
            failure = self._fail(exc, "head", key)
            if isinstance(failure, FileNotFoundError):
                return False
            raise failure from exc

    def delete_job(self, job_id: str) -> None:
        self._delete_prefix(f"{self.prefix}{check_job_id(job_id)}/")

    def delete_area(self, job_id: str, area: Area) -> None:
        self._delete_prefix(self.key(job_id, area))

    def _delete_prefix(self, prefix: str) -> None:
        """Delete every object under ``prefix`` (best effort, as the local rmtree)."""
        client = self._client()
        try:
            pages = client.get_paginator("list_objects_v2").paginate(Bucket=self.bucket,
                                                                     Prefix=prefix)
            keys = [item["Key"] for page in pages for item in page.get("Contents", [])]
            for start in range(0, len(keys), _DELETE_BATCH):
                batch = [{"Key": k} for k in keys[start:start + _DELETE_BATCH]]
                client.delete_objects(Bucket=self.bucket,
                                      Delete={"Objects": batch, "Quiet": True})
        except (BotoCoreError, ClientError) as exc:
            log.warning("could not delete s3://%s/%s*: %s", self.bucket, prefix, exc)

    def ping(self) -> None:
        try:
            self._client().head_bucket(Bucket=self.bucket)
        except (BotoCoreError, ClientError) as exc:
            raise self._fail(exc, "head bucket", "") from exc
