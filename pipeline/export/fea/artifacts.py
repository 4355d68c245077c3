"""A job's FEA files, written once: ``mesh.msh``/``.inp``/``.bdf``/``.vtu`` with face groups.

The groups are the skin, the STEP's named faces (``bolt_hole_1`` …, carried by the
:class:`~pipeline.export.fea.mesh.FeaMesh`) and, with a load case, one group per
support and load region (``support_1`` …, ``load_1`` … or ``<set>_load_1`` for
several load sets). The writers are :func:`pipeline.export.fea.formats.fea_files`.
"""

from __future__ import annotations

import re

from pipeline.export.fea.formats import face_groups_in_regions, fea_files
from pipeline.export.fea.mesh import FeaMesh, named_groups
from pipeline.export.fea.tets import skin_triangles
from pipeline.ingest.loadcase import LoadCase, Region

__all__ = ["fea_artifacts", "load_case_regions"]


def load_case_regions(load_case: LoadCase | None) -> dict[str, Region]:
    """Named regions of a load case, for face groups (none without a load case)."""
    if load_case is None:
        return {}
    out = {f"support_{k + 1}": s.region for k, s in enumerate(load_case.supports)}
    several = len(load_case.load_sets) > 1
    for j, ls in enumerate(load_case.load_sets):
        prefix = f"{_slug(ls.name, j)}_" if several else ""
        for k, load in enumerate(ls.loads):
            out[f"{prefix}load_{k + 1}"] = load.region
    return out


def fea_artifacts(fea: FeaMesh, load_case: LoadCase | None,
                  ) -> tuple[dict[str, bytes], dict[str, dict[str, int]]]:
    """mesh.msh / mesh.inp / mesh.bdf / mesh.vtu (bytes by name) and, per group,
    ``{"n_triangles", "n_nodes"}``."""
    skin = skin_triangles(fea.tets, fea.nodes)
    groups = {**named_groups(fea, skin),
              **face_groups_in_regions(fea.nodes, skin, load_case_regions(load_case))}
    return fea_files(fea.nodes, fea.tets, groups)


def _slug(name: str, index: int) -> str:
    slug = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")[:24]
    return slug or f"LC{index + 1}"
