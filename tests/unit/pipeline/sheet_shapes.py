"""A plate-like synthetic part: 100 x 60 mm, thickness 4 mm varying gently (3.2 .. 4.8)."""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh

PLATE_LX, PLATE_LY = 100.0, 60.0


def plate_thickness(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 4.0 + 0.8 * np.sin(np.pi * x / PLATE_LX) * np.cos(np.pi * y / PLATE_LY)


def plate_midsurface(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A gentle camber of the mid-surface (mm)."""
    return 1.5 * np.sin(np.pi * x / PLATE_LX) * np.sin(np.pi * y / PLATE_LY)


def varying_plate_mesh(step_mm: float = 2.0) -> Mesh:
    """Closed, outward triangle mesh: top/bottom height fields and vertical side strips."""
    nx, ny = int(round(PLATE_LX / step_mm)), int(round(PLATE_LY / step_mm))
    xs, ys = np.linspace(0, PLATE_LX, nx + 1), np.linspace(0, PLATE_LY, ny + 1)
    x, y = np.meshgrid(xs, ys, indexing="ij")
    mid, half = plate_midsurface(x, y), 0.5 * plate_thickness(x, y)
    top = np.stack([x, y, mid + half], axis=-1).reshape(-1, 3)
    bot = np.stack([x, y, mid - half], axis=-1).reshape(-1, 3)
    n = len(top)
    vid = np.arange(n).reshape(nx + 1, ny + 1)
    a, b = vid[:-1, :-1].ravel(), vid[1:, :-1].ravel()
    c, d = vid[1:, 1:].ravel(), vid[:-1, 1:].ravel()
    top_f = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    bot_f = top_f[:, ::-1] + n
    ring = np.r_[vid[:, 0], vid[-1, 1:], vid[-2::-1, -1], vid[0, -2:0:-1]]
    r0, r1 = ring, np.roll(ring, -1)
    side = np.r_[np.c_[r0, r0 + n, r1], np.c_[r1, r0 + n, r1 + n]]
    mesh = Mesh(np.r_[top, bot], np.r_[top_f, bot_f, side])
    if mesh.volume_mm3 < 0:
        mesh = Mesh(mesh.vertices, mesh.faces[:, ::-1])
    return mesh
