"""The preview's validity and budget: a structural glTF check of preview.glb.

The check is pygltflib's parse plus the structural rules of glTF 2.0 a viewer
relies on (asset version, every node/mesh/accessor/bufferView index in range,
buffer views inside the binary chunk, every node named, node names unique).
"""

from __future__ import annotations

from typing import Any

from pipeline.progress import reraise_if_host
from pipeline.tolerances import GLB_MAX_BYTES

__all__ = ["glb_report"]


def glb_report(glb: bytes, *, max_bytes: int = GLB_MAX_BYTES) -> dict[str, Any]:
    """{valid, bytes, within_budget, nodes, errors} for GLB bytes (never raises for bad GLB)."""
    errors: list[str] = []
    nodes: list[str] = []
    try:
        import pygltflib

        gltf = pygltflib.GLTF2.load_from_bytes(bytes(glb))
    except Exception as exc:  # unparseable bytes are a finding, not a failure
        reraise_if_host(exc)
        return {"valid": False, "bytes": len(glb), "within_budget": len(glb) <= max_bytes,
                "nodes": [], "errors": [f"not parseable as GLB: {exc}"]}
    if gltf.asset is None or str(gltf.asset.version) != "2.0":
        errors.append("asset.version is not 2.0")
    blob = gltf.binary_blob() or b""
    for k, view in enumerate(gltf.bufferViews):
        if view.buffer != 0 or (view.byteOffset or 0) + view.byteLength > len(blob):
            errors.append(f"bufferView {k} lies outside the binary chunk")
    for k, acc in enumerate(gltf.accessors):
        if acc.bufferView is not None and acc.bufferView >= len(gltf.bufferViews):
            errors.append(f"accessor {k} refers to a missing bufferView")
    for k, node in enumerate(gltf.nodes):
        if node.mesh is not None and node.mesh >= len(gltf.meshes):
            errors.append(f"node {k} refers to a missing mesh")
        if node.mesh is not None and not node.name:
            errors.append(f"node {k} has no name")
        if node.name:
            nodes.append(node.name)
    for m, mesh in enumerate(gltf.meshes):
        for prim in mesh.primitives:
            refs = [prim.indices, *vars(prim.attributes).values()]
            if any(isinstance(r, int) and r >= len(gltf.accessors) for r in refs):
                errors.append(f"mesh {m} refers to a missing accessor")
    if len(set(nodes)) != len(nodes):
        errors.append("node names are not unique")
    return {"valid": not errors, "bytes": len(glb), "within_budget": len(glb) <= max_bytes,
            "nodes": nodes, "errors": errors}
