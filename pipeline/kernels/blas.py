"""OpenBLAS's thread count, limited while a small sparse FE solve runs.

NumPy and SciPy wheels each load their own OpenBLAS. OpenBLAS splits even level-1 calls
on vectors of ~10^4 doubles over one thread per core. The stiffness check's conjugate
gradients call ``dot`` a few hundred times per solve, and pyamg's dense coarse solve
(``pinv``) is an SVD: on the 2-core machine with its other core busy, the threads waited
for each other, and the steering knuckle variant's reconstruction solve took 12.8 s with
two threads and 2.3 s with one (same energies to 1e-15 relative). A worker runs one
process per core, so its cores are always busy.

:func:`blas_threads` sets every loaded BLAS to ``n`` threads and restores the previous
counts afterwards, through threadpoolctl (it finds the libraries mapped into the process
and calls their own thread-count entry points; numba's OpenMP pool is left alone). The
count is process-wide: two pipeline runs in threads of one process share it. Where no
BLAS is found, it does nothing.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_info, threadpool_limits

__all__ = ["blas_threads", "openblas_thread_counts"]


def openblas_thread_counts() -> list[int]:
    """The thread count of every loaded OpenBLAS (empty where none is found)."""
    return [int(lib["num_threads"]) for lib in threadpool_info()
            if lib.get("internal_api") == "openblas"]


@contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """Run the ``with`` body with every loaded BLAS on ``n`` threads (n >= 1)."""
    if n < 1:
        raise ValueError(f"blas_threads needs n >= 1, got {n}")
    with threadpool_limits(limits=n, user_api="blas"):
        yield
