"""The one door to each external kernel: OpenCASCADE (occ, faces, bspline, step) with every
status checked and failures raised, and gmsh (gmsh: the session; gmsh_child: a killable
child process). Imports only core and the shared modules."""
