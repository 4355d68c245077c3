"""The FEA mesh: mesh (gmsh from the STEP), surface (gmsh from a surface), resurface (voxel
rebuild of a tessellation), tets (boundary faces, skin, SICN), formats (msh/inp/bdf/vtu),
artifacts (the files with their groups), sizing (the tet size)."""
