"""OpenBLAS's thread count, limited while a small sparse FE solve runs.

NumPy and SciPy wheels each load their own OpenBLAS (the scipy-openblas builds name
their entry points ``scipy_openblas_*64_``). OpenBLAS splits even level-1 calls on
vectors of ~10^4 doubles over one thread per core. The stiffness check's conjugate
gradients call ``dot`` a few hundred times per solve, and pyamg's dense coarse solve
(``pinv``) is an SVD: on the 2-core machine with its other core busy, the threads waited
for each other, and the steering knuckle variant's reconstruction solve took 12.8 s with
two threads and 2.3 s with one (same energies to 1e-15 relative). A worker runs one
process per core, so its cores are always busy.

:func:`blas_threads` sets every loaded OpenBLAS to ``n`` threads and restores the previous
counts afterwards. The count is process-wide: two pipeline runs in threads of one process
share it. Where ``/proc/self/maps`` or the entry points are missing (not Linux, another
BLAS), it does nothing.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["blas_threads", "openblas_thread_counts"]

#: (getter, setter) entry-point pairs, scipy-openblas's first
_ENTRY_POINTS = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


def _loaded_openblas_paths() -> list[str]:
    """Paths of the OpenBLAS shared libraries mapped into this process."""
    paths: list[str] = []
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            for line in maps:
                parts = line.split(None, 5)
                if len(parts) < 6:
                    continue
                path = parts[5].strip()
                name = os.path.basename(path).lower()
                if "openblas" in name and ".so" in name and path not in paths:
                    paths.append(path)
    except OSError:
        return []
    return paths


def _controls() -> list[tuple[Any, Any]]:
    """(get, set) functions of every loaded OpenBLAS that exports them."""
    out = []
    for path in _loaded_openblas_paths():
        try:  # RTLD_NOLOAD: the library already mapped, never a second copy
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD)
        except OSError:
            continue
        for get_name, set_name in _ENTRY_POINTS:
            get = getattr(lib, get_name, None)
            put = getattr(lib, set_name, None)
            if get is not None and put is not None:
                get.restype, get.argtypes = ctypes.c_int, []
                put.restype, put.argtypes = None, [ctypes.c_int]
                out.append((get, put))
                break
    return out


def openblas_thread_counts() -> list[int]:
    """The thread count of every loaded OpenBLAS (empty where none is found)."""
    return [int(get()) for get, _ in _controls()]


@contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """Run the ``with`` body with every loaded OpenBLAS on ``n`` threads (n >= 1)."""
    if n < 1:
        raise ValueError(f"blas_threads needs n >= 1, got {n}")
    controls = _controls()
    before = [int(get()) for get, _ in controls]
    for _, put in controls:
        put(n)
    try:
        yield
    finally:
        for (_, put), count in zip(controls, before, strict=True):
            put(count)
