"""report.html: a self-contained, readable page of report.json with pictures.

Pictures are PNGs drawn headless with matplotlib (Agg) and embedded as base64
data URIs, so the page needs no network and no other file: the input next to
the reconstruction coloured by its distance to the input, the medial skeleton
coloured by thickness 2r (when the medial stage ran), and the FE strain-energy
density of the reconstruction (when a load case was given).

The figures are ``matplotlib.figure.Figure`` objects saved by the Agg canvas, never
pyplot's global figure registry: its import alone took 2.0 s of the box's first job.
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
    figures = _input_figures(input_mesh, reconstruction, skeleton)
    if energy_skin is not None:
        figures.append(("FE strain-energy density on the reconstruction (all load sets)",
                        _energy_png(*energy_skin)))
    body = [_verdict(report), _warnings(report), _summary_table(report),
            _faces_table(report), _stiffness_section(report), _timings(report),
            _thickness_histogram(report), *(_figure(t, png) for t, png in figures),
            "<details><summary>report.json</summary><pre>"
            + html.escape(json.dumps(report, indent=1)) + "</pre></details>"]
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<title>to2cad report</title><style>" + _CSS + "</style></head><body>"
            "<h1>to2cad reconstruction report</h1>" + "".join(b for b in body if b)
            + "</body></html>")
    return page.encode("utf-8")


def _input_figures(input_mesh: Mesh, reconstruction: Mesh,
                   skeleton: tuple[np.ndarray, np.ndarray] | None) -> list[tuple[str, bytes]]:
    """(title, PNG) of the deviation picture and, with a skeleton, the skeleton's."""
    figures = [("Input (grey) and the reconstruction coloured by its distance to the input",
                _deviation_png(input_mesh, reconstruction))]
    if skeleton is not None and len(skeleton[0]):
        figures.append(("Medial skeleton coloured by local thickness 2r",
                        _skeleton_png(*skeleton)))
    return figures


_CSS = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:auto;padding:0 12px;"
        "color:#1d232a}td,th{padding:3px 10px;text-align:left;vertical-align:top}"
        "th{font-weight:600}td.num{text-align:right;font-variant-numeric:tabular-nums}"
        "table{border-collapse:collapse}tr:nth-child(even){background:#f5f6f8}"
        "img{max-width:100%}.verdict{font-size:1.1em;padding:8px 12px;border-radius:6px;"
        "background:#eef6ee}.verdict.bad{background:#fbeaea}.warnings{background:#fff6e0;"
        "border-left:4px solid #e0a000;padding:6px 12px 6px 28px}"
        ".bar{display:inline-block;height:12px;background:#4a7fc1;vertical-align:middle}"
        ".muted{color:#667}pre{font-size:11px;background:#f4f4f4;padding:8px;overflow:auto}")


