"""pipeline.kernels.blas: every loaded OpenBLAS runs the body on n threads, and gets its
previous thread count back afterwards (also when the body raises)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.kernels.blas import blas_threads, openblas_thread_counts


def test_blas_threads_are_limited_inside_and_restored_after() -> None:
    import scipy.linalg  # noqa: F401 - loads SciPy's own OpenBLAS

    before = openblas_thread_counts()
    assert before  # NumPy's and SciPy's wheels ship OpenBLAS
    target = 1 if max(before) > 1 else 2  # a count that differs from the current one
    with blas_threads(target):
        inside = openblas_thread_counts()
        a = np.random.default_rng(0).random((50, 50))
        np.testing.assert_allclose(a @ np.linalg.inv(a), np.eye(50), atol=1e-9)
    assert inside == [target] * len(before)
    assert openblas_thread_counts() == before
    with pytest.raises(ValueError):
        with blas_threads(0):
            pass


def test_the_counts_come_back_when_the_body_raises() -> None:
    before = openblas_thread_counts()
    with pytest.raises(KeyError):
        with blas_threads(1 if max(before) > 1 else 2):
            raise KeyError("x")
    assert openblas_thread_counts() == before
