"""Every numeric tolerance and limit of the pipeline, in one place.

Lengths are in millimetres (the pipeline's model unit after ingest); fractions
are dimensionless. Change a value here, never inline in an algorithm.
"""

from __future__ import annotations

# --- reading -----------------------------------------------------------------
#: Default refusal limit for a mesh's triangle count (checked before allocation).
MAX_TRIANGLES_DEFAULT: int = 20_000_000

# --- ingest --------------------------------------------------------------------
#: Vertices closer than this (mm, per coordinate after quantisation) are welded.
WELD_TOLERANCE_MM: float = 1e-6
#: A face whose area is below this (mm^2) counts as degenerate and is dropped.
DEGENERATE_AREA_MM2: float = 1e-12
#: A mesh whose absolute enclosed volume is below this (mm^3) is degenerate.
MIN_VOLUME_MM3: float = 1e-9

# --- prepare ---------------------------------------------------------------------
#: Holes with at most this many boundary edges are closed during repair.
MAX_HOLE_EDGES: int = 100
#: If decimation fails, the undecimated repaired mesh is used only up to this many
#: faces (a faceted STEP costs ~1 ms and ~1 KB per face to write and re-read).
MAX_UNDECIMATED_FACES: int = 30_000
#: Decimation may change the volume by at most this (% of the input's): a coarser mesh
#: that loses more is refused and a finer one tried (the faceted solid is this mesh).
PREPARE_MAX_VOLUME_CHANGE_PCT: float = 1.0
#: Relative volume change of repair+decimation above which a warning is emitted.
PREPARE_VOLUME_WARN_FRACTION: float = 0.01

# --- B-Rep -----------------------------------------------------------------------
#: The faceted build merges vertices closer than this (mm) first: OCC makes no edge
#: between two vertices within its confusion distance (1e-7 mm).
FACETED_WELD_TOLERANCE_MM: float = 1e-6
#: ``auto`` tries faceted first when the prepared mesh has at most this many planar
#: regions: a polyhedron's faceted solid is its exact geometry with as many faces, which
#: no other strategy beats (the 4-triangle tetrahedron spent 45 CPU-s in polygonal).
AUTO_FACETED_FIRST_MAX_REGIONS: int = 20
#: Neighbouring triangles whose normals turn by at most this (degrees) are one region.
AUTO_FACETED_FIRST_TURN_DEG: float = 0.01
#: Sewing tolerance (mm) for BRepBuilderAPI_Sewing when the direct build fails.
SEWING_TOLERANCE_MM: float = 1e-4
#: Linear tolerance (mm) for ShapeUpgrade_UnifySameDomain (coplanar face merge).
UNIFY_LINEAR_TOLERANCE_MM: float = 1e-5
#: Angular tolerance (radians) for ShapeUpgrade_UnifySameDomain.
UNIFY_ANGULAR_TOLERANCE_RAD: float = 1e-6
#: Tessellation of the STEP shape for distance checks: linear deflection as a
#: fraction of the bbox diagonal (planar faces tessellate exactly anyway).
TESSELLATION_DEFLECTION_FRACTION: float = 1e-3
#: Relative precision of every B-Rep volume (BRepGProp's adaptive integration, per
#: face): the default non-adaptive rule gave -1.90 % where eps = 1e-6 gave -1.25 % on a
#: 51-face B-spline solid. On the nacelle hinge's 216 B-spline faces (load 10): default
#: 62,051.7 mm³ in 5.2 s; 1e-4 61,782.7 in 7.4 s; 1e-5 61,783.3 in 15.7 s; 1e-6 61,784.0
#: in 35.9 s. 1e-4 is 2e-5 off the finest for 1.4x the default's time.
VOLUME_INTEGRATION_EPS: float = 1e-4
#: Tessellation angular deflection (radians).
TESSELLATION_ANGULAR_DEFLECTION_RAD: float = 0.5

