"""The numba kernels' one-time compile, said out loud (``to2cad warmup``).

The pipeline's ``cache=True`` numba kernels compile for 20-45 s the first time they run
after an install and load from numba's on-disk cache afterwards. ``reconstruct``,
``variant`` and ``medial`` print one line before that first compile instead of
sitting silent; ``to2cad warmup`` compiles them on demand (the Docker image's build and
the worker's start-up call it).

Whether the cache is warm is told by a stamp file written after a successful compile,
beside numba's own cache: ``$NUMBA_CACHE_DIR`` when numba has one configured, else the
``pipeline`` package's ``__pycache__`` (numba's default place for these kernels), so
deleting either cache deletes the stamp with it. The stamp's name hashes numba's and
Python's versions and the source of every pipeline module that defines a kernel: an
upgrade or an edited kernel makes the next run announce its compile again.
"""

from __future__ import annotations

import hashlib
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["ANNOUNCEMENT", "kernel_stamp", "kernels_warm", "ensure_kernels", "warmup"]

ANNOUNCEMENT = "compiling kernels once, ~30 s (later runs load them from numba's cache)"
_PIPELINE_DIR = Path(__file__).resolve().parents[1] / "pipeline"


def _cache_dir() -> Path:
    import numba

    configured = getattr(numba.config, "CACHE_DIR", "")
    return Path(configured) if configured else _PIPELINE_DIR / "__pycache__"


def kernel_stamp(cache_dir: Path | None = None) -> Path:
    """The stamp file that marks this install's kernels as compiled."""
    import numba

    digest = hashlib.sha256(f"{numba.__version__} {platform.python_version()} "
                            f"{platform.machine()}".encode())
    for source in sorted(_PIPELINE_DIR.rglob("*.py")):
        text = source.read_bytes()
        if b"njit" in text:
            digest.update(source.relative_to(_PIPELINE_DIR).as_posix().encode() + text)
    return (cache_dir or _cache_dir()) / f"to2cad-kernels-{digest.hexdigest()[:16]}.stamp"


def kernels_warm(cache_dir: Path | None = None) -> bool:
    """True when this install's kernels were compiled into the cache already."""
    return kernel_stamp(cache_dir).is_file()


def ensure_kernels(announce: Callable[[str], None], *, cache_dir: Path | None = None,
                   force: bool = False) -> float | None:
    """Compile the kernels now if the cache is cold (or ``force``), after calling
    ``announce`` with :data:`ANNOUNCEMENT` when it is cold; the seconds it took, None
    when the cache was warm and nothing ran."""
    warm = kernels_warm(cache_dir)
    if warm and not force:
        return None
    if not warm:
        announce(ANNOUNCEMENT)
    from pipeline.run import compile_kernels

    started = time.perf_counter()
    compile_kernels()
    seconds = time.perf_counter() - started
    stamp = kernel_stamp(cache_dir)
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(f"compiled in {seconds:.1f} s\n")
    except OSError:  # a read-only install: the compile is cached by numba all the same
        pass
    return seconds


def warmup(cache_dir: Path | None = None) -> int:
    """``to2cad warmup``: compile (or load) every kernel; one line on stderr with the time."""
    def say(text: str) -> None:
        print(f"to2cad warmup: {text}", file=sys.stderr, flush=True)

    seconds = ensure_kernels(say, cache_dir=cache_dir, force=True)
    say(f"kernels ready in {seconds:.1f} s")
    return 0
