"""Stage 1 — ingest: stl (numpy only; the API reads uploads with it, so this package's
__init__ imports nothing), loadcase (the load-case JSON), stage (units, weld, islands)."""
