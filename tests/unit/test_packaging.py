"""Packaging (#18): the licence, the metadata, benchmarks that refuse to run without
their input, and the script that makes the README's picture and caption."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[2]
#: every script in bench/ that reads an input path (bench_ingest builds its own cases)
BENCH_WITH_INPUT = ("run_corpus", "bench_mat_remesh", "bench_medial", "bench_polygonal",
                    "bench_speed", "bench_variants")


def test_the_licence_is_the_apache_2_text_the_metadata_declares() -> None:
    text = (REPO / "LICENSE").read_text()
    assert text.lstrip().startswith("Apache License\n                           Version 2.0, "
                                    "January 2004")
    for section in ("1. Definitions.", "4. Redistribution.", "9. Accepting Warranty or "
                    "Additional Liability.", "END OF TERMS AND CONDITIONS"):
        assert section in text
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "Apache-2.0" and project["license-files"] == ["LICENSE"]


def test_python_311_to_313_are_accepted() -> None:
    from packaging.specifiers import SpecifierSet

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    spec = SpecifierSet(project["requires-python"])
    assert {"3.11.7", "3.12.1", "3.13.0"} <= set(spec.filter(["3.11.7", "3.12.1", "3.13.0"]))
    assert "3.10.13" not in spec
    assert f"{sys.version_info.major}.{sys.version_info.minor}.0" in spec
    # no invented home: any URL given is a real http(s) address
    for url in project.get("urls", {}).values():
        assert url.startswith("https://") and "example" not in url


@pytest.mark.parametrize("script", BENCH_WITH_INPUT)
def test_a_benchmark_without_its_input_exits_non_zero_and_writes_nothing(
        script: str, tmp_path: Path) -> None:
    out = tmp_path / "benchmarks.md"
    out.write_text("# Benchmarks\n\nkept\n")
    missing = tmp_path / "no-corpus"
    argv = [sys.executable, str(REPO / "bench" / f"{script}.py"), str(missing)]
    if script != "bench_mat_remesh":  # it prints its table and writes no file
        argv += ["--out", str(out)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode != 0, done.stdout[-500:]
    assert str(missing) in done.stderr and "Traceback" not in done.stderr
    assert out.read_text() == "# Benchmarks\n\nkept\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["benchmarks.md"]


def _readme_image() -> ModuleType:
    spec = importlib.util.spec_from_file_location("readme_image",
                                                  REPO / "docs" / "readme_image.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_caption_comes_from_a_report() -> None:
    module = _readme_image()
    report = {"strategy": "polygonal", "n_faces": 46, "faces_by_type": {"bspline": 46},
              "distance": {"p95_pct_diag": 0.2049}}
    text = module.caption(report)
    assert text.endswith("reconstructed by the polygonal strategy: 46 B-spline faces, "
                         "p95 deviation 0.20 % of the diagonal")
    mixed = dict(report, n_faces=50, faces_by_type={"bspline": 46, "cylinder": 4})
    assert "50 faces (46 B-spline, 4 cylindrical)" in module.caption(mixed)
    readme = (REPO / "README.md").read_text()
    updated = module.with_caption(readme, "docs/images/knuckle.png", text)
    assert f"![{text}](docs/images/knuckle.png)" in updated
    assert len(updated.splitlines()) == len(readme.splitlines())
    with pytest.raises(ValueError):
        module.with_caption("no image here", "docs/images/knuckle.png", text)


def test_the_readme_image_script_has_a_dry_path() -> None:
    done = subprocess.run([sys.executable, str(REPO / "docs" / "readme_image.py"), "--help"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "--dry-run" in done.stdout and "--from DIR" in done.stdout
