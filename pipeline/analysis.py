"""What the stages before reconstruct produced (:class:`Analysis`), as bytes and back.

A variant job starts from the stored analysis of its parent instead of
re-running ingest → prepare → medial → decompose. The format is a compressed
npz without pickles: arrays under dotted names (``ingested.mesh.vertices`` …),
one JSON document ``meta`` (reports, timings, body volumes, schema), and the
opaque blobs other packages serialise themselves (the decomposition's
``to_npz_bytes``; ideal primitives, whose frozen dataclasses are stored field
by field); the polygonal quad layout, if the job had one, as one array pair
per shell; the preview ghost; the input's tet sizing and the design proposal's FE
analysis (its key, energies, report and mesh). Foreign or newer bytes raise
``InvalidInput`` (code ``invalid_analysis_state``): the caller recomputes or fails
the job.

Fields added after schema 1 was first written (quad layout, ghost, tet sizing,
proposal analysis) are optional: bytes without them load with None there, and code
that does not know them ignores them, so the schema number stays 1.
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.topology import Body
from pipeline.decompose.ideal import IdealGeometry
from pipeline.decompose.sheets import Decomposition
from pipeline.errors import InvalidInput
from pipeline.ingest.stage import IngestResult
from pipeline.medial.axis import MedialAxis
from pipeline.medial.stage import MedialStage
from pipeline.prepare import PrepareResult
from pipeline.reconstruct.polygonal.quadmesh import QuadLayout, QuadMesh
from pipeline.verify.extras import ProposalFE, ProposalKey
from pipeline.verify.stiffness import StaticResult

__all__ = ["Analysis", "analysis_to_bytes", "analysis_from_bytes", "ANALYSIS_SCHEMA"]

ANALYSIS_SCHEMA = 1
_CODE = "invalid_analysis_state"
#: modules whose classes may be rebuilt (ideal primitives, the decomposition)
_TRUSTED_PREFIXES: tuple[str, ...] = ("pipeline.",)
#: where classes named in analyses stored before the regrouping of ``pipeline/`` live now
#: (the stored text keeps the old module; tests/data/plate_analysis_schema1.npz has both)
_MOVED_MODULES: dict[str, str] = {
    "pipeline.decompose": "pipeline.decompose.sheets",
    "pipeline.ideal.primitives": "pipeline.decompose.ideal.primitives",
}


@dataclass(frozen=True)
class Analysis:
    """What the stages before ``reconstruct`` produced, for one input.

    A variant job (new strategy, thickness scale, sizes) starts from a stored
    ``Analysis`` and re-runs only reconstruct → export → verify; when the job was built
    by the polygonal strategy, the variant starts from its quad layout too. The first
    job also stores what its export and verify stages computed from the input alone:
    the preview ghost, the input's tet sizing and the proposal's FE analysis (reused
    when its key matches).
    """

    ingested: IngestResult
    prepared: PrepareResult
    medial: MedialStage
    ideal: IdealGeometry
    decomposition: Decomposition | None = None
    stages: Mapping[str, Any] = field(default_factory=dict)  # timings of the stages above
    #: the quads of the job's polygonal solid (on ``medial.surface``), for its variants
    quad_layout: QuadLayout | None = None
    #: preview.glb's input ghost (``ingested.raw_mesh`` itself, or its decimated copy)
    ghost: Mesh | None = None
    #: the design proposal's stiffness analysis (with a load case)
    proposal_fe: ProposalFE | None = None
    #: ``fea_sizing`` of the prepared input ({"thickness", "sizing"}, JSON-ready)
    fea_sizing: Mapping[str, Any] | None = None


def analysis_to_bytes(analysis: Analysis) -> bytes:
    """Compressed npz bytes of ``analysis``."""
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"schema": ANALYSIS_SCHEMA, "stages": analysis.stages}
    ingested, prepared, medial = analysis.ingested, analysis.prepared, analysis.medial
    _put_mesh(arrays, "ingested.mesh", ingested.mesh)
    if ingested.raw_mesh is not ingested.mesh:
        _put_mesh(arrays, "ingested.raw_mesh", ingested.raw_mesh)
    meta["ingested"] = {"report": ingested.report,
                        "raw_is_mesh": ingested.raw_mesh is ingested.mesh,
                        "bodies": _put_bodies(arrays, "ingested.bodies", ingested.bodies)}
    _put_mesh(arrays, "prepared.mesh", prepared.mesh)
    meta["prepared"] = {"report": prepared.report,
                        "reference_is_mesh": prepared.reference is prepared.mesh,
                        "bodies": _put_bodies(arrays, "prepared.bodies", prepared.bodies)}
    if prepared.reference is not prepared.mesh:
        _put_mesh(arrays, "prepared.reference", prepared.reference)
    for f in dataclasses.fields(MedialAxis):
        arrays[f"medial.axis.{f.name}"] = getattr(medial.axis, f.name)
    if medial.surface is not None:
        _put_mesh(arrays, "medial.surface", medial.surface)
    meta["medial"] = {"report": medial.report, "artifacts": sorted(medial.artifacts),
                      "has_surface": medial.surface is not None}
    for name, data in medial.artifacts.items():
        arrays[f"medial.artifact.{name}"] = np.frombuffer(bytes(data), dtype=np.uint8)
    meta["ideal"] = {"report": analysis.ideal.report,
                     "primitives": [_put_dataclass(arrays, f"ideal.{k}", p)
                                    for k, p in enumerate(analysis.ideal.primitives)]}
    meta["decomposition"] = _put_decomposition(arrays, analysis.decomposition)
    meta["quad_layout"] = _put_layout(arrays, analysis.quad_layout)
    meta["ghost"] = _put_ghost(arrays, analysis.ghost, ingested)
    meta["proposal_fe"] = _put_proposal(arrays, analysis.proposal_fe)
    meta["fea_sizing"] = analysis.fea_sizing
    text = json.dumps(meta, default=_json_default, allow_nan=True)
    arrays["meta"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def analysis_from_bytes(data: bytes) -> Analysis:
    """Inverse of :func:`analysis_to_bytes`."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
        meta = json.loads(arrays["meta"].tobytes().decode("utf-8"))
    except (OSError, EOFError, KeyError, ValueError, UnicodeDecodeError,
            zipfile.BadZipFile) as exc:
        raise InvalidInput(f"not a stored analysis: {exc}", code=_CODE) from exc
    if meta.get("schema") != ANALYSIS_SCHEMA:
        raise InvalidInput(f"stored analysis schema {meta.get('schema')!r} is not "
                           f"{ANALYSIS_SCHEMA}", code=_CODE)
    try:
        ingested = _ingested(arrays, meta)
        return Analysis(ingested=ingested, prepared=_prepared(arrays, meta),
                        medial=_medial(arrays, meta), ideal=_ideal(arrays, meta),
                        decomposition=_decomposition(arrays, meta["decomposition"]),
                        stages=meta.get("stages", {}),
                        quad_layout=_layout(arrays, meta.get("quad_layout")),
                        ghost=_ghost(arrays, meta.get("ghost"), ingested),
                        proposal_fe=_proposal(arrays, meta.get("proposal_fe")),
                        fea_sizing=meta.get("fea_sizing"))
    except (KeyError, ValueError, TypeError) as exc:
        raise InvalidInput(f"stored analysis is incomplete: {exc}", code=_CODE) from exc


