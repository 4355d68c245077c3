"""``to2cad warmup`` and the one line before the first numba compile (issue #19)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli import warmup
from cli.main import main


def test_a_cold_cache_is_announced_once_then_found_warm(tmp_path: Path) -> None:
    said: list[str] = []
    assert not warmup.kernels_warm(tmp_path)
    seconds = warmup.ensure_kernels(said.append, cache_dir=tmp_path)
    assert said == [warmup.ANNOUNCEMENT] and seconds is not None and seconds > 0
    assert warmup.kernels_warm(tmp_path)
    assert warmup.kernel_stamp(tmp_path).parent == tmp_path
    # warm: nothing runs and nothing is said
    assert warmup.ensure_kernels(said.append, cache_dir=tmp_path) is None
    assert said == [warmup.ANNOUNCEMENT]


def test_the_stamp_names_the_kernel_sources(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    before = warmup.kernel_stamp(tmp_path)
    assert before == warmup.kernel_stamp(tmp_path)  # deterministic
    # another set of kernel sources (an edited kernel, another install) → another stamp
    other = tmp_path / "pipeline"
    other.mkdir()
    (other / "k.py").write_text("import numba\n@numba.njit(cache=True)\ndef f():\n    return 1\n")
    monkeypatch.setattr(warmup, "_PIPELINE_DIR", other)
    assert warmup.kernel_stamp(tmp_path) != before


def test_warmup_command_compiles_and_says_the_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setattr(warmup, "_cache_dir", lambda: tmp_path)
    assert main(["warmup"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == f"to2cad warmup: {warmup.ANNOUNCEMENT}"
    assert err[-1].startswith("to2cad warmup: kernels ready in ") and err[-1].endswith(" s")
    assert warmup.kernels_warm(tmp_path)
    # warm, it still runs on demand (loads the cache) but announces no compile
    assert main(["warmup"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("to2cad warmup: kernels ready in ")
