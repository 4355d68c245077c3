"""to2cad geometry pipeline: pure functions from mesh bytes to CAD, preview and FEA files.

Entry point: :func:`pipeline.run.run_pipeline`. Stages and their modules:

- ``stl`` (numpy only, used by the API at the door), ``ingest`` — reading, units, welding,
  validation, islands;
- ``prepare`` — pymeshlab repair and decimation, checked closed and outward;
- ``reconstruct`` (+ ``brep`` OCP wrappers, ``distance``) — strategies and quality gates;
- ``export`` (+ ``fea`` gmsh) — GLB preview, msh/inp/vtu;
- ``verify`` — report.json.

Shared: ``mesh`` (the frozen Mesh), ``params``, ``topology``, ``tolerances`` (every
numeric tolerance, mm), ``progress``, ``errors``.

This package imports nothing heavy at import time; ``pipeline.stl`` and
``pipeline.errors`` stay importable without OCP, pymeshlab or gmsh.
"""