# -- writers ---------------------------------------------------------------------------

def _put_mesh(arrays: dict[str, np.ndarray], key: str, mesh: Mesh) -> None:
    arrays[f"{key}.vertices"] = mesh.vertices
    arrays[f"{key}.faces"] = mesh.faces


def _put_bodies(arrays: dict[str, np.ndarray], key: str, bodies: tuple[Body, ...]
                ) -> list[dict[str, Any]]:
    out = []
    for k, body in enumerate(bodies):
        arrays[f"{key}.{k}.outer"] = np.asarray(body.outer, dtype=np.int64)
        for j, cavity in enumerate(body.cavities):
            arrays[f"{key}.{k}.cavity.{j}"] = np.asarray(cavity, dtype=np.int64)
        out.append({"n_cavities": len(body.cavities), "volume_mm3": body.volume_mm3,
                    "intersects_other": body.intersects_other})
    return out


def _put_dataclass(arrays: dict[str, np.ndarray], key: str, value: Any) -> dict[str, Any]:
    """A frozen dataclass (an ideal primitive): arrays stored, the rest as JSON."""
    if not dataclasses.is_dataclass(value) or isinstance(value, type):
        raise TypeError(f"cannot store {type(value).__name__}: not a dataclass")
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(value):
        item = getattr(value, f.name)
        if isinstance(item, np.ndarray):
            arrays[f"{key}.{f.name}"] = item
            fields[f.name] = {"array": f"{key}.{f.name}"}
        else:
            fields[f.name] = {"value": item}
    return {"type": f"{type(value).__module__}:{type(value).__qualname__}", "fields": fields}


