"""Stage 6 — export: stage (STEP, GLB, FEA files), preview (the GLB), fea/ (the tet mesh and
its fallbacks, formats, sizing, named groups)."""
