"""to2cad geometry pipeline: pure functions from mesh bytes to CAD, preview and FEA files.

Entry points in :mod:`pipeline.run` (``run_pipeline``, ``run_variant``, ``medial_only``,
``compile_kernels``). One room per stage, in the order they run::

    ingest/       stl (numpy only: the API reads uploads with it), loadcase, stage
    prepare.py    pymeshlab repair and decimation, checked closed and outward
    medial/       the MAT input remesh, shrinking ball / Voronoi poles, regularisation
    decompose/    ideal/ (exact holes, bosses, pads), sheets (sheets and struts)
    reconstruct/  stage (dispatch), contract, gates, faceted, analytical/, polygonal/,
                  thicken (thickness variants)
    export/       stage, preview (GLB), fea/ (tet mesh, formats, sizing, fallbacks)
    verify/       report, extras (stiffness check, GLB check), stiffness, report_html

Below the stages: ``core/`` (Mesh, topology, distances, mesh operations, voxel grids)
and ``kernels/`` (the one door to OpenCASCADE, STEP names and gmsh). Shared by all:
``params``, ``errors``, ``progress``, ``tolerances`` (every numeric tolerance, mm);
``analysis`` stores what the stages before reconstruct produced, for variants.
A room imports the rooms above it in this list and the shared layers, never a later
stage (docs/architecture.md has the table).

This package imports nothing heavy at import time; ``pipeline.ingest.stl`` and
``pipeline.errors`` stay importable without OCP, pymeshlab or gmsh.
"""