def _put_decomposition(arrays: dict[str, np.ndarray], decomposition: Any) -> dict[str, Any]:
    if decomposition is None:
        return {"present": False}
    to_bytes = getattr(decomposition, "to_npz_bytes", None)
    if to_bytes is None:
        raise TypeError(f"{type(decomposition).__name__} has no to_npz_bytes()")
    arrays["decomposition"] = np.frombuffer(bytes(to_bytes()), dtype=np.uint8)
    cls = type(decomposition)
    return {"present": True, "type": f"{cls.__module__}:{cls.__qualname__}"}


def _put_layout(arrays: dict[str, np.ndarray], layout: QuadLayout | None
                ) -> dict[str, Any] | None:
    if layout is None:
        return None
    for k, shell in enumerate(layout.shells):
        arrays[f"quad_layout.{k}.vertices"] = shell.vertices
        arrays[f"quad_layout.{k}.quads"] = shell.quads
    return {"n_shells": len(layout.shells), "quad_size_mm": layout.quad_size_mm}


def _put_ghost(arrays: dict[str, np.ndarray], ghost: Mesh | None,
               ingested: IngestResult) -> dict[str, Any] | None:
    if ghost is None:
        return None
    if ghost is ingested.raw_mesh:
        return {"is_raw_mesh": True}
    _put_mesh(arrays, "ghost", ghost)
    return {"is_raw_mesh": False}


def _put_proposal(arrays: dict[str, np.ndarray], proposal: ProposalFE | None
                  ) -> dict[str, Any] | None:
    if proposal is None:
        return None
    result = proposal.result
    arrays["proposal_fe.nodes"] = result.nodes
    arrays["proposal_fe.tets"] = result.tets
    arrays["proposal_fe.energy_density_mpa"] = result.energy_density_mpa
    return {"key": proposal.key.as_dict(), "surface_faces": proposal.surface_faces,
            "min_sicn": proposal.min_sicn, "strain_energy_J": list(result.strain_energy_J),
            "volume_mm3": result.volume_mm3, "report": result.report}


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | set | frozenset):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


# -- readers ---------------------------------------------------------------------------

def _mesh(arrays: dict[str, np.ndarray], key: str) -> Mesh:
    return Mesh(arrays[f"{key}.vertices"], arrays[f"{key}.faces"])


def _bodies(arrays: dict[str, np.ndarray], key: str, meta: list[dict[str, Any]]
            ) -> tuple[Body, ...]:
    return tuple(
        Body(outer=arrays[f"{key}.{k}.outer"],
             cavities=tuple(arrays[f"{key}.{k}.cavity.{j}"] for j in range(b["n_cavities"])),
             volume_mm3=float(b["volume_mm3"]), intersects_other=bool(b["intersects_other"]))
        for k, b in enumerate(meta))


