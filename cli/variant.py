"""Work-directory state for variants: ``to2cad reconstruct`` keeps its analysis, ``to2cad
variant DIR`` (or ``reconstruct … --reuse DIR``) re-runs reconstruct → export → verify.

Layout of ``DIR/state/`` (written by ``reconstruct --out DIR``): ``analysis.npz``
(``pipeline.analysis``), ``params.json`` (the job's parameters, the model's
file name and SHA-256) and ``load_case.json`` when one was given. A service job
folder (``<TO2CAD_DATA_DIR>/jobs/<id>/``, with ``state/analysis.npz`` and
``inputs/``) works too; its parameters live in the ledger, so the defaults apply
there except for the flags given.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

STATE_DIR = "state"
ANALYSIS = "analysis.npz"
PARAMS = "params.json"
LOAD_CASE = "load_case.json"
#: parameters the stored analysis was computed with (a variant cannot change them)
ANALYSIS_FIELDS = ("units", "min_island_volume_fraction", "target_faces", "mat_method")
#: parameters a variant can change (``to2cad variant``'s options)
VARIANT_FIELDS = ("thickness_scale", "strategy", "fea_order", "fea_element_size_mm")


class StateError(Exception):
    """The directory holds no usable analysis, or the request does not fit it."""


class NoChange(StateError):
    """The variant asks for the parameters the stored run already has."""


def state_files(inputs: Any, params: dict[str, Any], state: bytes | None) -> dict[str, bytes]:
    """``state/…`` files to write next to a run's artifacts (none without a state)."""
    if state is None:
        return {}
    meta = {"params": params, "model_filename": inputs.model_filename,
            "model_sha256": hashlib.sha256(inputs.model).hexdigest()}
    files = {ANALYSIS: state, PARAMS: json.dumps(meta, indent=2).encode() + b"\n"}
    if inputs.load_case is not None:
        files[LOAD_CASE] = inputs.load_case
    return files


class StoredRun:
    """A directory's stored analysis, its parameters and the inputs a variant needs."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        state = folder / STATE_DIR
        if not (state / ANALYSIS).is_file():
            raise StateError(f"{folder} has no {STATE_DIR}/{ANALYSIS}: run `to2cad reconstruct "
                             f"IN --out {folder}` first (or give a job folder of the service)")
        self.analysis_bytes = (state / ANALYSIS).read_bytes()
        meta: dict[str, Any] = {}
        if (state / PARAMS).is_file():
            meta = json.loads((state / PARAMS).read_text())
        self.params: dict[str, Any] = dict(meta.get("params", {}))
        self.model_filename: str = meta.get("model_filename", "model.stl")
        self.model_sha256: str | None = meta.get("model_sha256")
        load_case = next((p for p in (state / LOAD_CASE, folder / "inputs" / LOAD_CASE)
                          if p.is_file()), None)
        self.load_case = load_case.read_bytes() if load_case is not None else None

    def variant_params(self, changes: dict[str, Any]) -> dict[str, Any]:
        """The stored parameters with ``changes``; refuses analysis fields that differ."""
        from jobs.params import JobParams

        stored = JobParams.model_validate(self.params).model_dump(mode="json")
        merged = {**stored, **changes}
        fixed = [k for k in ANALYSIS_FIELDS if k in changes and changes[k] != stored[k]]
        if fixed:
            raise StateError(f"{', '.join(fixed)} cannot change in a variant (the stored "
                             f"analysis in {self.folder} was computed with "
                             f"{', '.join(f'{k}={stored[k]}' for k in fixed)}); "
                             "run `to2cad reconstruct` without --reuse instead")
        if merged == stored:
            flags = [f"--{name.replace('_', '-')}" for name in VARIANT_FIELDS]
            raise NoChange(f"nothing to change: the run stored in {self.folder} already has "
                           f"{_listed(stored, VARIANT_FIELDS)}, so its outputs there are "
                           f"this variant's result; give {', '.join(flags[:-1])} or "
                           f"{flags[-1]} another value")
        return merged

    def check_model(self, model: bytes) -> None:
        if self.model_sha256 and hashlib.sha256(model).hexdigest() != self.model_sha256:
            raise StateError(f"the input is not the model whose analysis is stored in "
                             f"{self.folder}; run without --reuse")

    def job_inputs(self) -> Any:
        from pipeline.run import JobInputs

        return JobInputs(model=b"", model_filename=self.model_filename,
                         load_case=self.load_case)

    def state_files(self, params: dict[str, Any]) -> dict[str, bytes]:
        """The same analysis for a variant's output folder (so variants chain)."""
        meta = {"params": params, "model_filename": self.model_filename,
                "model_sha256": self.model_sha256}
        files = {ANALYSIS: self.analysis_bytes,
                 PARAMS: json.dumps(meta, indent=2).encode() + b"\n"}
        if self.load_case is not None:
            files[LOAD_CASE] = self.load_case
        return files


def _listed(params: dict[str, Any], names: tuple[str, ...]) -> str:
    return ", ".join(f"{name}={params[name]}" for name in names)