# --- gates (DESIGN section 4) ----------------------------------------------------
#: Maximum |volume deviation| in percent of the input volume.
GATE_MAX_VOLUME_DEVIATION_PCT: float = 3.0
#: Maximum p95 two-sided distance in percent of the input bbox diagonal.
GATE_MAX_P95_PCT_DIAG: float = 1.0

#: Face crossings (the ``no_face_crossings`` gate): crossing triangles of two faces
#: that reach no farther than this fraction of the tessellation's deflection from the
#: boundary the faces share are tessellation noise (on the nacelle hinge, deflection
#: 0.11 mm: 4 face pairs BOPAlgo calls clean reached 0.010-0.015 mm, the 11 it faults
#: 0.014-1.98 mm; the checker decides above this).
FACE_CROSSING_NOISE_FRACTION: float = 0.05
#: Tessellation nodes of neighbouring faces closer than this fraction of the bbox
#: diagonal are one vertex (shared edges: their nodes coincide).
FACE_CROSSING_WELD_FRACTION: float = 1e-6
#: OCC's pairwise confirmation starts no face pair after this many seconds ...
FACE_CROSSING_CHECK_BUDGET_S: float = 15.0
#: ... and refuses a pair whose pole counts multiply to more than this (the nacelle
#: hinge: 3.1M poles² took 16 s, 47k 0.37 s, load 6).
FACE_CROSSING_MAX_CHECK_COST: float = 500_000.0

# --- verify ----------------------------------------------------------------------
#: The edit check (split at the centre plane, a drilled hole): wall-clock limit (s) of
#: its booleans (a child process) ...
EDIT_CHECK_TIMEOUT_S: float = 120.0
#: ... and how far (% of the whole) the two halves' volumes may miss the whole.
EDIT_SPLIT_MAX_SUM_ERROR_PCT: float = 0.01
#: Number of surface samples per direction for the two-sided distance.
DISTANCE_SAMPLES: int = 20_000

# --- FEA -----------------------------------------------------------------------
#: Default tetrahedron size as a fraction of the bbox diagonal.
FEA_ELEMENT_SIZE_FRACTION: float = 0.03
#: Smallest element size as a fraction of the default size.
FEA_MIN_SIZE_FRACTION: float = 0.25
#: A second-order mesh is accepted only if every element's SICN exceeds this.
FEA_MIN_SICN_ORDER2: float = 0.0
#: A linear tet mesh whose worst tet has a SICN below this is optimised by gmsh's
#: optimisers (pipeline/kernels/gmsh.py: optimise_tets) until it is not, within
#: FEA_OPTIMISE_BUDGET_S; if it stays below, the report, the CLI and the page warn.
FEA_MIN_SICN: float = 0.1
#: Seconds gmsh's optimisers may spend on one tet mesh (a pass is not started when it
#: would end past this, judged by the longest pass so far).
FEA_OPTIMISE_BUDGET_S: float = 20.0
#: A tet mesh filled from a surface instead of the STEP (export's fallbacks) gets the
#: STEP's named faces (``bolt_hole_1`` …) as the boundary triangles whose centroid lies
#: within this fraction of the element size of the named face, with a normal within
#: FEA_NAME_TRANSFER_MAX_ANGLE_DEG of the face's. Half an element: the prepared mesh
#: lies 0.1-0.3 mm off an exact hole (its fit residual) where elements are 1.8 mm, and
#: walls are at least two elements thick, so the far wall is never in reach.
FEA_NAME_TRANSFER_SIZE_FRACTION: float = 0.5
FEA_NAME_TRANSFER_MAX_ANGLE_DEG: float = 30.0
#: Wall-clock limit (s) of one gmsh child process (pipeline/kernels/gmsh_child.py) making
#: the FEA tet mesh of a STEP or of a surface, start-up and file writing included.
#: Normal corpus FEA meshes (<= FEA_MAX_TETS) take 3-30 s on the 2-core box (export
#: stages in docs/benchmarks.md: 4.6-32.6 s with the GLB); 300 s is ~10x the slowest,
#: and the three gmsh tries of export() (STEP, tessellation, prepared mesh) stay
#: within half the worker's 1800 s soft time limit.
GMSH_TET_TIMEOUT_S: float = 300.0
#: ... of the 2D surface-mesh gate of every candidate STEP (pipeline/reconstruct/gates.py; at the
#: default size, normally under 5 s).
GMSH_SURFACE_TIMEOUT_S: float = 120.0
#: gmsh's ``Mesh.MaxRetries`` (default 10): how often a surface whose boundary
#: cannot be recovered is meshed again after splitting the crossing curve segments.
#: Each retry goes through ~10 deeper split levels; on the faceted michell hub STEP
#: (three sliver planes, their 1D meshes cross) 10 retries ran > 200 s in the 2D
#: mesh, 2 retries gave up after ~2 s (the FEA mesh then fills a surface instead).
GMSH_MAX_RETRIES: int = 2
#: The parent checks whether its gmsh child has finished this often (s) ...
GMSH_CHILD_POLL_S: float = 0.05
#: ... and calls the progress callback (cancellation, time limits) this often (s).
GMSH_CHILD_PROGRESS_S: float = 1.0