def _ingested(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> IngestResult:
    m = meta["ingested"]
    mesh = _mesh(arrays, "ingested.mesh")
    return IngestResult(mesh=mesh,
                        raw_mesh=mesh if m["raw_is_mesh"] else _mesh(arrays, "ingested.raw_mesh"),
                        bodies=_bodies(arrays, "ingested.bodies", m["bodies"]),
                        report=m["report"])


def _prepared(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> PrepareResult:
    m = meta["prepared"]
    mesh = _mesh(arrays, "prepared.mesh")
    reference = mesh if m["reference_is_mesh"] else _mesh(arrays, "prepared.reference")
    return PrepareResult(mesh=mesh, bodies=_bodies(arrays, "prepared.bodies", m["bodies"]),
                         reference=reference, report=m["report"])


def _medial(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> MedialStage:
    m = meta["medial"]
    axis = MedialAxis(**{f.name: arrays[f"medial.axis.{f.name}"]
                         for f in dataclasses.fields(MedialAxis)})
    artifacts = {name: arrays[f"medial.artifact.{name}"].tobytes() for name in m["artifacts"]}
    surface = _mesh(arrays, "medial.surface") if m["has_surface"] else None
    return MedialStage(axis=axis, artifacts=artifacts, report=m["report"], surface=surface)


def _ideal(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> IdealGeometry:
    m = meta["ideal"]
    primitives = tuple(_dataclass(arrays, p) for p in m["primitives"])
    return IdealGeometry(primitives=primitives, report=m["report"])


def _dataclass(arrays: dict[str, np.ndarray], stored: dict[str, Any]) -> Any:
    cls = _trusted_class(stored["type"])
    values = {name: arrays[f["array"]] if "array" in f else f["value"]
              for name, f in stored["fields"].items()}
    for f in dataclasses.fields(cls):  # JSON turned tuples into lists
        if isinstance(values.get(f.name), list) and "tuple" in str(f.type):
            values[f.name] = _tuples(values[f.name])
    return cls(**values)


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _decomposition(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Any:
    if not meta.get("present"):
        return None
    cls = _trusted_class(meta["type"])
    return cls.from_npz_bytes(arrays["decomposition"].tobytes())


def _layout(arrays: dict[str, np.ndarray], meta: dict[str, Any] | None) -> QuadLayout | None:
    if meta is None:  # not built by polygonal, or stored before layouts were kept
        return None
    shells = tuple(QuadMesh(arrays[f"quad_layout.{k}.vertices"], arrays[f"quad_layout.{k}.quads"])
                   for k in range(int(meta["n_shells"])))
    return QuadLayout(shells, float(meta["quad_size_mm"]))


def _ghost(arrays: dict[str, np.ndarray], meta: dict[str, Any] | None,
           ingested: IngestResult) -> Mesh | None:
    if meta is None:  # stored before the ghost was kept
        return None
    return ingested.raw_mesh if meta["is_raw_mesh"] else _mesh(arrays, "ghost")


def _proposal(arrays: dict[str, np.ndarray], meta: dict[str, Any] | None
              ) -> ProposalFE | None:
    if meta is None:  # no load case, a failed check, or stored before it was kept
        return None
    key = meta["key"]
    result = StaticResult(
        strain_energy_J=tuple(float(e) for e in meta["strain_energy_J"]),
        volume_mm3=float(meta["volume_mm3"]), nodes=arrays["proposal_fe.nodes"],
        tets=arrays["proposal_fe.tets"],
        energy_density_mpa=arrays["proposal_fe.energy_density_mpa"], report=meta["report"])
    return ProposalFE(ProposalKey(float(key["element_size_mm"]), int(key["order"]),
                                  str(key["load_case_sha256"])),
                      result, int(meta["surface_faces"]),
                      None if meta["min_sicn"] is None else float(meta["min_sicn"]))


def _trusted_class(name: str) -> Any:
    module, _, qualname = name.partition(":")
    module = _MOVED_MODULES.get(module, module)
    if not module.startswith(_TRUSTED_PREFIXES):
        raise ValueError(f"refusing to rebuild {name}: not a pipeline class")
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj
