"""STEP bytes of small solids built with gmsh's OpenCASCADE kernel (for FEA tests)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from typing import Any


def occ_step(build: Callable[[Any], None]) -> bytes:
    """STEP bytes of the solids ``build(gmsh.model.occ)`` creates."""
    import gmsh

    from pipeline.kernels.gmsh import GMSH_LOCK

    with GMSH_LOCK, tempfile.TemporaryDirectory() as tmp:
        gmsh.initialize(readConfigFiles=False, interruptible=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            build(gmsh.model.occ)
            gmsh.model.occ.synchronize()
            path = os.path.join(tmp, "shape.step")
            gmsh.write(path)
            with open(path, "rb") as fh:
                return fh.read()
        finally:
            gmsh.finalize()


def thin_tube(occ: Any) -> None:
    """r 10 mm tube, 0.3 mm wall, 10 mm long: coarse quadratic tets invert on it."""
    outer = occ.addCylinder(0, 0, 0, 0, 0, 10, 10)
    inner = occ.addCylinder(0, 0, 0, 0, 0, 10, 9.7)
    occ.cut([(3, outer)], [(3, inner)])


def bar(occ: Any) -> None:
    """40 x 4 x 4 mm bar along x from the origin."""
    occ.addBox(0, 0, 0, 40, 4, 4)
