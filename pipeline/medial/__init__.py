"""Medial axis transform (DESIGN §3.3): shrinking ball, Voronoi poles, medial mesh,
regularisation and classification."""

import numba as _numba

# The TBB in this environment is too old for numba (it warns on every first
# parallel call); OpenMP and the workqueue layer are equally fast here.
_numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]  # type: ignore[attr-defined]