# --- medial axis (pipeline/medial, DESIGN §3.3) ----------------------------------
#: Shrinking ball: masbcpp's "denoise preserve" angle (degrees). A ball whose
#: separation angle would drop below it while r > |p - q| keeps its previous size.
MAT_DENOISE_PRESERVE_DEG: float = 20.0
#: Shrinking ball convergence: a sample less than this fraction of r inside the
#: ball counts as on it (masbcpp's delta_convergence, relative). The radius is then
#: at most 0.3 % too large; the slack lets the disk bounds of the kd-tree prune
#: the leaves a tube's ball touches all around (1M torus samples: 11 CPU-s at 3e-3,
#: 18 at 1e-3, 26 at 3e-4; the plate's cost does not depend on it).
MAT_CONVERGENCE_FRACTION: float = 3e-3
#: Shrinking ball warm start: every k-th point is solved first from the cold radius.
MAT_WARM_STRIDE: int = 16
#: Shrinking ball warm start: levels are added (every k-th of every k-th …) until
#: at most this many points are solved from the cold radius.
MAT_COLD_MAX_POINTS: int = 4096
#: Warm-start radius = this × the larger radius of the two solved points that
#: bracket a point in kd-tree order (its spatial neighbours).
MAT_WARM_START_FACTOR: float = 1.5
#: Shrinking ball: a start ball that is already empty is grown by this factor
#: (up to the cold radius) and the search redone.
MAT_REGROW_FACTOR: float = 4.0
#: Samples closer than this fraction of the bbox diagonal to the ball's own point
#: are ignored (duplicates from sharp-edge normal splitting).
MAT_COINCIDENT_FRACTION: float = 1e-9
#: Voronoi poles: Qhull input jitter as a fraction of the bbox diagonal (DESIGN §5).
MAT_QHULL_JITTER_FRACTION: float = 1e-7
#: Regularisation: medial points whose spokes make a smaller angle are removed
#: (masbcpp uses 20–32 degrees).
MAT_MIN_SEPARATION_DEG: float = 25.0
#: Regularisation, global importance (pipeline/medial/importance.py): a ball whose
#: contacts all lie within geodesic min(this × r, cap) of its sample is removed
#: (a sheet ball's contacts are >= 2 r apart plus twice the rim distance, a
#: tube ball's π r; a voxel-step fringe ball's about 2 r).
MAT_IMPORTANCE_MIN_RATIO: float = 2.5
#: ... the cap, × the median input edge: contacts farther apart than this always
#: keep the ball (large parts keep their bisector sheets; bounds the search).
MAT_IMPORTANCE_CAP_EDGE_FRACTION: float = 6.0

