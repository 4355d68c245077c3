"""``/v1/jobs/{id}/artifacts``: list and download a job's outputs."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse

from app.auth import PrincipalDep
from app.deps import RuntimeDep, load_job
from app.errors import ApiError
from app.schemas import ArtifactOut, job_out
from jobs.storage import UnsafeName

router = APIRouter(prefix="/v1/jobs/{job_id}/artifacts", tags=["artifacts"])


@router.get("", response_model=list[ArtifactOut])
def list_artifacts(job_id: str, request: Request, runtime: RuntimeDep, caller: PrincipalDep
                   ) -> list[ArtifactOut]:
    return job_out(request, load_job(runtime, job_id, caller.tenant)).artifacts


@router.get("/{name}", name="get_artifact", response_class=FileResponse,
            responses={200: {"content": {"application/octet-stream": {}}}})
def get_artifact(job_id: str, name: str, runtime: RuntimeDep, caller: PrincipalDep
                 ) -> FileResponse:
    """Stream one artifact with its media type (model/step, model/gltf-binary, ...)."""
    job = load_job(runtime, job_id, caller.tenant)
    artifact = next((a for a in job.artifacts if a.name == name), None)
    if artifact is None:
        raise ApiError(404, "artifact_not_found", f"Job {job_id} has no artifact {name!r}.")
    try:
        path = runtime.storage.local_path(job_id, "artifacts", name)
    except (FileNotFoundError, UnsafeName):
        raise ApiError(404, "artifact_not_found", f"Job {job_id} has no file {name!r}.") from None
    return FileResponse(path, media_type=artifact.media_type, filename=name,
                        headers={"X-Content-SHA256": artifact.sha256})
