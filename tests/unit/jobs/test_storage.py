from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from jobs.storage import LocalStorage, UnsafeName, media_type_for

JOB = "0123456789abcdef0123456789abcdef"


@pytest.fixture
def storage(tmp_path: Path) -> LocalStorage:
    return LocalStorage(tmp_path / "store")


def test_put_bytes_records_size_type_and_sha256(storage: LocalStorage) -> None:
    data = b"ISO-10303-21;\nHEADER;\n"
    stored = storage.put_bytes(JOB, "artifacts", "model.step", data)
    assert stored.size == len(data) and stored.media_type == "model/step"
    assert stored.sha256 == hashlib.sha256(data).hexdigest()
    assert storage.read_bytes(JOB, "artifacts", "model.step") == data
    assert storage.local_path(JOB, "artifacts", "model.step").parent.name == "artifacts"


def test_overwrite_replaces_atomically_and_leaves_no_temp_files(storage: LocalStorage) -> None:
    storage.put_bytes(JOB, "artifacts", "report.json", b"{}")
    path = storage.local_path(JOB, "artifacts", "report.json")
    inode_before = os.stat(path).st_ino
    storage.put_bytes(JOB, "artifacts", "report.json", b'{"n_faces": 1}')
    assert path.read_bytes() == b'{"n_faces": 1}'
    assert os.stat(path).st_ino != inode_before  # a new file renamed into place
    assert sorted(p.name for p in path.parent.iterdir()) == ["report.json"]


def test_failed_write_leaves_old_file_and_no_partial(storage: LocalStorage) -> None:
    storage.put_bytes(JOB, "artifacts", "mesh.msh", b"old")

    with pytest.raises(TypeError):
        storage.put_bytes(JOB, "artifacts", "mesh.msh", object())  # type: ignore[arg-type]
    folder = storage.local_path(JOB, "artifacts", "mesh.msh").parent
    assert [p.name for p in folder.iterdir()] == ["mesh.msh"]
    assert storage.read_bytes(JOB, "artifacts", "mesh.msh") == b"old"


def test_put_file_move_and_copy(storage: LocalStorage, tmp_path: Path) -> None:
    source = tmp_path / "upload.part"
    source.write_bytes(b"solid x\nendsolid x\n")
    stored = storage.put_file(JOB, "inputs", "model.stl", source, move=True)
    assert not source.exists() and stored.media_type == "model/stl"
    assert stored.sha256 == hashlib.sha256(b"solid x\nendsolid x\n").hexdigest()
    source.write_bytes(b"copy me")
    storage.put_file(JOB, "inputs", "load_case.json", source)
    assert source.exists() and storage.read_bytes(JOB, "inputs", "load_case.json") == b"copy me"


@pytest.mark.parametrize(
    "name", ["../escape", "..", ".hidden", "a/b", "a\\b", "", "x" * 200, "/etc/passwd",
             "model..step", "spaces are bad", "nul\x00byte"],
)
def test_unsafe_names_are_refused(storage: LocalStorage, name: str) -> None:
    with pytest.raises(UnsafeName):
        storage.put_bytes(JOB, "artifacts", name, b"x")


@pytest.mark.parametrize("job_id", ["../" + JOB[3:], "abc", JOB.upper(), JOB + "0", ""])
def test_unsafe_job_ids_are_refused(storage: LocalStorage, job_id: str) -> None:
    with pytest.raises(UnsafeName):
        storage.put_bytes(job_id, "artifacts", "model.step", b"x")
    with pytest.raises(UnsafeName):
        storage.delete_job(job_id)


def test_unknown_area_is_refused(storage: LocalStorage) -> None:
    with pytest.raises(UnsafeName):
        storage.put_bytes(JOB, "secrets", "x.txt", b"x")  # type: ignore[arg-type]


def test_symlink_escape_is_refused(storage: LocalStorage, tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    (storage.root / JOB).mkdir(parents=True)
    (storage.root / JOB / "artifacts").symlink_to(outside)
    with pytest.raises(UnsafeName):
        storage.put_bytes(JOB, "artifacts", "model.step", b"x")
    assert list(outside.iterdir()) == []


def test_delete_job_and_missing_files(storage: LocalStorage) -> None:
    storage.put_bytes(JOB, "artifacts", "preview.glb", b"glTF")
    assert storage.exists(JOB, "artifacts", "preview.glb")
    storage.delete_job(JOB)
    assert not storage.exists(JOB, "artifacts", "preview.glb")
    with pytest.raises(FileNotFoundError):
        storage.local_path(JOB, "artifacts", "preview.glb")
    storage.delete_job(JOB)  # idempotent


@pytest.mark.parametrize(
    "name, media_type",
    [("model.step", "model/step"), ("preview.glb", "model/gltf-binary"),
     ("report.json", "application/json"), ("mesh.msh", "text/plain"), ("mesh.inp", "text/plain"),
     ("mesh.vtu", "application/octet-stream"), ("whatever.bin", "application/octet-stream")],
)
def test_media_types(name: str, media_type: str) -> None:
    assert media_type_for(name) == media_type
