"""pymeshlab filter calls that do not depend on what the process ran before.

pymeshlab keeps a value that one call passed for a filter parameter as that filter's
default for the rest of the process (pymeshlab 2025.7: an isotropic remesh with
``checksurfdist=False`` makes the next call without it skip the check too; a decimation
with ``planarquadric=True`` in prepare made the polygonal layout's later decimation
planar). A worker's earlier jobs, or an earlier test, then change a later result.
:func:`run_filter` therefore passes every parameter of the filters the pipeline calls
with parameters: the caller's values over pymeshlab's documented defaults
(``pymeshlab.print_filter_parameter_list``). Filters without parameters are called
directly.
"""

from __future__ import annotations

from typing import Any

__all__ = ["FILTER_DEFAULTS", "run_filter"]

#: pymeshlab's documented default of every parameter of the filters called with
#: parameters; ``("%", x)`` is ``PercentageValue(x)`` (of the mesh's bounding box diagonal)
FILTER_DEFAULTS: dict[str, dict[str, Any]] = {
    "meshing_isotropic_explicit_remeshing": {
        "iterations": 10, "adaptive": False, "selectedonly": False, "targetlen": ("%", 1.0),
        "featuredeg": 30.0, "checksurfdist": True, "maxsurfdist": ("%", 1.0),
        "splitflag": True, "collapseflag": True, "swapflag": True, "smoothflag": True,
        "reprojectflag": True},
    "meshing_decimation_quadric_edge_collapse": {
        "targetfacenum": 6, "targetperc": 0.0, "qualitythr": 0.3, "preserveboundary": False,
        "boundaryweight": 1.0, "preservenormal": False, "preservetopology": False,
        "optimalplacement": True, "planarquadric": False, "planarweight": 0.001,
        "qualityweight": False, "autoclean": True, "selected": False},
    "meshing_surface_subdivision_midpoint": {
        "iterations": 3, "threshold": ("%", 1.0), "selected": False},
    "apply_coord_taubin_smoothing": {
        "lambda_": 0.5, "mu": -0.53, "stepsmoothnum": 10, "selected": False},
    "transfer_attributes_per_vertex": {
        "sourcemesh": 0, "targetmesh": 0, "vertexsampling": False, "geomtransfer": False,
        "normaltransfer": False, "colortransfer": True, "qualitytransfer": False,
        "selectiontransfer": False, "qualitydistance": False, "savebarycentric": False,
        "upperbound": ("%", 2.0), "onselected": False},
    "meshing_close_holes": {
        "maxholesize": 30, "selected": False, "newfaceselected": True,
        "selfintersection": True, "refinehole": False, "refineholeedgelen": ("%", 3.0)},
    "meshing_repair_non_manifold_edges": {"method": "Remove Faces"},
}


def run_filter(ms: Any, name: str, **params: Any) -> Any:
    """Apply pymeshlab filter ``name`` to ``ms`` (a ``pymeshlab.MeshSet``) with ``params``
    and every other parameter at its documented default; what the filter returns.

    Raises KeyError for a filter not in :data:`FILTER_DEFAULTS` and TypeError for a
    parameter it does not have (a misspelt one would otherwise be a silent default).
    """
    import pymeshlab

    defaults = FILTER_DEFAULTS[name]
    unknown = set(params) - set(defaults)
    if unknown:
        raise TypeError(f"{name} has no parameter(s) {sorted(unknown)}")
    full = {key: pymeshlab.PercentageValue(value[1]) if isinstance(value, tuple) else value
            for key, value in defaults.items()}
    full.update(params)
    return getattr(ms, name)(**full)
