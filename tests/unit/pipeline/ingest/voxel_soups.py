"""Voxel-face soups built in code, as TO solvers write them (pytopo3d's voxel export,
ToOptix): the faces of solid cells, optionally the faces between two solid cells twice,
windings and square diagonals at random, as bare ``outer loop`` ASCII."""

from __future__ import annotations

import numpy as np


def soup_triangles(cells: np.ndarray, cell_mm: tuple[float, float, float] = (1.0, 1.0, 1.0),
                   *, rng: np.random.Generator, internal_faces: bool = False,
                   flip_fraction: float = 0.5, origin: tuple[float, float, float] = (0, 0, 0)
                   ) -> np.ndarray:
    """(m, 3, 3) triangles: the outer faces of every solid cell of ``cells`` (and with
    ``internal_faces`` the faces shared by two solid cells, once per cell), a share
    ``flip_fraction`` of them wound inward (0: a consistently outward surface)."""
    occ = np.pad(np.asarray(cells, dtype=bool), 1)
    size, base = np.asarray(cell_mm, float), np.asarray(origin, float) - np.asarray(cell_mm)
    squares = []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        for side in (0, 1):
            neighbour = np.roll(occ, -1 if side else 1, axis=a)
            write = occ if internal_faces else occ & ~neighbour
            for idx in np.argwhere(write):
                p = idx.astype(float)
                p[a] += side
                eb, ec = np.zeros(3), np.zeros(3)
                eb[b], ec[c] = 1, 1
                loop = [p, p + eb, p + eb + ec, p + ec]  # counter-clockwise about +a
                squares.append(loop if side else loop[::-1])  # outward winding
    quads = base + np.asarray(squares) * size  # (q, 4, 3)
    tris = []
    for quad in quads:
        if rng.random() < 0.5:
            pair = [quad[[0, 1, 2]], quad[[0, 2, 3]]]
        else:
            pair = [quad[[0, 1, 3]], quad[[1, 2, 3]]]
        for t in pair:
            tris.append(t[::-1] if rng.random() < flip_fraction else t)
    out = np.asarray(tris)
    return out[rng.permutation(len(out))]


def bare_ascii(triangles: np.ndarray, *, blocks: int = 1, crlf: bool = False,
               upper: bool = False) -> bytes:
    """ASCII STL without ``facet normal`` / ``endfacet`` lines, in ``blocks`` solids."""
    lines = []
    for chunk in np.array_split(triangles, blocks):
        lines.append("solid toOptix")
        for t in chunk:
            lines.append("  outer loop")
            lines += [f"    vertex {x:.6f} {y:.6f} {z:.6f}" for x, y, z in t]
            lines.append("  endloop")
        lines.append("endsolid toOptix")
    text = "\r\n".join(lines) if crlf else "\n".join(lines)
    if upper:
        text = text.replace("outer loop", "OUTER LOOP").replace("vertex", "Vertex")
    return (text + "\n").encode()
