"""The core floor: the frozen Mesh, topology (edges, bodies, components, boundary loops),
distances, the shared mesh operations (weld, compact, repair, decimate, orient) and voxel
grids. Imports only the shared modules (params, errors, progress, tolerances)."""
