"""Tolerances and limits of the polygonal strategy (mm where they have a unit).

Kept here, not in :mod:`pipeline.tolerances`, so that this strategy can be tuned
without touching a module other engineers edit.
"""

from __future__ import annotations

#: Quad edge length = this × the thin-member medial radius (DESIGN §5: quads larger
#: than about half the thinnest member, i.e. about r, make patches overlap).
QUAD_SIZE_PER_RADIUS: float = 1.0
#: The "thin-member" radius is this percentile of the medial radii (a robust minimum:
#: the lowest percentiles are balls at sheet rims and staircase corners — on the motor
#: mount p5 fell from 2.4 to 1.1 mm with a medial-stage change while p20 stayed ~2.1 mm).
#: Overlaps that a too-coarse quad would cause are caught by the gmsh gate and refined.
THIN_RADIUS_PERCENTILE: float = 20.0
#: Quad size bounds as fractions of the bbox diagonal (noise radii / huge blobs).
QUAD_SIZE_MIN_FRACTION: float = 0.006
QUAD_SIZE_MAX_FRACTION: float = 0.04
#: Without a medial axis the quad size is this fraction of the bbox diagonal.
QUAD_SIZE_DEFAULT_FRACTION: float = 0.02
#: Quad budget over the whole part (QuadriFlow time, patch count); the size grows to fit.
MAX_QUADS: int = 16_000
#: A shell gets at least this many quads (small islands, cavities).
MIN_QUADS_PER_SHELL: int = 64
#: A cavity shell whose bounding-box diagonal is below this × the quad size fits in one
#: quad and is left out of the solid (reported). Seen on the pillow block at thickness
#: scale 1.25: the union-of-balls rebuild left a 4-triangle void, 0.75 mm across and
#: 1e-4 mm³, at 1.9 mm quads; QuadriFlow returned no quads for it, every attempt failed.
CAVITY_MIN_DIAGONAL_PER_QUAD: float = 1.0
#: QuadriFlow seeds tried per shell before the quad mesh is declared unusable; try k
#: asks for ``QUADRIFLOW_DENSER ** k`` times the quads. A failed try is mostly a thin
#: handle pinched into two 3-edge holes, and which seed pinches is luck (pillow block at
#: 1.52 mm: 3415 quads seed 0 and 5123 quads seed 1 pinched, 5123 seed 0 / 2 and 7684
#: seeds 0-2 did not): a third try (~5 s) is far cheaper than the triangle-split
#: fallback plus a second attempt (~60 s there).
QUADRIFLOW_SEEDS: tuple[int, ...] = (0, 1, 2)
#: Quad-count factor between successive QuadriFlow tries of one shell.
QUADRIFLOW_DENSER: float = 1.5
#: QuadriFlow runs on the full-resolution shell. Measured on the pillow block (136k
#: triangles, mean edge 0.25× the 1.52 mm quads; CPU per try 4-5 s) and not kept: a
#: quadric-decimated copy at 4-10× the quad count made each try slower (8-10 s; QuadriFlow
#: splits the long edges decimation leaves) and pinched more; an isotropic remesh to 0.35×
#: the quad size (2.4-3 s) made a try 2-10 s, and the remesh of the bit-identical shell
#: came out differently in a whole job (pymeshlab had run prepare and medial in that
#: process) than in a fresh one: 59822 vs 58778 triangles, 1 try vs 3 (9.5 s for the
#: third), so the whole job got slower, not faster.
#: Tries after this many are made only within ``MAX_QUADS``: QuadriFlow's time grows with
#: the quads asked for, and the shells that pinch at the budget are the slow ones (third
#: try, 2.25× the budget-capped target: shelf bracket 36000 quads 65 s CPU, closed; curved
#: shell panel 31000 quads 56 s and cantilever 35000 quads 80 s, both still pinched).
QUADRIFLOW_TRIES_OVER_BUDGET: int = 2
#: Catmull-Clark levels applied before the limit points are taken: a quad of the
#: layout carries a (2^L + 1)² grid of limit points.
SUBDIVISION_LEVELS: int = 1
#: Most Catmull-Clark levels for a coarse (paired) layout: one more per doubling of
#: its quads over the quad size.
MAX_SUBDIVISION_LEVELS: int = 3
#: Where QuadriFlow cannot close a shell, the shell is decimated (topology kept), its
#: triangles paired into quads and split (quadmesh.paired_quads), for quads of this ×
#: the quad size: coarser quads merge into fewer patches, the extra subdivision levels
#: keep the samples as dense.
PAIRED_QUAD_FACTOR: float = 2.0
#: Two triangles are paired into a quad only if their normals differ by at most this
#: and no corner of the quad exceeds the other (degrees).
PAIR_MAX_FOLD_DEG: float = 40.0
PAIR_MAX_CORNER_DEG: float = 150.0
#: Limit points are moved onto the surface being covered when closer than this × quad size.
PROJECTION_MAX_FRACTION: float = 1.0
#: Largest patch side in quads (long patches curl; their interpolants wiggle).
MAX_PATCH_QUADS_PER_SIDE: int = 24
#: Sewing tolerance as a fraction of the quad size (patch boundaries at T-junctions of
#: the layout are different interpolants through the same points, a few µm apart).
SEWING_FRACTION_OF_QUAD: float = 0.02
#: Where sewing at that tolerance leaves free edges, the shell is sewn once more at this
#: one (fraction of the quad size, still far below the thin-member thickness ~2× the quad
#: size). Measured on the pillow block's triangle-split fallback at 1.52 mm (1739 patches):
#: 4 free edges at 0.02 and 0.05, none at 0.1; a free edge fails the judge anyway, and a
#: re-sew (~1 s) is cheaper than the judge plus a refined attempt.
SEWING_RETRY_FRACTION_OF_QUAD: float = 0.1
#: Where sewing leaves free edges, the merged patches within 2 quads of them are split
#: into single quads and the shell sewn again, at most this many times, before the
#: attempt fails.
MAX_SEWING_REPAIRS: int = 2
#: Retry loop: on a failed gate the quad size is multiplied by this.
REFINE_FACTOR: float = 0.7
#: Retry loop: at most this many attempts.
MAX_ATTEMPTS: int = 3
#: CPU seconds one attempt may take (layout, patches, sewing; checked between steps,
#: so a step already running finishes: the judge is not started once it is spent).
ATTEMPT_CPU_S: float = 60.0
#: CPU seconds of the whole strategy (the reconstruct stage's 180 leave room for
#: faceted after it under ``auto``).
POLYGONAL_CPU_S: float = 120.0
#: A further attempt is not started with less than this left of ``POLYGONAL_CPU_S``.
MIN_ATTEMPT_CPU_S: float = 15.0
#: QuadriFlow's CPU time per quad asked for, to refuse a try that cannot finish in the
#: attempt's budget (measured per try: curved shell panel 13,700 quads 36.6 s = 2.7 ms,
#: cantilever 35,000 quads 80 s, shelf bracket 36,000 quads 65 s, a voxel frame 2,100
#: quads 3.0 s; the largest per quad is taken).
QUADRIFLOW_CPU_S_PER_QUAD: float = 2.7e-3
#: Where the sewn candidate's faces cut through each other (BOPAlgo-confirmed on its
#: tessellation's suspects, before the judge), the samples within this × the quad size
#: of the crossings are smoothed and the faces there rebuilt (polygonal/crossfix.py);
#: round r smooths within (r + 1) × this. At most ``MAX_CROSSING_REPAIRS`` rounds.
#: Measured on the stored analyses (confirmed crossing pairs per round): voxel-soup
#: bracket 74 -> 7 -> 1 -> 0, nacelle hinge 9 -> 1 -> 1 -> 0 (a QuadriFlow fold wider
#: than one quad needed the third, widest round).
CROSSING_REPAIR_RADIUS_PER_QUAD: float = 1.0
MAX_CROSSING_REPAIRS: int = 3
#: Laplacian steps of one repair round (10 gave the counts above).
CROSSING_REPAIR_ITERATIONS: int = 10
#: A candidate the judge fails only for crossing faces (the STEP's re-read faces after
#: the ideal geometry may cross where the candidate's own check saw none) is repaired
#: near the judge's suspect pairs and judged again, at most this many times (a judge
#: costs 11-19 CPU-s on the voxel-soup bracket's 957-2003 faces; a new attempt ~60).
MAX_JUDGED_CROSSING_REPAIRS: int = 1
