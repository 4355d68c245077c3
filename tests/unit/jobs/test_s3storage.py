"""S3Storage against a real S3-protocol server process (moto's standalone server)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import httpx
import pytest

import jobs.s3storage as s3storage
from jobs.s3storage import S3Storage
from jobs.settings import Settings
from jobs.storage import StorageUnavailable, UnsafeName, open_storage
from tests.conftest import S3Server

JOB = "0123456789abcdef0123456789abcdef"
OTHER = "fedcba9876543210fedcba9876543210"


def _settings(s3_server: S3Server, bucket: str, tmp_path: Path, **extra: object) -> Settings:
    env = s3_server.settings_env(bucket, prefix="svc/jobs")
    return Settings(data_dir=tmp_path / "data", **env, **extra)  # type: ignore[arg-type]


@pytest.fixture
def bucket(s3_server: S3Server) -> str:
    return s3_server.new_bucket()


@pytest.fixture
def store(s3_server: S3Server, bucket: str, tmp_path: Path) -> S3Storage:
    storage = open_storage(_settings(s3_server, bucket, tmp_path))
    assert isinstance(storage, S3Storage)
    return storage


def test_settings_select_s3_and_split_the_url(s3_server: S3Server, bucket: str,
                                              tmp_path: Path) -> None:
    settings = _settings(s3_server, bucket, tmp_path)
    assert settings.s3_bucket_and_prefix == (bucket, "svc/jobs/")
    settings.ensure_directories()
    assert not settings.storage_dir.exists()  # nothing local for the job files
    assert s3_server.secret_access_key not in repr(settings)  # a SecretStr


@pytest.mark.parametrize("url", ["s3://", "s3://A_bucket/x", "file:///tmp", "s3://b/../x",
                                 "s3://ab"])
def test_bad_storage_urls_are_refused_at_start_up(url: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        Settings(data_dir=tmp_path, storage_url=url)


def test_a_lone_access_key_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="go together"):
        Settings(data_dir=tmp_path, storage_url="s3://bucket1/p", s3_access_key_id="k")


def test_put_read_and_the_objects_metadata(store: S3Storage, s3_server: S3Server,
                                           bucket: str) -> None:
    data = b"ISO-10303-21;\nHEADER;\n"
    stored = store.put_bytes(JOB, "artifacts", "model.step", data)
    assert stored.size == len(data) and stored.media_type == "model/step"
    assert stored.sha256 == hashlib.sha256(data).hexdigest()
    assert store.read_bytes(JOB, "artifacts", "model.step") == data
    head = s3_server.client().head_object(Bucket=bucket,
                                          Key=f"svc/jobs/{JOB}/artifacts/model.step")
    assert head["ContentType"] == "model/step" and head["Metadata"]["sha256"] == stored.sha256
    assert store.exists(JOB, "artifacts", "model.step")
    assert not store.exists(JOB, "artifacts", "preview.glb")
    with pytest.raises(FileNotFoundError):
        store.read_bytes(JOB, "state", "analysis.npz")


def test_put_file_moves_and_copies(store: S3Storage, tmp_path: Path) -> None:
    source = tmp_path / "upload.part"
    source.write_bytes(b"solid x\nendsolid x\n")
    stored = store.put_file(JOB, "inputs", "model.stl", source, move=True)
    assert not source.exists() and stored.media_type == "model/stl"
    assert stored.sha256 == hashlib.sha256(b"solid x\nendsolid x\n").hexdigest()
    source.write_bytes(b"copy me")
    store.put_file(JOB, "inputs", "load_case.json", source)
    assert source.exists() and store.read_bytes(JOB, "inputs", "load_case.json") == b"copy me"


def test_a_large_upload_goes_multipart_and_arrives_whole(
        store: S3Storage, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from boto3.s3.transfer import TransferConfig

    # S3's smallest part is 5 MiB: 11 MiB in three parts (the production threshold
    # is 64 MiB, the same code path)
    monkeypatch.setattr(s3storage, "_TRANSFER", TransferConfig(
        multipart_threshold=5 << 20, multipart_chunksize=5 << 20))
    payload = bytes(range(256)) * (11 * 4096)
    source = tmp_path / "big.stl"
    source.write_bytes(payload)
    stored = store.put_file(JOB, "inputs", "model.stl", source)
    assert stored.size == len(payload) == 11 << 20
    assert store.read_bytes(JOB, "inputs", "model.stl") == payload


def test_downloads_stream_in_chunks(store: S3Storage) -> None:
    payload = b"x" * (3 << 20) + b"end"
    store.put_bytes(JOB, "artifacts", "mesh.msh", payload)
    found = store.download(JOB, "artifacts", "mesh.msh", media_type="text/plain")
    assert found.url is None and found.path is None and found.size == len(payload)
    assert found.chunks is not None
    chunks = list(found.chunks)
    assert len(chunks) >= 3 and b"".join(chunks) == payload
    with pytest.raises(FileNotFoundError):
        store.download(JOB, "artifacts", "absent.step", media_type="model/step")


def test_presigned_downloads_use_the_public_endpoint(s3_server: S3Server, bucket: str,
                                                     tmp_path: Path) -> None:
    public = s3_server.endpoint_url.replace("127.0.0.1", "localhost")
    store = open_storage(_settings(s3_server, bucket, tmp_path, s3_presign_downloads=True,
                                   s3_public_endpoint_url=public, s3_presign_expiry_s=60))
    store.put_bytes(JOB, "artifacts", "preview.glb", b"glTF-bytes")
    found = store.download(JOB, "artifacts", "preview.glb", media_type="model/gltf-binary")
    assert found.url is not None and found.url.startswith(public) and found.size == 10
    reply = httpx.get(found.url, timeout=10)
    assert reply.status_code == 200 and reply.content == b"glTF-bytes"
    assert reply.headers["content-type"] == "model/gltf-binary"
    assert 'filename="preview.glb"' in reply.headers["content-disposition"]
    with pytest.raises(FileNotFoundError):
        store.download(JOB, "artifacts", "absent.glb", media_type="model/gltf-binary")


def test_delete_area_and_job_remove_every_object_in_batches(
        store: S3Storage, s3_server: S3Server, bucket: str,
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(s3storage, "_DELETE_BATCH", 3)  # 7 objects: three DeleteObjects calls
    for i in range(5):
        store.put_bytes(JOB, "artifacts", f"part{i}.txt", b"a")
    store.put_bytes(JOB, "state", "analysis.npz", b"s")
    store.put_bytes(JOB, "inputs", "model.stl", b"m")
    store.put_bytes(OTHER, "artifacts", "model.step", b"other job")

    def keys() -> list[str]:
        reply = s3_server.client().list_objects_v2(Bucket=bucket, Prefix="svc/jobs/")
        return sorted(item["Key"] for item in reply.get("Contents", []))

    store.delete_area(JOB, "artifacts")
    assert keys() == [f"svc/jobs/{JOB}/inputs/model.stl", f"svc/jobs/{JOB}/state/analysis.npz",
                      f"svc/jobs/{OTHER}/artifacts/model.step"]
    store.delete_job(JOB)
    assert keys() == [f"svc/jobs/{OTHER}/artifacts/model.step"]


@pytest.mark.parametrize("name", ["../escape", "..", ".hidden", "a/b", "", "x" * 200,
                                  "nul\x00byte"])
def test_unsafe_names_never_become_keys(store: S3Storage, name: str) -> None:
    with pytest.raises(UnsafeName):
        store.put_bytes(JOB, "artifacts", name, b"x")
    with pytest.raises(UnsafeName):
        store.put_bytes("../" + JOB[3:], "artifacts", "model.step", b"x")


def test_an_unreachable_or_missing_store_is_a_storage_error(
        s3_server: S3Server, bucket: str, tmp_path: Path) -> None:
    store = open_storage(_settings(s3_server, bucket, tmp_path))
    store.ping()
    missing = open_storage(_settings(s3_server, "no-such-bucket-here", tmp_path))
    with pytest.raises(OSError):
        missing.ping()
    dead = open_storage(Settings(data_dir=tmp_path / "d", storage_url=f"s3://{bucket}/p",
                                 s3_endpoint_url="http://127.0.0.1:9", s3_max_attempts=1,
                                 s3_access_key_id="k", s3_secret_access_key="s"))
    with pytest.raises(StorageUnavailable) as caught:
        dead.put_bytes(JOB, "artifacts", "model.step", b"x")
    assert isinstance(caught.value, OSError) and "model.step" in str(caught.value)
    with pytest.raises(StorageUnavailable):
        dead.ping()
