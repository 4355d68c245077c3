"""The ``MedialAxis`` result and its serialisations (npz for reuse, binary PLY to view).

``medial.npz`` stores every array so that a later variant job can start from
the MAT instead of recomputing it; ``skeleton.ply`` is the binary PLY with the
per-vertex ``radius`` (float, mm) and ``label`` (int, see
:class:`pipeline.medial.classify.Label`) and the medial faces.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, fields

import numpy as np

from pipeline.errors import InvalidInput

__all__ = ["MedialAxis", "axis_to_npz", "axis_from_npz", "skeleton_ply", "read_skeleton_ply",
           "thickness_histogram"]

_SCHEMA = 1


@dataclass(frozen=True, eq=False)
class MedialAxis:
    """Sampled medial axis transform of a closed surface, mm.

    centers : (k, 3) float64 — ball centres.
    radii : (k,) float64 — ball radii (local thickness = 2 r).
    feature_points : (k, 2, 3) float64 — the two surface points each ball touches.
    source_index : (k,) int64 — the sample (prepared-mesh vertex) each ball came from.
    faces : (f, 3) int64 — medial triangles over the k points.
    labels : (k,) int8 — :class:`pipeline.medial.classify.Label` values.

    Arrays are stored read-only.
    """

    centers: np.ndarray
    radii: np.ndarray
    feature_points: np.ndarray
    source_index: np.ndarray
    faces: np.ndarray
    labels: np.ndarray

    def __post_init__(self) -> None:
        dtypes = {"centers": np.float64, "radii": np.float64, "feature_points": np.float64,
                  "source_index": np.int64, "faces": np.int64, "labels": np.int8}
        for name, dtype in dtypes.items():
            arr = np.array(getattr(self, name), dtype=dtype, copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        k = len(self.radii)
        shapes = {"centers": (k, 3), "feature_points": (k, 2, 3), "source_index": (k,),
                  "labels": (k,)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise InvalidInput(f"MedialAxis.{name} must be {shape}, "
                                   f"got {getattr(self, name).shape}")
        if self.faces.size == 0:
            object.__setattr__(self, "faces", np.zeros((0, 3), np.int64))
        elif self.faces.ndim != 2 or self.faces.shape[1] != 3 or self.faces.max() >= k:
            raise InvalidInput("MedialAxis.faces must be (f, 3) indices of its points")

    @property
    def n_points(self) -> int:
        return int(len(self.radii))


def axis_to_npz(axis: MedialAxis) -> bytes:
    """Compressed npz bytes of every array (plus a schema number)."""
    buf = io.BytesIO()
    arrays = {f.name: getattr(axis, f.name) for f in fields(axis)}
    np.savez_compressed(buf, schema=np.array(_SCHEMA), **arrays)
    return buf.getvalue()


def axis_from_npz(data: bytes) -> MedialAxis:
    """Inverse of :func:`axis_to_npz`; raises ``InvalidInput`` on foreign bytes."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            if int(npz["schema"]) != _SCHEMA:
                raise InvalidInput(f"medial.npz schema {int(npz['schema'])} is not {_SCHEMA}")
            return MedialAxis(**{f.name: npz[f.name] for f in fields(MedialAxis)})
    except (OSError, KeyError, ValueError) as exc:
        raise InvalidInput(f"not a medial.npz: {exc}") from exc


def skeleton_ply(axis: MedialAxis) -> bytes:
    """Binary little-endian PLY: vertices (x, y, z, radius float; label int), faces."""
    k, f = axis.n_points, len(axis.faces)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment to2cad medial axis, mm\n"
        f"element vertex {k}\nproperty float x\nproperty float y\nproperty float z\n"
        "property float radius\nproperty int label\n"
        f"element face {f}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    vert = np.zeros(k, dtype=[("xyz", "<f4", 3), ("radius", "<f4"), ("label", "<i4")])
    vert["xyz"], vert["radius"], vert["label"] = axis.centers, axis.radii, axis.labels
    face = np.zeros(f, dtype=[("n", "u1"), ("idx", "<i4", 3)])
    face["n"], face["idx"] = 3, axis.faces
    return header + vert.tobytes() + face.tobytes()


def read_skeleton_ply(data: bytes) -> dict[str, np.ndarray]:
    """Read what :func:`skeleton_ply` writes: ``centers``, ``radius``, ``label``, ``faces``."""
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise InvalidInput("not a binary PLY written by to2cad")
    head = data[:end].decode("ascii").splitlines()
    counts = {line.split()[1]: int(line.split()[2]) for line in head
              if line.startswith("element")}
    body = memoryview(data)[end + len(b"end_header\n"):]
    k, f = counts["vertex"], counts["face"]
    vert = np.frombuffer(body, dtype=[("xyz", "<f4", 3), ("radius", "<f4"), ("label", "<i4")],
                         count=k)
    face = np.frombuffer(body, dtype=[("n", "u1"), ("idx", "<i4", 3)], count=f,
                         offset=vert.nbytes)
    return {"centers": vert["xyz"].astype(np.float64), "radius": vert["radius"].copy(),
            "label": vert["label"].copy(), "faces": face["idx"].astype(np.int64)}


def thickness_histogram(radii: np.ndarray, n_bins: int = 10) -> dict[str, list[float]]:
    """Histogram of local thickness 2 r (mm): ``edges_mm`` (n_bins + 1) and ``counts``."""
    thickness = 2.0 * np.asarray(radii, dtype=np.float64)
    if thickness.size == 0:
        return {"edges_mm": [], "counts": []}
    lo, hi = float(thickness.min()), float(thickness.max())
    # numpy refuses bins narrower than float spacing (all radii equal to ~1e-15, e.g. an
    # exact torus): widen such a range to a relative 1e-6
    hi = max(hi, lo + 1e-6 * max(abs(lo), 1.0))
    counts, edges = np.histogram(thickness, bins=n_bins, range=(lo, hi))
    return {"edges_mm": [float(e) for e in edges], "counts": [int(c) for c in counts]}

