"""The README's picture and its caption, both from one fresh run of the knuckle.

Runs ``to2cad reconstruct`` on ``tests/data/sktopt_steering_knuckle.stl`` (the README's
quick-start input, default strategy; about a minute with a warm kernel cache) into a
temporary folder, renders the reconstruction node of its ``preview.glb`` to
``docs/images/knuckle.png`` (headless matplotlib, a Lambert term per triangle) and
writes the caption — strategy, face count by kind, p95 deviation — from its
``report.json`` into the README's image line. ``--from DIR`` uses an earlier run's
output folder instead of running; ``--dry-run`` prints the caption and writes nothing.

Usage::

    python docs/readme_image.py [--stl STL] [--strategy auto] [--from DIR] [--dry-run]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DEFAULT_STL = REPO / "tests" / "data" / "sktopt_steering_knuckle.stl"
SUBJECT = "A steering-knuckle TO result (scikit-topt)"
#: report.json's face types as a caption names them
FACE_KINDS = {"bspline": "B-spline", "plane": "planar", "cylinder": "cylindrical",
              "cone": "conical", "sphere": "spherical", "torus": "toroidal"}


def caption(report: Mapping[str, Any], subject: str = SUBJECT) -> str:
    """``"<subject> reconstructed by the polygonal strategy: 46 B-spline faces, p95
    deviation 0.20 % of the diagonal"`` from a report.json."""
    kinds = {k: int(n) for k, n in (report.get("faces_by_type") or {}).items() if n}
    total = int(report["n_faces"])
    if len(kinds) == 1:
        faces = f"{total} {FACE_KINDS.get(next(iter(kinds)), next(iter(kinds)))} faces"
    else:
        parts = ", ".join(f"{n} {FACE_KINDS.get(k, k)}"
                          for k, n in sorted(kinds.items(), key=lambda kv: -kv[1]))
        faces = f"{total} faces ({parts})" if parts else f"{total} faces"
    p95 = float(report["distance"]["p95_pct_diag"])
    return (f"{subject} reconstructed by the {report['strategy']} strategy: {faces}, "
            f"p95 deviation {p95:.2f} % of the diagonal")


def with_caption(readme: str, image: str, text: str) -> str:
    """``readme`` with the alt text of its ``![…](image)`` line replaced by ``text``."""
    line = re.compile(rf"^!\[[^\]]*\]\({re.escape(image)}\)$", re.MULTILINE)
    if len(line.findall(readme)) != 1:
        raise ValueError(f"the README has no single image line for {image}")
    return line.sub(lambda _: f"![{text}]({image})", readme)


def render(glb_path: Path, png_path: Path, node: str = "reconstruction") -> None:
    """The ``node`` meshes of a preview GLB, shaded, to a 720 px PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import trimesh
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    scene: Any = trimesh.load(str(glb_path), force="scene")  # a Scene, by force
    meshes = scene.dump(concatenate=False)
    parts = [m for m in meshes if node in (m.metadata.get("name") or "")] or meshes[:1]
    part: Any = trimesh.util.concatenate(parts)
    light = np.array([0.4, -0.6, 0.7])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(part.face_normals @ light, 0.0, 1.0)
    fig = plt.figure(figsize=(6, 6), dpi=120)
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(part.vertices[part.faces],
                                         facecolors=np.outer(shade, [0.30, 0.55, 0.85]),
                                         edgecolors=(0, 0, 0, 0.08), linewidths=0.2))
    lo, hi = part.bounds
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-58)
    ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(png_path, facecolor="white", bbox_inches="tight", pad_inches=0.05)
    plt.close(fig)


def _fresh_run(stl: Path, strategy: str, out: Path) -> None:
    command = [sys.executable, "-m", "cli.main", "reconstruct", str(stl), "--out", str(out),
               "--strategy", strategy, "--json", "-q"]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, check=False)
    sys.stderr.write(done.stderr)
    if done.returncode != 0:
        raise SystemExit(f"readme_image: the run failed (exit {done.returncode})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--stl", type=Path, default=DEFAULT_STL, help="the model to run")
    ap.add_argument("--strategy", default="auto", help="to2cad reconstruct --strategy")
    ap.add_argument("--from", dest="source", type=Path, default=None, metavar="DIR",
                    help="an earlier run's --out folder instead of a fresh run")
    ap.add_argument("--subject", default=SUBJECT, help="how the caption names the model")
    ap.add_argument("--image", type=Path, default=REPO / "docs" / "images" / "knuckle.png")
    ap.add_argument("--readme", type=Path, default=REPO / "README.md")
    ap.add_argument("--dry-run", action="store_true",
                    help="print the caption; write neither the image nor the README")
    args = ap.parse_args(argv)
    if args.source is None and not args.stl.is_file():
        ap.error(f"{args.stl} does not exist")
    if args.source is not None and not (args.source / "report.json").is_file():
        ap.error(f"{args.source} has no report.json")
    image_ref = args.image.resolve().relative_to(args.readme.resolve().parent).as_posix()
    with_caption(args.readme.read_text(), image_ref, "")  # the line is there, before the run
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.source or Path(tmp) / "run"
        if args.source is None:
            _fresh_run(args.stl, args.strategy, run_dir)
        text = caption(json.loads((run_dir / "report.json").read_text()), args.subject)
        # read after the run (a minute): edits made meanwhile are kept
        updated = with_caption(args.readme.read_text(), image_ref, text)
        print(text)
        if args.dry_run:
            return 0
        render(run_dir / "preview.glb", args.image)
    args.readme.write_text(updated)
    print(f"wrote {args.image} and the caption in {args.readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
