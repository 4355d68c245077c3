"""``screen_triangles``: the numpy-only refusal of flat and degenerate soups at the door."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import InvalidInput
from pipeline.ingest.screen import screen_triangles
from tests.integration.samples import box_triangles


def _code(triangles: np.ndarray, **kwargs: float) -> str | None:
    try:
        screen_triangles(triangles, **kwargs)
    except InvalidInput as exc:
        return exc.code
    return None


def test_a_closed_box_passes_and_is_not_modified() -> None:
    box = box_triangles()
    before = box.copy()
    assert _code(box) is None
    assert np.array_equal(box, before)


def test_misoriented_shells_pass_because_the_bound_is_unsigned() -> None:
    # half the faces flipped and two copies of the box facing each other: a signed volume
    # would be about zero, yet ingest's repair can orient such a soup
    box = box_triangles()
    mixed = np.concatenate([box, box[:, ::-1] + 30.0])
    mixed[:6] = mixed[:6, ::-1]
    assert _code(mixed) is None


def test_flat_degenerate_and_tiny_soups_are_refused() -> None:
    flat = box_triangles()
    flat[:, :, 2] = 0.0
    assert _code(flat) == "degenerate_mesh"
    line = box_triangles()
    line[:, :, 1:] = 0.0
    assert _code(line) == "degenerate_mesh"
    # a box 1e-5 file units a side: in metres 0.01 mm, 1e-6 mm^3, which passes; in mm
    # 1e-15 mm^3, below MIN_VOLUME_MM3
    micro = box_triangles(1e-3, 1e-3, 1e-3) * 1e-2
    assert _code(micro, scale_to_mm=1000.0) is None
    assert _code(micro) == "degenerate_mesh"


def test_a_wrong_shape_is_a_programming_error() -> None:
    with pytest.raises(ValueError):
        screen_triangles(np.zeros((0, 3, 3)))
    with pytest.raises(ValueError):
        screen_triangles(np.zeros((4, 3)))
