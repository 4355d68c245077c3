"""Small STL inputs built in code: a valid box and every kind of bad upload."""

from __future__ import annotations

import struct

import numpy as np

_BOX_FACES = ((0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7),
              (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3))


def box_triangles(a: float = 20.0, b: float = 10.0, c: float = 5.0) -> np.ndarray:
    """(12, 3, 3) corners of an a x b x c mm box."""
    v = np.array([[x, y, z] for x in (0, a) for y in (0, b) for z in (0, c)], dtype=float)
    return v[np.array(_BOX_FACES)]


def binary_stl(triangles: np.ndarray, *, count: int | None = None, header: bytes = b"") -> bytes:
    out = bytearray(header[:80].ljust(80, b"\0"))
    out += struct.pack("<I", len(triangles) if count is None else count)
    for tri in triangles:
        out += struct.pack("<3f", 0, 0, 0) + struct.pack("<9f", *np.asarray(tri).ravel())
        out += b"\0\0"
    return bytes(out)


def box_stl() -> bytes:
    return binary_stl(box_triangles())


def tetrahedron_stl(edge_mm: float = 10.0) -> bytes:
    """284 bytes: the tetrahedron (0, 0, 0), edge e_x, edge e_y, edge e_z (outward faces).

    Issue 17 (F5): it held a worker for over 13 minutes in the analytical sheet's
    boolean, after a rank-deficient spline fit of its medial sheet."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * edge_mm
    return binary_stl(v[np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])])


def bad_inputs() -> dict[str, tuple[bytes, int, str]]:
    """name -> (file bytes, expected HTTP status, expected error code)."""
    box = box_stl()
    nan_box = box_triangles().copy()
    nan_box[3, 1, 2] = np.nan
    png = b"\x89PNG\r\n\x1a\n" + b"\0\0\0\rIHDR" + bytes(range(256)) * 4
    return {
        "empty": (b"", 422, "empty_file"),
        "truncated": (box[: len(box) - 70], 422, "truncated_stl"),
        "count_lies": (binary_stl(box_triangles(), count=7), 422, "triangle_count_mismatch"),
        "ascii_garbage": (b"solid part\n  this is not facet data at all\n  vertex 1 2\nendsolid",
                          422, "malformed_ascii_stl"),
        "nan": (binary_stl(nan_box), 422, "non_finite_coordinates"),
        "png": (png, 415, "unsupported_format"),
        "zero_triangles": (binary_stl(np.zeros((0, 3, 3))), 422, "no_triangles"),
    }
