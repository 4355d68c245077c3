"""The analytical footprint raster: the cells whose centres a triangle holds, found row by
row, are the cells the plain test of every cell of the triangle's bounding box finds —
on fat triangles, long slivers (a CAD box's fans), triangles on the raster's rows and
columns, zero-area triangles and triangles partly off the raster."""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.analytical.plates import _mark_triangles


def _every_bbox_cell(shape: tuple[int, int], tri: np.ndarray) -> np.ndarray:
    """The reference: the same centre-in-triangle test on every cell of each bounding box."""
    covered = np.zeros(shape, bool)
    for t in tri:
        lo = np.clip(np.ceil(t.min(axis=0)), 0, np.array(shape) - 1).astype(int)
        hi = np.clip(np.floor(t.max(axis=0)), 0, np.array(shape) - 1).astype(int)
        if (t.max(axis=0) < 0).any() or (t.min(axis=0) > np.array(shape) - 1).any():
            continue
        i, j = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1),
                           indexing="ij")
        i, j = i.ravel().astype(float), j.ravel().astype(float)
        side = [(t[(k + 1) % 3, 0] - t[k, 0]) * (j - t[k, 1])
                - (t[(k + 1) % 3, 1] - t[k, 1]) * (i - t[k, 0]) for k in range(3)]
        eps = 1e-9
        inside = ((side[0] >= -eps) & (side[1] >= -eps) & (side[2] >= -eps)) | \
            ((side[0] <= eps) & (side[1] <= eps) & (side[2] <= eps))
        covered[i[inside].astype(int), j[inside].astype(int)] = True
    return covered


def _triangles(rng: np.random.Generator) -> np.ndarray:
    fat = rng.uniform(-5, 65, (200, 3, 2))
    # slivers: a long edge across the raster and a third corner a hair off it
    a, b = rng.uniform(0, 60, (300, 2)), rng.uniform(0, 60, (300, 2))
    t = rng.uniform(0, 1, (300, 1))
    c = a + t * (b - a) + rng.normal(0, 1e-3, (300, 2))
    slivers = np.stack([a, b, c], axis=1)
    # corners on cell centres and on rows/columns, and zero-area triangles
    grid = rng.integers(0, 60, (200, 3, 2)).astype(float)
    line = np.stack([a[:50], b[:50], 0.5 * (a[:50] + b[:50])], axis=1)
    flat_row = np.stack([np.column_stack([np.full(50, 7.0), rng.uniform(0, 60, 50)])
                         for _ in range(3)], axis=1)
    return np.concatenate([fat, slivers, grid, line, flat_row])


def test_the_row_by_row_cells_are_the_bounding_box_cells() -> None:
    rng = np.random.default_rng(19)
    tri = _triangles(rng)
    shape = (61, 57)
    covered = np.zeros(shape, bool)
    _mark_triangles(covered, tri)
    expected = _every_bbox_cell(shape, tri)
    assert covered.sum() > 500  # the test sees cells, not an empty raster
    np.testing.assert_array_equal(covered, expected)


def test_each_kind_alone_matches_too() -> None:
    rng = np.random.default_rng(7)
    tri = _triangles(rng)
    for part in (tri[:200], tri[200:500], tri[500:700], tri[700:]):
        covered = np.zeros((61, 57), bool)
        _mark_triangles(covered, part)
        np.testing.assert_array_equal(covered, _every_bbox_cell((61, 57), part))
