"""Fixtures of the pipeline unit tests (shapes live in pipeline_shapes.py)."""

from pipeline_shapes import box_stl, plate_stl  # noqa: F401 - re-exported fixtures
