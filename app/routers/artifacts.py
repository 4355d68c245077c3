"""``/v1/jobs/{id}/artifacts``: list and download a job's outputs."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, RedirectResponse, Response, StreamingResponse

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
            responses={200: {"content": {"application/octet-stream": {}}},
                       307: {"description": "S3 storage with presigned downloads: the "
                                            "artifact's presigned URL (Location)"},
                       503: {"description": "the object store is unreachable"}})
def get_artifact(job_id: str, name: str, runtime: RuntimeDep, caller: PrincipalDep
                 ) -> Response:
    """Stream one artifact with its media type (model/step, model/gltf-binary, ...), or
    redirect to a presigned URL of the object store (``TO2CAD_S3_PRESIGN_DOWNLOADS``)."""
    job = load_job(runtime, job_id, caller.tenant)
    artifact = next((a for a in job.artifacts if a.name == name), None)
    if artifact is None:
        raise ApiError(404, "artifact_not_found", f"Job {job_id} has no artifact {name!r}.")
    try:
        found = runtime.storage.download(job_id, "artifacts", name,
                                         media_type=artifact.media_type)
    except (FileNotFoundError, UnsafeName):
        raise ApiError(404, "artifact_not_found", f"Job {job_id} has no file {name!r}.") from None
    headers = {"X-Content-SHA256": artifact.sha256}
    if found.url is not None:
        return RedirectResponse(found.url, status_code=307, headers=headers)
    if found.path is not None:
        return FileResponse(found.path, media_type=artifact.media_type, filename=name,
                            headers=headers)
    assert found.chunks is not None
    headers["Content-Disposition"] = f'attachment; filename="{name}"'
    if found.size is not None:
        headers["Content-Length"] = str(found.size)
    return StreamingResponse(found.chunks, media_type=artifact.media_type, headers=headers)
