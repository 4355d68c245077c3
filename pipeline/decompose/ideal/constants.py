"""Tolerances and limits of ideal-geometry detection and application (mm, degrees).

Kept here, beside the algorithms that use them (CONVENTIONS 6); every public
function takes them as keyword arguments with these defaults.
"""
from __future__ import annotations

from pipeline.tolerances import MAX_FIT_FACES as _MAX_FIT_FACES

# --- detection without a reference mesh (RANSAC + least squares) -------------------
#: A face belongs to a primitive if its vertices are within this distance (mm).
FIT_TOLERANCE_MM: float = 0.05
#: ... and its (smoothed) normal within this angle of the primitive's normal (deg).
FIT_ANGLE_DEG: float = 20.0
#: Smallest cylinder face region kept (mm^2, before the coverage test).
MIN_CYLINDER_AREA_MM2: float = 10.0
#: Smallest plane face region kept (mm^2).
MIN_PLANE_AREA_MM2: float = 100.0
#: ... and at least this fraction of the whole surface's area.
MIN_PLANE_AREA_FRACTION: float = 0.02
#: A cylinder must cover at least this arc around its axis (degrees).
MIN_CYLINDER_COVERAGE_DEG: float = 300.0
#: Holes up to this radius are named bolt_hole_k (or pin_bore_k on the axis of another
#: hole or of a boss), larger ones bore_k (mm).
BOLT_HOLE_MAX_RADIUS_MM: float = 8.0
#: Two cylinders are coaxial within this angle (deg) and with axis lines this fraction
#: of the smaller radius apart.
COAXIAL_DEG: float = 5.0
COAXIAL_FRACTION: float = 0.3
#: A hole whose faces leave a gap along its axis wider than this fraction of its radius
#: runs through separate lugs: a pin bore.
PIN_GAP_FRACTION: float = 1.0
#: A boss found on a part with a non-design region is kept only if the region has a
#: boss of its axis, its radius within this fraction, its axis line within this
#: fraction of the radius.
BOSS_MATCH_FRACTION: float = 0.2
#: Without a non-design region, a boss longer than this many radii is a member of the
#: optimised part (a marching-cubes strut), not a boss: it is left out.
MEMBER_LENGTH_PER_RADIUS: float = 6.0
#: Cylinder radius bounds (mm; the upper one also ≤ a quarter of the bbox diagonal).
MIN_CYLINDER_RADIUS_MM: float = 0.5
MAX_CYLINDER_RADIUS_MM: float = 100.0
#: RANSAC candidates drawn per primitive search, and failed searches before stopping.
RANSAC_CANDIDATES: int = 60
RANSAC_MAX_PRIMITIVES: int = 40
RANSAC_MAX_REJECTED: int = 5
#: Neighbour-averaging passes of the face normals (not across feature edges).
NORMAL_SMOOTHING_PASSES: int = 3
FEATURE_ANGLE_DEG: float = 45.0
#: A surface with at least this area fraction of lattice-direction facets is a voxel
#: staircase: its normals are averaged over all faces within this many median edges.
STAIRCASE_FRACTION: float = 0.8
STAIRCASE_SMOOTHING_EDGES: float = 2.0
#: ... and fitted with a distance tolerance of this many median edges.
STAIRCASE_TOLERANCE_EDGES: float = 0.8
#: The second sample of a cylinder candidate is one of this many nearest faces.
PAIR_NEIGHBOURS: int = 24
#: Regions grow across gaps up to this many median edges (staircase facets that miss).
GROW_GAP_EDGES: float = 2.0
#: Surfaces with more faces are fitted on a decimated copy of this many faces (prepare
#: makes that copy, so the number lives in pipeline.tolerances).
MAX_FIT_FACES: int = _MAX_FIT_FACES
#: Cylinder search stops after this many CPU seconds of the process (planes get half as
#: much again): a safety net only — the searches are bounded by RANSAC_MAX_PRIMITIVES and
#: RANSAC_MAX_REJECTED, and the corpus cases need 0.5-3 s. CPU time, not wall: a wall-clock
#: budget cut searches short on a loaded machine, so the primitives found depended on the
#: load. The report says when the budget ran out.
DETECTION_CPU_BUDGET_S: float = 30.0
#: Random seed of the RANSAC draws (detection is deterministic).
RANSAC_SEED: int = 20260513

#: A hole axis within this angle (deg) of a detected plane's normal, with an end within
#: this distance (mm) of that plane, is squared to the plane.
SQUARE_TO_PLANE_DEG: float = 10.0
SQUARE_TO_PLANE_MM: float = 1.5

# --- detection with a non-design / design-space mesh -------------------------------
#: Proposal faces within this distance of the non-design surface coincide with it (mm).
#: The corpus non-design meshes are voxel masks meshed by marching cubes: box edges
#: are chamfered by up to half an element (1 mm at 2 mm elements).
REFERENCE_COINCIDENCE_MM: float = 1.0
#: Fit tolerance on the coinciding region (a voxel staircase, smoothed or not).
REFERENCE_FIT_TOLERANCE_MM: float = 0.6
#: Normal angle tolerance on the coinciding region (deg).
REFERENCE_FIT_ANGLE_DEG: float = 35.0

# --- application (OCC booleans) --------------------------------------------------
#: A hole is cut this much beyond its detected extent at both ends (mm).
HOLE_OVERCUT_MM: float = 0.5
#: Wall of the sleeve fused around a hole before cutting it (fraction of r, mm cap),
#: so that the hole is one complete exact cylinder even where the base was wider.
SLEEVE_WALL_FRACTION: float = 0.15
SLEEVE_WALL_MAX_MM: float = 1.0
#: Fuzzy value of the ideal-geometry booleans (mm): faces this close count as coincident.
BOOLEAN_FUZZY_MM: float = 1e-3
#: a fuse/cut may change the part's volume by the tool's volume plus this fraction of
#: the part's (round-off of B-spline volumes); beyond it the boolean went wrong
BOOLEAN_VOLUME_SLACK: float = 1e-3
#: A surface point is on a primitive (and stays put in a thickness variant) within
#: this many fit residuals plus PIN_MIN_MM of its exact surface.
PIN_RMS_FACTOR: float = 3.0
PIN_MIN_MM: float = 0.05
#: A face of the result is a primitive's face if it is of the primitive's type and
#: its parameters match within this (mm; radians for directions).
NAME_MATCH_MM: float = 1e-3
NAME_MATCH_RAD: float = 1e-4
#: Plane faces of the result within this of a detected plane are named after it (mm).
PLANE_NAME_MATCH_MM: float = 0.05