# --- FEA mesh sizing, load cases, stiffness check (issue 6) -----------------------
#: Elements through the thinnest wall (DESIGN §3.7): size = wall / this.
FEA_ELEMENTS_THROUGH_WALL: int = 2
#: The "thinnest wall" is this percentile of the local thickness samples
#: (a robust minimum: single rays through staircase corners are not walls).
FEA_THIN_WALL_PERCENTILE: float = 5.0
#: Surface samples (face centroids) for the inward-ray thickness estimate.
FEA_THICKNESS_SAMPLES: int = 2000
#: Tet budget: the element size is raised (and a warning given) if the
#: wall-based size would give more tetrahedra than this (2 cores, ~1 GB).
FEA_MAX_TETS: int = 100_000
#: Mean volume of a gmsh tet of edge h, as a fraction of h^3 (measured ~0.09–0.12).
FEA_TET_VOLUME_FRACTION: float = 0.1
#: A surface normal faces a load-case direction ('top (+z facing)') if its cosine
#: with that direction is at least this (60 degrees: staircase treads and smoothed slopes).
LOADCASE_FACING_COS: float = 0.5
#: The design proposal's surface is decimated to this many triangles before its
#: tet mesh for the stiffness check (the 3x up-sampled corpus cases have 100k+).
STIFFNESS_PROPOSAL_MAX_FACES: int = 40_000
#: ... and towards this many triangles per (element size)² of its area: 1.5 × 4 / √3, the
#: equilateral triangles of that edge and half as many again for the surface's features
#: (staircase steps, hole rims), which the decimation keeps.
STIFFNESS_PROPOSAL_FACES_PER_AREA: float = 3.5
#: ... and its edges longer than this × the element size split at their midpoints, so
#: that they end between 0.75 and 1.5 sizes, about as long as a STEP face's mesh edges
#: (a split at 1 size left a median of 0.56 sizes: finer than the reconstruction's).
STIFFNESS_SURFACE_SPLIT: float = 1.5
#: Element order of the stiffness check: straight-sided quadratic tets on the linear mesh
#: (linear ones lock in bending: the bolt plate 10 % too stiff at two tets through 6 mm).
STIFFNESS_ORDER: int = 2
#: A surface node is held by a support when the region covers this fraction of the
#: surface around it, weighted by its hat function (pipeline/verify/stiffness.py).
STIFFNESS_SUPPORT_COVER: float = 0.25
#: The iterative elasticity solve stops when its strain energy's estimated relative
#: error is below this (pipeline/verify/solver.py: _cg). The estimate is that of the
#: iterate five steps back: on the 90k-tet cantilever the energy was 2.2e-7 from a 1e-11
#: solve's at 1e-6 (39 iterations; 1e-8: 49), 300x below its stated discretisation error.
STIFFNESS_ENERGY_RTOL: float = 1e-6
#: Problems with at most this many unknowns are solved directly (SuperLU).
STIFFNESS_DIRECT_MAX_DOFS: int = 10_000
#: glTF preview budget (issue 6: typically <= 5 MB) and the ghost's face cap.
GLB_MAX_BYTES: int = 5_000_000
GLB_GHOST_MAX_FACES: int = 60_000
#: Medial mesh: a medial face whose longest edge exceeds this × its input face's
#: longest edge spans two sheets and is dropped.
MEDIAL_MAX_EDGE_FACTOR: float = 4.0
#: Medial mesh: faces with area below this × (input edge)^2 are degenerate.
MEDIAL_MIN_FACE_AREA_FRACTION: float = 1e-4
#: Medial mesh: points closer than this × the median input edge are merged.
MEDIAL_MERGE_EDGE_FRACTION: float = 0.5
#: Medial mesh: uniform Laplacian smoothing steps of the centres.
MEDIAL_SMOOTH_ITERATIONS: int = 1
#: Regularisation: balls with r below this × the median input edge are removed.
MAT_MIN_RADIUS_EDGE_FRACTION: float = 0.25
#: Classification: samples within r + this × median edge of a centre are contacts.
CLASSIFY_CONTACT_EDGE_FRACTION: float = 0.3
#: Classification: contacts closer than this × median edge are one contact group.
CLASSIFY_LINK_EDGE_FRACTION: float = 2.5
#: Classification: a single group whose mean contact direction is shorter than
#: this (contacts all around the ball, a ring) marks a curve (tube) point.
CLASSIFY_RING_MEAN_LENGTH: float = 0.35

