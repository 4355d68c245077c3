"""report.html: a self-contained, readable page of report.json with pictures.

Pictures are PNGs drawn headless with matplotlib (Agg) and embedded as base64
data URIs, so the page needs no network and no other file: the input next to
the reconstruction coloured by its distance to the input, the medial skeleton
coloured by thickness 2r (when the medial stage ran), and the FE strain-energy
density of the reconstruction (when a load case was given).
"""

from __future__ import annotations

import base64
import html
import io
import json
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh

__all__ = ["render_report_html"]

_MAX_DRAWN_FACES = 12_000
_MAX_POINTS = 20_000


def render_report_html(
    report: dict[str, Any],
    *,
    input_mesh: Mesh,
    reconstruction: Mesh,
    energy_skin: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    skeleton: tuple[np.ndarray, np.ndarray] | None = None,
) -> bytes:
    """UTF-8 HTML bytes.

    energy_skin : (nodes (n, 3), triangles (f, 3), density per triangle (f,) MPa), optional.
    skeleton : (points (k, 3) mm, radii (k,) mm), optional.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    figures = [("Input (grey) and reconstruction coloured by its distance to the input",
                _deviation_png(input_mesh, reconstruction))]
    if skeleton is not None and len(skeleton[0]):
        figures.append(("Medial skeleton coloured by local thickness 2r",
                        _skeleton_png(*skeleton)))
    if energy_skin is not None:
        figures.append(("FE strain-energy density on the reconstruction (all load sets)",
                        _energy_png(*energy_skin)))
    body = [_summary_table(report), *(_figure(t, png) for t, png in figures),
            "<h2>report.json</h2><pre>" + html.escape(json.dumps(report, indent=1)) + "</pre>"]
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>to2cad report</title>"
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
            "td,th{padding:2px 8px;text-align:left}img{max-width:100%}"
            "pre{font-size:11px;background:#f4f4f4;padding:8px;overflow:auto}</style>"
            "</head><body><h1>to2cad reconstruction report</h1>" + "".join(body)
            + "</body></html>")
    return page.encode("utf-8")


def _summary_table(r: dict[str, Any]) -> str:
    fea = r.get("fea", {})
    st = r.get("stiffness") or {}
    rows = [
        ("strategy", r.get("strategy")), ("valid solid", r.get("valid_solid")),
        ("faces", r.get("n_faces")), ("faces by type", r.get("faces_by_type")),
        ("volume (mm³)", _fmt(r.get("volume_mm3"))),
        ("input volume (mm³)", _fmt(r.get("input_volume_mm3"))),
        ("volume deviation (%)", _fmt(r.get("volume_deviation_pct"))),
        ("distance p95 (mm)", _fmt(r.get("distance", {}).get("p95_mm"))),
        ("FEA mesh", f"{fea.get('n_tets')} tets, order {fea.get('order')}, "
                     f"min SICN {_fmt(fea.get('min_sicn'))}, source {fea.get('source', 'step')}"),
        ("element size (mm)", _fmt(fea.get("element_size_mm"))),
        ("thin wall p05 (mm)", _fmt((r.get("thickness") or {}).get("p05_mm"))),
    ]
    if st.get("proposal"):
        rows += [("strain energy proposal (J)", _fmt(st["proposal"]["strain_energy_J"])),
                 ("strain energy reconstruction (J)",
                  _fmt(st["reconstruction"]["strain_energy_J"])),
                 ("energy ratio (recon / proposal)", _fmt(st.get("energy_ratio"))),
                 ("energy × volume ratio", _fmt(st.get("energy_volume_ratio")))]
    elif st:
        rows.append(("stiffness check", st.get("status")))
    cells = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>"
                    for k, v in rows)
    warnings = "".join(f"<li>{html.escape(str(w))}</li>" for w in r.get("warnings", []))
    return (f"<table>{cells}</table>"
            + (f"<h2>Warnings</h2><ul>{warnings}</ul>" if warnings else ""))


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _figure(title: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f"<h2>{html.escape(title)}</h2><img alt='{html.escape(title)}' " \
           f"src='data:image/png;base64,{data}'>"


def _axes3d(fig: Any, pos: int, n: int, pts: np.ndarray) -> Any:
    ax = fig.add_subplot(1, n, pos, projection="3d")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, half = (lo + hi) / 2, (hi - lo).max() / 2
    for setter, k in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
        setter(c[k] - half, c[k] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=25, azim=-60)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    return ax


def _draw_faces(ax: Any, nodes: np.ndarray, tris: np.ndarray, values: np.ndarray | None,
                cmap: str, rng: np.random.Generator, log: bool = False) -> Any:
    from matplotlib import cm, colors
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if len(tris) > _MAX_DRAWN_FACES:
        keep = rng.choice(len(tris), _MAX_DRAWN_FACES, replace=False)
        tris = tris[keep]
        values = None if values is None else values[keep]
    poly = Poly3DCollection(nodes[tris], linewidths=0)
    if values is None:
        poly.set_facecolor((0.75, 0.75, 0.75, 0.35))
        ax.add_collection3d(poly)
        return None
    pos = values[values > 0]
    norm = (colors.LogNorm(vmin=max(pos.min(), pos.max() * 1e-4), vmax=pos.max())
            if log and pos.size else colors.Normalize(vmin=0, vmax=max(values.max(), 1e-12)))
    mapper = cm.ScalarMappable(norm=norm, cmap=cmap)
    poly.set_facecolor(mapper.to_rgba(np.maximum(values, norm.vmin or 0.0)))
    ax.add_collection3d(poly)
    return mapper


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _deviation_png(input_mesh: Mesh, recon: Mesh) -> bytes:
    import matplotlib.pyplot as plt
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    # distance of each reconstruction face centre to the nearest input sample
    # (vertices + face centres): a picture, the exact numbers are in report.json
    samples = np.vstack([input_mesh.vertices, input_mesh.triangles.mean(axis=1)])
    dev, _ = cKDTree(samples).query(recon.triangles.mean(axis=1))
    fig = plt.figure(figsize=(12, 5))
    ax = _axes3d(fig, 1, 2, input_mesh.vertices)
    _draw_faces(ax, input_mesh.vertices, input_mesh.faces, None, "viridis", rng)
    ax.set_title("input")
    ax = _axes3d(fig, 2, 2, input_mesh.vertices)
    mapper = _draw_faces(ax, recon.vertices, recon.faces, dev, "magma", rng)
    ax.set_title("reconstruction: distance to input (mm)")
    fig.colorbar(mapper, ax=ax, shrink=0.6, label="mm")
    return _png(fig)


def _skeleton_png(points: np.ndarray, radii: np.ndarray) -> bytes:
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    if len(points) > _MAX_POINTS:
        keep = rng.choice(len(points), _MAX_POINTS, replace=False)
        points, radii = points[keep], radii[keep]
    fig = plt.figure(figsize=(7, 6))
    ax = _axes3d(fig, 1, 1, points)
    sc = ax.scatter(*points.T, c=2 * radii, s=2, cmap="turbo")
    fig.colorbar(sc, ax=ax, shrink=0.6, label="thickness 2r (mm)")
    return _png(fig)


def _energy_png(nodes: np.ndarray, tris: np.ndarray, density: np.ndarray) -> bytes:
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    fig = plt.figure(figsize=(7, 6))
    ax = _axes3d(fig, 1, 1, nodes)
    mapper = _draw_faces(ax, nodes, tris, density, "inferno", rng, log=True)
    if mapper is not None:
        fig.colorbar(mapper, ax=ax, shrink=0.6, label="strain-energy density (N·mm/mm³)")
    return _png(fig)