def fmt_number(value: Any, unit: str = "") -> str:
    """One number format for the whole page: thousands separated above 1000, four
    significant digits below, no exponent between 1e-4 and 1e9; yes/no for booleans."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if not isinstance(value, (int, float, np.integer, np.floating)):
        return html.escape(str(value))
    v = float(value)
    if not np.isfinite(v):
        text = str(v)
    elif isinstance(value, (int, np.integer)) or (abs(v) >= 1000 and abs(v) < 1e9):
        text = f"{v:,.0f}"
    elif v == 0 or 1e-4 <= abs(v) < 1e9:
        digits = max(0, 3 - int(np.floor(np.log10(abs(v))))) if v else 0
        text = f"{v:.{digits}f}"
    else:
        text = f"{v:.3e}"
    return f"{text} {unit}".strip() if unit else text


def _pct(value: Any) -> str:
    return "—" if value is None else f"{float(value):+.2f} %"


def _verdict(r: dict[str, Any]) -> str:
    valid = bool(r.get("valid_solid"))
    dist = r.get("distance") or {}
    text = (f"{html.escape(str(r.get('strategy', '—')))}: "
            f"{'a valid closed solid' if valid else 'NOT a valid solid'}, "
            f"{fmt_number(r.get('n_faces'))} faces, volume {_pct(r.get('volume_deviation_pct'))}"
            f", p95 distance {fmt_number(dist.get('p95_mm'), 'mm')}")
    return f"<p class='verdict{'' if valid else ' bad'}'>{text}</p>"


def _warnings(r: dict[str, Any]) -> str:
    items = "".join(f"<li>{html.escape(str(w))}</li>" for w in r.get("warnings", []))
    return f"<h2>Warnings</h2><ul class='warnings'>{items}</ul>" if items else ""


def _summary_table(r: dict[str, Any]) -> str:
    fea = r.get("fea") or {}
    dist = r.get("distance") or {}
    thick = r.get("thickness") or {}
    n_solids = r.get("n_solids")
    rows = [
        ("Strategy", html.escape(str(r.get("strategy", "—")))),
        ("Valid solid", fmt_number(r.get("valid_solid"))
         + (f" ({fmt_number(n_solids)} solid{'s' if n_solids != 1 else ''})"
            if n_solids is not None else "")),
        ("Faces", fmt_number(r.get("n_faces"))),
        ("Edit check", _edit_check(r.get("edit_check"))),
        ("Islands dropped", _islands(r.get("islands_dropped"))),
        ("Volume", fmt_number(r.get("volume_mm3"), "mm³")),
        ("Input volume", fmt_number(r.get("input_volume_mm3"), "mm³")),
        ("Volume deviation", _pct(r.get("volume_deviation_pct"))),
        ("Distance p95 / max", f"{fmt_number(dist.get('p95_mm'), 'mm')} / "
                               f"{fmt_number(dist.get('max_mm'), 'mm')} "
                               f"<span class='muted'>(p95 {fmt_number(dist.get('p95_pct_diag'))}"
                               " % of the diagonal)</span>"),
        ("FEA mesh", f"{fmt_number(fea.get('n_tets'))} tetrahedra, order "
                     f"{fmt_number(fea.get('order'))}, element size "
                     f"{fmt_number(fea.get('element_size_mm'), 'mm')}, from "
                     f"{html.escape(str(fea.get('source', 'the STEP')))}"),
        ("Worst element (min SICN)",
         f"{fmt_number(fea.get('min_sicn'))} <span class='muted'>(signed inverse condition "
         "number: 1 regular, near 0 flat, below 0 inverted; under about 0.1 the worst "
         "elements make FE results unreliable)</span>"),
        ("Thickness 2r", f"{fmt_number(thick.get('min_mm'))}–{fmt_number(thick.get('max_mm'))}"
                         f" mm, median {fmt_number(thick.get('median_mm'), 'mm')}"
         if thick else "—"),
    ]
    cells = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return f"<h2>Result</h2><table class='summary'>{cells}</table>"


def _islands(islands: dict[str, Any] | None) -> str:
    """'2 (12.50 mm³, 0.06 % of the volume)' or '0'."""
    if not islands or not islands.get("count"):
        return "0"
    return (f"{fmt_number(islands['count'])} ({islands['volume_mm3']:.2f} mm³, "
            f"{islands['volume_pct']:.2f} % of the volume)")


def _edit_check(edits: dict[str, Any] | None) -> str:
    """'passed (split 0.0011 % off the whole, hole 99 mm³)' or why it did not."""
    if not edits:
        return "—"
    if not edits.get("passed"):
        return "FAILED: " + html.escape("; ".join(map(str, edits.get("failures", []))))
    split, drill = edits["split"], edits["drill"]
    return (f"passed <span class='muted'>(split at {html.escape(str(split['axis']))} = "
            f"{split['at_mm']:.4g} mm: halves add up within {abs(split['sum_error_pct']):.4f} %; "
            f"a {2 * drill['radius_mm']:.3g} mm hole along {html.escape(str(drill['axis']))} "
            f"removes {drill['removed_mm3']:.4g} mm³)</span>")


def _faces_table(r: dict[str, Any]) -> str:
    by_type = r.get("faces_by_type") or {}
    if not by_type:
        return ""
    rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td class='num'>{fmt_number(v)}</td></tr>"
                   for k, v in sorted(by_type.items(), key=lambda kv: -kv[1]))
    return ("<h2>Faces by type</h2><table class='faces'><tr><th>type</th><th>faces</th></tr>"
            f"{rows}</table>")


def _stiffness_section(r: dict[str, Any]) -> str:
    st = r.get("stiffness") or {}
    if not st:
        return ""
    if not st.get("proposal"):
        reason = f": {html.escape(str(st['reason']))}" if st.get("reason") else ""
        return (f"<h2>Stiffness</h2><p>Not compared ({html.escape(str(st.get('status')))}"
                f"{reason}).</p>")
    rows = [("Strain energy, proposal", fmt_number(st["proposal"].get("strain_energy_J"), "J")),
            ("Strain energy, reconstruction",
             fmt_number(st["reconstruction"].get("strain_energy_J"), "J")),
            ("Energy ratio (reconstruction / proposal)", _with_error(st, "energy_ratio")),
            ("Energy × volume ratio", _with_error(st, "energy_volume_ratio"))]
    if st.get("discretisation_error_pct") is not None:
        rows.append(("Discretisation error", f"{fmt_number(st['discretisation_error_pct'])} % "
                     "<span class='muted'>(the larger of the two analyses' estimates of their "
                     "strain energy's error, by stress recovery on each mesh)</span>"))
    if st.get("verdict"):
        rows.append(("Difference vs the error", html.escape(str(st["verdict"]))))
    cells = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return f"<h2>Stiffness</h2><table class='stiffness'>{cells}</table>"


def _with_error(st: dict[str, Any], key: str) -> str:
    text = fmt_number(st.get(key))
    for bar in (f"{key}_uncertainty", f"{key}_error"):
        if st.get(bar) is not None:
            return f"{text} ± {fmt_number(st[bar])}"
    return text


def _timings(r: dict[str, Any]) -> str:
    stages = [(name, float((s or {}).get("seconds") or 0.0))
              for name, s in (r.get("stages") or {}).items()]
    if not stages:
        return ""
    longest = max(s for _, s in stages) or 1.0
    rows = "".join(
        f"<tr><th>{html.escape(name)}</th><td class='num'>{fmt_number(sec, 's')}</td>"
        f"<td><span class='bar' style='width:{max(1.0, 300 * sec / longest):.0f}px'></span>"
        "</td></tr>" for name, sec in stages)
    return f"<h2>Stage timings</h2><table class='timings'>{rows}</table>"


def _thickness_histogram(r: dict[str, Any]) -> str:
    hist = (r.get("thickness") or {}).get("histogram") or {}
    edges, counts = hist.get("edges_mm") or [], hist.get("counts") or []
    if len(edges) != len(counts) + 1 or not counts:
        return ""
    top = max(counts) or 1
    rows = "".join(
        f"<tr><td class='num'>{fmt_number(lo)}–{fmt_number(hi)} mm</td>"
        f"<td class='num'>{fmt_number(c)}</td><td><span class='bar' "
        f"style='width:{max(1.0, 300 * c / top) if c else 0:.0f}px'></span></td></tr>"
        for lo, hi, c in zip(edges[:-1], edges[1:], counts, strict=True))
    return ("<h2>Local thickness 2r</h2><table class='histogram'><tr><th>2r</th>"
            f"<th>samples</th><th></th></tr>{rows}</table>")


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
    """Opaque faces, Lambert-shaded by a light over the viewer's left shoulder, coloured
    by ``values`` (grey without); the scalar mapper for a colour bar, or None."""
    from matplotlib import cm, colors
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if len(tris) > _MAX_DRAWN_FACES:
        keep = rng.choice(len(tris), _MAX_DRAWN_FACES, replace=False)
        tris = tris[keep]
        values = None if values is None else values[keep]
    corners = nodes[tris]
    mapper = None
    if values is None:
        rgba = np.tile([0.72, 0.74, 0.78, 1.0], (len(tris), 1))
    else:
        pos = values[values > 0]
        norm = (colors.LogNorm(vmin=max(pos.min(), pos.max() * 1e-4), vmax=pos.max())
                if log and pos.size else colors.Normalize(vmin=0, vmax=max(values.max(), 1e-12)))
        mapper = cm.ScalarMappable(norm=norm, cmap=cmap)
        rgba = mapper.to_rgba(np.maximum(values, norm.vmin or 0.0))
    rgba = np.array(rgba, dtype=float)
    rgba[:, :3] *= _lambert(corners)[:, None]
    poly = Poly3DCollection(corners, linewidths=0, facecolors=rgba)
    ax.add_collection3d(poly)
    return mapper


#: towards the light, in model coordinates (the view looks from (1, -1.2, 0.9)·(-1))
_LIGHT = np.array([0.35, -0.8, 0.9]) / np.linalg.norm([0.35, -0.8, 0.9])
#: light on faces turned away (ambient) and the share of the direct light
_AMBIENT, _DIFFUSE = 0.35, 0.65


def _lambert(corners: np.ndarray) -> np.ndarray:
    """(f,) brightness of each triangle (f, 3, 3): ambient + diffuse |n · l| (two-sided:
    the winding of a picture's faces is not trusted)."""
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(normals, axis=1)
    unit = normals / np.where(length > 0, length, 1.0)[:, None]
    return np.asarray(_AMBIENT + _DIFFUSE * np.abs(unit @ _LIGHT))


def _new_figure(width_in: float, height_in: float) -> Any:
    """A figure outside pyplot's registry (saved by the Agg canvas; thread-safe)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in))


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    return buf.getvalue()


def _deviation_png(input_mesh: Mesh, recon: Mesh) -> bytes:
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    # distance of each reconstruction face centre to the nearest input sample
    # (vertices + face centres): a picture, the exact numbers are in report.json
    samples = np.vstack([input_mesh.vertices, input_mesh.triangles.mean(axis=1)])
    dev, _ = cKDTree(samples).query(recon.triangles.mean(axis=1))
    fig = _new_figure(12, 5)
    ax = _axes3d(fig, 1, 2, input_mesh.vertices)
    _draw_faces(ax, input_mesh.vertices, input_mesh.faces, None, "viridis", rng)
    ax.set_title("input")
    ax = _axes3d(fig, 2, 2, input_mesh.vertices)
    mapper = _draw_faces(ax, recon.vertices, recon.faces, dev, "YlOrRd", rng)
    ax.set_title("reconstruction: distance to input (mm)")
    fig.colorbar(mapper, ax=ax, shrink=0.6, label="mm")
    return _png(fig)


def _skeleton_png(points: np.ndarray, radii: np.ndarray) -> bytes:
    rng = np.random.default_rng(0)
    if len(points) > _MAX_POINTS:
        keep = rng.choice(len(points), _MAX_POINTS, replace=False)
        points, radii = points[keep], radii[keep]
    fig = _new_figure(7, 6)
    ax = _axes3d(fig, 1, 1, points)
    sc = ax.scatter(*points.T, c=2 * radii, s=2, cmap="turbo")
    fig.colorbar(sc, ax=ax, shrink=0.6, label="thickness 2r (mm)")
    return _png(fig)


def _energy_png(nodes: np.ndarray, tris: np.ndarray, density: np.ndarray) -> bytes:
    rng = np.random.default_rng(0)
    fig = _new_figure(7, 6)
    ax = _axes3d(fig, 1, 1, nodes)
    mapper = _draw_faces(ax, nodes, tris, density, "inferno", rng, log=True)
    if mapper is not None:
        fig.colorbar(mapper, ax=ax, shrink=0.6, label="strain-energy density (N·mm/mm³)")
    return _png(fig)