# --- MAT input (pipeline/medial/remesh.py) ---------------------------------------------------
#: Remeshing: at least this many target edges fit along the bbox diagonal.
MAT_MAX_EDGES_PER_DIAG: float = 100.0
#: Remeshing: vertex budget of the MAT input (sets a lower bound on the edge).
MAT_MAX_VERTICES: int = 60_000
#: Edges with a dihedral angle above this (degrees) are sharp: kept by the
#: remesher, and vertex normals are not averaged across them.
MAT_SHARP_EDGE_DEG: float = 45.0
#: Taubin smoothing of a voxel staircase: steps per (voxel / target edge)^2.
TAUBIN_STEPS_PER_VOXEL: float = 8.0
#: Taubin smoothing step bounds.
TAUBIN_MIN_STEPS: int = 2
TAUBIN_MAX_STEPS: int = 30
#: The MAT surface may differ from the input's volume by at most this (%): beyond, its
#: walls are offset along their normals to restore it (a frame of 3-voxel bars grew
#: 2.0 % in remeshing and Taubin smoothing).
MAT_MAX_VOLUME_CHANGE_PCT: float = 1.0
#: preview.glb: at most this many medial faces in the ``skeleton`` node.
SKELETON_GLB_MAX_FACES: int = 20_000

#: Surfaces with more faces get a decimated copy of this many faces for the ideal-geometry
#: fits (prepare makes it: PrepareResult.fit_surface).
MAX_FIT_FACES: int = 40_000
#: Vertices of the MAT surface closer than this (mm, per coordinate) are copies of one point
#: (the surface is split at sharp edges); polygonal merges them before quad meshing.
SPLIT_COPY_TOLERANCE_MM: float = 1e-9

# --- MAT input remesh of large facets (pipeline/medial/remesh.py, issue #19) ----------------
#: Isotropic remeshing iterations at the target edge (one pass of split/collapse/flip/relax
#: each; the remesher splits a long edge once per pass).
MAT_REMESH_ITERATIONS: int = 4
#: Inputs whose longest edge needs more than this many halvings to reach 4/3 target are
#: "large facets" (a CAD tessellation): short edges collapsed, then coarse-to-fine remeshing.
MAT_LARGE_FACET_SPLITS: int = 2
#: Large facets: at most this many coarser stages (target × 2, × 4, × 8), each projected
#: back onto the input surface; the first one iterates until its long edges are split.
MAT_COARSE_LEVELS: int = 3
#: Large facets: remeshing iterations of each later stage, the final one included (3 at
#: the final stage: same MAT radii on the box with a hole, +0.3-0.5 s).
MAT_STAGE_ITERATIONS: int = 2
#: Large facets: coarse stage k targets 2^k × this × target. The final stage halves their
#: edges; at 1.0 its median edge came out 5 % above target (box with a hole: 0.767 mm for
#: 0.728, 7 % fewer samples than the old remesh), at 0.95 at 1.5 % (0.739 mm).
MAT_COARSE_STAGE_SCALE: float = 0.95
#: Large facets: edges shorter than this × target are collapsed before remeshing (the
#: collapsed surface is what the stages project onto: at 0.25 its coarser hole chords cost
#: the drilled plate 0.015 % more volume change than 0.15).
MAT_COLLAPSE_EDGE_FRACTION: float = 0.15
#: Large facets are midpoint-subdivided (the remesh as it was) while that makes at most
#: this many times the faces the target edge gives the area; beyond, the coarse-to-fine
#: stages (the sliver-fan box: 6.5 x, remeshed in 87 s).
MAT_SUBDIVISION_MAX_FACE_RATIO: float = 3.0
#: Large facets: a collapse may turn no remaining face by more than this (degrees).
MAT_COLLAPSE_MAX_TURN_DEG: float = 10.0
