"""Render a reconstruction's preview GLB to a PNG (the README picture).

Usage: python docs/render_image.py OUT_DIR/preview.glb docs/images/knuckle.png
Headless (matplotlib Agg); shading is a simple Lambert term per triangle.
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402


def render(glb_path: str, png_path: str, node: str = "reconstruction") -> None:
    scene = trimesh.load(glb_path, force="scene")
    mesh = scene.dump(concatenate=False)
    parts = [m for m in mesh if node in (m.metadata.get("name") or "")] or mesh[:1]
    part = trimesh.util.concatenate(parts)
    tris = part.vertices[part.faces]
    light = np.array([0.4, -0.6, 0.7])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(part.face_normals @ light, 0.0, 1.0)
    colors = np.outer(shade, [0.30, 0.55, 0.85])
    fig = plt.figure(figsize=(6, 6), dpi=120)
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(tris, facecolors=colors, edgecolors=(0, 0, 0, 0.08),
                                         linewidths=0.2))
    lo, hi = part.bounds
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-58)
    ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(png_path, facecolor="white", bbox_inches="tight", pad_inches=0.05)


if __name__ == "__main__":
    render(sys.argv[1], sys.argv[2])
