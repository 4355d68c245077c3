"""Seconds of the MAT input remesh (``remesh_for_mat``) per sub-step, and what it made.

Cases: the 60 x 40 x 10 mm box with a d = 10 mm through hole triangulated like a CAD
export (tests/unit/pipeline/medial/box_hole_shapes.py; coarse ~1,280 and fine ~20,000
triangles; issue #19's goal: <= 2 s each) and every corpus case after ingest and
prepare (the mesh the medial stage gets; goal: <= 10 s on the pillow block, ~172k
triangles). All cases run in one process after a warm-up remesh (imports, numba
cache, pymeshlab plugins not timed); each row records ``os.getloadavg()`` when it
starts, the wall and CPU seconds of ``remesh_for_mat`` and its report's ``seconds``.

Usage::

    python bench/bench_mat_remesh.py [CORPUS] [--cases NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))
from sections import require_inputs  # noqa: E402

DEFAULT_CORPUS = REPO.parent / "shared" / "corpus"
GOALS_S = {"box_coarse": 2.0, "box_fine": 2.0, "pymoto_pillow_block": 10.0}


def _meshes(corpus: Path, names: list[str] | None):  # noqa: ANN202 - (name, Mesh) pairs
    from pipeline.ingest.stage import ingest
    from pipeline.params import ReconstructParams
    from pipeline.prepare import prepare
    from tests.unit.pipeline.medial.box_hole_shapes import (
        COARSE_AROUND,
        FINE_AROUND,
        box_with_hole_mesh,
    )

    params = ReconstructParams()
    stls = [p for p in sorted(corpus.glob("*.stl"))
            if not p.stem.endswith(("_design_space", "_non_design"))]
    for name in ["box_coarse", "box_fine", *(p.stem for p in stls)]:
        if names is not None and name not in names:
            continue
        if name.startswith("box_"):
            yield name, box_with_hole_mesh(COARSE_AROUND if name == "box_coarse" else FINE_AROUND)
            continue
        stl = corpus / f"{name}.stl"
        try:
            yield name, prepare(ingest(stl.read_bytes(), stl.name, params).mesh,
                                params.target_faces).reference
        except Exception as exc:  # noqa: BLE001 - a corpus case that cannot be read
            print(f"{name}: skipped ({type(exc).__name__}: {exc})", file=sys.stderr)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus", nargs="?", type=Path, default=DEFAULT_CORPUS)
    parser.add_argument("--cases", nargs="*", default=None)
    args = parser.parse_args()
    require_inputs(parser, [args.corpus])
    from pipeline.medial.remesh import remesh_for_mat
    from tests.unit.pipeline.medial.box_hole_shapes import box_with_hole_mesh

    remesh_for_mat(box_with_hole_mesh())  # warm-up
    print("| case | faces in | load | wall s | cpu s | collapse | remesh | smooth | normals "
          "| report | stages | n_vertices | dev mean/max mm | volume % | goal |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows, missed = [], []
    for name, mesh in _meshes(args.corpus, args.cases):
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        rep = remesh_for_mat(mesh).report
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        sec, dev = rep["seconds"], rep["surface_deviation_mm"]
        goal = GOALS_S.get(name)
        if goal is not None and wall > goal:
            missed.append(name)
        print(f"| {name} | {mesh.n_faces} | {load:.1f} | {wall:.2f} | {cpu:.2f} | "
              + " | ".join(f"{sec[k]:.2f}" if k in sec else "–"
                           for k in ("collapse", "remesh", "smooth", "normals", "report"))
              + f" | {len(rep['stages'])} | {rep['n_vertices']} | {dev['mean_mm']:.4f}/"
              f"{dev['max_mm']:.3f} | {rep['volume_change_pct']:.3f} | "
              f"{'–' if goal is None else ('ok' if wall <= goal else 'MISSED')} |", flush=True)
        rows.append({"case": name, "load": load, "wall_s": wall, "cpu_s": cpu, **rep})
    print(json.dumps(rows), file=sys.stderr)
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
