"""The one door to gmsh: its session discipline and readers of the mesh it made.

gmsh is a process-global C++ library: one session per process at a time
(:data:`GMSH_LOCK`), initialised with ``interruptible=False`` (gmsh's own SIGINT
handler would swallow the host's signals), the terminal silenced, and finalised in
``finally``. Whatever gmsh raises becomes :class:`~pipeline.errors.ExportFailed`,
after the host's signals are re-raised. Meshing that can hang runs in a child
process (:mod:`pipeline.kernels.gmsh_child`); these helpers run wherever gmsh does.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from pipeline.errors import ExportFailed
from pipeline.kernels.gmsh_child import ChildCall, start_in_child
from pipeline.progress import reraise_if_host
from pipeline.tolerances import (
    FEA_MIN_SICN,
    FEA_MIN_SIZE_FRACTION,
    FEA_OPTIMISE_BUDGET_S,
    GMSH_MAX_RETRIES,
    GMSH_SURFACE_TIMEOUT_S,
)

__all__ = ["GMSH_LOCK", "TET4", "TET10", "ALGO_DELAUNAY", "ALGO_HXT", "session",
           "element_qualities", "optimise_tets", "tet_arrays", "load_step", "surface_mesh_ok",
           "start_surface_mesh_check", "surface_mesh_verdict",
           "surface_mesh_ok_in_process"]

#: one gmsh session per process at a time (gmsh's state is global)
GMSH_LOCK = threading.Lock()
#: gmsh element types: 4-node and 10-node tetrahedra
TET4, TET10 = 4, 11
#: gmsh's 3D algorithms: Delaunay (the default here) and HXT (the fallback)
ALGO_DELAUNAY, ALGO_HXT = 1, 10

_T = TypeVar("_T")


def session(body: Callable[[str], _T]) -> _T:
    """``body(tmp)`` inside one gmsh session, with ``tmp`` a private temporary directory.

    Raises
    ------
    ExportFailed
        Whatever gmsh (or ``body``) raised, with its message; host signals and
        ``MemoryError`` propagate unchanged.
    """
    import gmsh

    with GMSH_LOCK, tempfile.TemporaryDirectory(prefix="to2cad_gmsh_") as tmp:
        gmsh.initialize(readConfigFiles=False, interruptible=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.option.setNumber("General.Verbosity", 1)
            return body(tmp)
        except ExportFailed:
            raise
        except Exception as exc:
            reraise_if_host(exc)
            raise ExportFailed(f"gmsh failed: {str(exc).strip() or type(exc).__name__}.") from exc
        finally:
            gmsh.finalize()


def element_qualities(elem_type: int) -> np.ndarray:
    """(k,) minimum scaled Jacobian (SICN) of every element of gmsh type ``elem_type``
    in the current model (empty if there is none)."""
    import gmsh

    tags, _ = gmsh.model.mesh.getElementsByType(elem_type)
    if len(tags) == 0:
        return np.zeros(0)
    return np.asarray(gmsh.model.mesh.getElementQualities(tags, "minSICN"))


#: an optimiser pass that lifts the min SICN by less than this ends the optimisation
_MIN_GAIN = 0.005


def optimise_tets(*, target_sicn: float = FEA_MIN_SICN,
                  budget_s: float = FEA_OPTIMISE_BUDGET_S) -> dict[str, Any]:
    """Optimise the current model's linear tets by Netgen's optimiser (swaps and
    smoothing), pass after pass, until their min SICN reaches ``target_sicn``, a pass
    gains less than ``_MIN_GAIN``, or another pass as long as the longest so far would
    end past ``budget_s``.

    On a 60 x 10 x 10 box at 1.26 mm (30k tets, min SICN 0.011 from gmsh's own
    optimiser): Netgen 0.085, 0.089, 0.090 after 1, 2, 3 passes (5-8 s each at load 6),
    then no gain (its worst tets have three nodes on the surface). gmsh's default
    optimiser and "Relocate3D" changed nothing there, "UntangleMeshGeometry" took 16-26 s
    and left it worse than Netgen.

    Returns the report's ``min_sicn_before_optimise`` and ``optimise`` (each pass: min
    SICN after it and seconds; the total seconds; whether the target was reached).
    """
    import gmsh

    sicn = element_qualities(TET4)
    before = float(sicn.min()) if sicn.size else None
    best = before
    passes: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    while best is not None and best < target_sicn:
        longest = max((p["seconds"] for p in passes), default=0.0)
        if passes and time.perf_counter() - t0 + longest > budget_s:
            break
        start = time.perf_counter()
        gmsh.model.mesh.optimize("Netgen")
        previous, best = best, float(element_qualities(TET4).min())
        passes.append({"method": "Netgen", "min_sicn": best,
                       "seconds": time.perf_counter() - start})
        if best - previous < _MIN_GAIN:
            break
    return {"min_sicn_before_optimise": before,
            "optimise": {"target_min_sicn": target_sicn, "budget_s": budget_s,
                         "passes": passes, "seconds": time.perf_counter() - t0,
                         "reached": best is not None and best >= target_sicn}}


def tet_arrays(tet_type: int, *, skin_group: str = "skin",
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """The current model's tetrahedra as arrays.

    Returns
    -------
    nodes : (n, 3) float64, mm: only the nodes the tets use.
    tets : (k, 4) or (k, 10) int64 rows of ``nodes``, in gmsh's node order.
    skin : (s,) int64 rows of ``nodes`` in the 2D physical group ``skin_group``.
    index : maps gmsh node tags to rows of ``nodes`` (-1 for a node no tet uses).
    """
    import gmsh

    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    order = np.argsort(node_tags)
    node_tags = np.asarray(node_tags)[order]
    nodes = np.asarray(coords).reshape(-1, 3)[order]

    def lookup(tags: np.ndarray) -> np.ndarray:  # gmsh node tag -> row of ``nodes``
        return np.searchsorted(node_tags, tags).astype(np.int64)

    _, tet_nodes = gmsh.model.mesh.getElementsByType(tet_type)
    per = 10 if tet_type == TET10 else 4
    tets = lookup(np.asarray(tet_nodes)).reshape(-1, per)
    skin_tags, _ = gmsh.model.mesh.getNodesForPhysicalGroup(2, _physical_tag(gmsh, 2, skin_group))
    skin = np.unique(lookup(np.asarray(skin_tags))) if len(skin_tags) else np.zeros(0, np.int64)
    used = np.unique(tets)  # drop nodes only on geometry vertices/edges outside tets
    remap = np.full(len(nodes), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    skin = remap[skin]
    return nodes[used], remap[tets], skin[skin >= 0], lambda tags: remap[lookup(tags)]


def _physical_tag(gmsh: Any, dim: int, name: str) -> int:
    for d, tag in gmsh.model.getPhysicalGroups(dim):
        if gmsh.model.getPhysicalName(d, tag) == name:
            return tag
    raise ExportFailed(f"gmsh lost the physical group {name!r}.")


def load_step(gmsh, step: bytes, tmp: str, size_mm: float) -> None:  # noqa: ANN001
    """Import ``step`` into a new gmsh model with the tet-meshing options: sizes
    ``size_mm`` (minimum ``FEA_MIN_SIZE_FRACTION`` of it), Delaunay + optimiser, 1 thread,
    linear elements. Raises what gmsh raises (a plain Exception with its log line)."""
    path = os.path.join(tmp, "model.step")
    with open(path, "wb") as fh:
        fh.write(step)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("to2cad")
    gmsh.model.occ.importShapes(path)
    gmsh.model.occ.synchronize()
    gmsh.option.setNumber("Mesh.MeshSizeMax", size_mm)
    gmsh.option.setNumber("Mesh.MeshSizeMin", size_mm * FEA_MIN_SIZE_FRACTION)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    # Delaunay + gmsh's built-in optimiser (~1 s for 28k tets); HXT is faster but its
    # built-in optimisation took 23 s on the same corpus part, so it is only the fallback.
    gmsh.option.setNumber("Mesh.Algorithm3D", ALGO_DELAUNAY)
    gmsh.option.setNumber("Mesh.Optimize", 1)
    gmsh.option.setNumber("General.NumThreads", 1)  # one worker per core (DESIGN §6)
    gmsh.option.setNumber("Mesh.ElementOrder", 1)
    gmsh.option.setNumber("Mesh.MaxRetries", GMSH_MAX_RETRIES)


def surface_mesh_ok(step: bytes, element_size_mm: float, *,
                    timeout_s: float = GMSH_SURFACE_TIMEOUT_S) -> tuple[bool, str]:
    """Gate: can gmsh mesh every surface of the STEP within ``timeout_s`` (s, in a
    child process)? Returns (ok, message); a timeout or a crashed child fails it."""
    with start_surface_mesh_check(step, element_size_mm, timeout_s=timeout_s) as check:
        return surface_mesh_verdict(check)


def start_surface_mesh_check(step: bytes, element_size_mm: float, *,
                             timeout_s: float = GMSH_SURFACE_TIMEOUT_S) -> ChildCall:
    """:func:`surface_mesh_ok` started in its child and not waited for: the caller works
    meanwhile, then takes :func:`surface_mesh_verdict` (a ``with`` block kills it unread)."""
    return start_in_child("pipeline.kernels.gmsh:surface_mesh_ok_in_process",
                          {"step": step, "element_size_mm": element_size_mm},
                          timeout_s=timeout_s, label="2D surface mesh")


def surface_mesh_verdict(check: ChildCall) -> tuple[bool, str]:
    """(ok, message) of a started :func:`start_surface_mesh_check` (waits for it)."""
    try:
        ok, message = check.result()
    except ExportFailed as exc:
        return False, exc.message
    return bool(ok), str(message)


def surface_mesh_ok_in_process(step: bytes, element_size_mm: float,
                               on_step: Callable[[str, float], None] | None = None,
                               ) -> tuple[bool, str]:
    """:func:`surface_mesh_ok` in this process (the child's side)."""
    def body(tmp: str) -> tuple[bool, str]:
        import gmsh

        try:
            load_step(gmsh, step, tmp, element_size_mm)
        except Exception as exc:  # gmsh raises plain Exception with its log line
            reraise_if_host(exc)
            return False, f"gmsh could not import the STEP: {exc}"
        try:
            gmsh.model.mesh.generate(2)
        except Exception as exc:
            reraise_if_host(exc)
            return False, f"gmsh surface mesh failed: {exc}"
        n_tri = sum(len(t) for t in gmsh.model.mesh.getElements(2)[1])
        if n_tri == 0:
            return False, "gmsh produced no surface triangles"
        return True, f"{n_tri} surface triangles"

    return session(body)
