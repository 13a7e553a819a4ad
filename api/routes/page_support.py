"""What the web page needs besides the job routes: the service's limits and option defaults (so
the page checks an upload before sending it and shows the real defaults), a job's own upload
(the card's thumbnail, and the file a retry sends again), and removing a finished job."""

from __future__ import annotations

import functools

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field

from api.deps import DatabaseDep, OwnedJob, SettingsDep
from api.errors import ApiError, not_found
from api.schemas import AUTH_ERRORS, error_responses
from pipeline.config import AnimateOptions
from store import repository

router = APIRouter(prefix="/v1", tags=["web page"])
# Outside /v1 (whose routes all need a key), like /healthz: a first visit has no key yet.
public_router = APIRouter(tags=["web page"])

DRAWING_TYPES = ["image/png", "image/jpeg", "image/webp", "image/heic", "image/heif"]
DRAWING_EXTENSIONS = ["png", "jpg", "jpeg", "webp", "heic", "heif"]
MESH_EXTENSIONS = ["glb", "gltf", "obj", "ply"]
# A mesh upload's media type by its stored suffix (the format sniffed at submit); a drawing is
# stored as ``upload.img`` and sniffed again here.
_MESH_MEDIA = {".glb": "model/gltf-binary", ".gltf": "model/gltf+json", ".obj": "model/obj",
               ".ply": "application/ply"}


class UploadLimits(BaseModel):
    max_upload_bytes: int = Field(description="the whole request body; larger is 413")
    max_prompt_chars: int
    max_image_pixels: int
    drawing_types: list[str] = Field(description="media types of drawings and masks")
    drawing_extensions: list[str]
    mesh_extensions: list[str]


class ServiceLimits(BaseModel):
    model_config = {"json_schema_extra": {"examples": [{
        "limits": {"max_upload_bytes": 26214400, "max_prompt_chars": 500,
                   "max_image_pixels": 40000000, "drawing_types": ["image/png", "image/jpeg"],
                   "drawing_extensions": ["png", "jpg"], "mesh_extensions": ["glb", "obj"]},
        "defaults": {"frames": 48, "fps": 24}}]}}

    limits: UploadLimits
    defaults: AnimateOptions = Field(description="the options a job gets when it names none")


@public_router.get("/limits", response_model=ServiceLimits, summary="Upload limits and option defaults",
            responses=error_responses(500))
def service_limits(settings: SettingsDep) -> ServiceLimits:
    """Public (no key): what a first visit's page checks an upload against before sending it."""
    limits = settings.input_limits()
    return ServiceLimits(
        limits=UploadLimits(max_upload_bytes=limits.max_upload_bytes,
                            max_prompt_chars=limits.max_prompt_chars,
                            max_image_pixels=limits.max_image_pixels, drawing_types=DRAWING_TYPES,
                            drawing_extensions=DRAWING_EXTENSIONS, mesh_extensions=MESH_EXTENSIONS),
        defaults=AnimateOptions())


@router.get("/jobs/{job_id}/input", summary="The drawing or mesh the job was submitted with",
            response_class=Response,
            responses={200: {"description": "the upload as it was received",
                             "content": {t: {"schema": {"type": "string", "format": "binary"}}
                                         for t in DRAWING_TYPES + ["model/gltf-binary"]}},
                       **error_responses(404, 422, *AUTH_ERRORS)})
def download_input(job: OwnedJob, request: Request) -> Response:
    uploads = sorted((request.app.state.store.job_dir(job.id) / "input").glob("upload.*"))
    if not uploads:
        raise not_found("input")
    upload = uploads[0]
    return _immutable_file(upload, _MESH_MEDIA.get(upload.suffix.lower()) or _sniff_image(upload))


@router.get("/jobs/{job_id}/input/mask", summary="The mask the job was submitted with",
            response_class=Response,
            responses={200: {"description": "the mask as it was received (PNG, JPEG, WebP or HEIC)",
                             "content": {t: {"schema": {"type": "string", "format": "binary"}}
                                         for t in DRAWING_TYPES}},
                       **error_responses(404, 422, *AUTH_ERRORS)})
def download_input_mask(job: OwnedJob, request: Request) -> Response:
    mask = request.app.state.store.job_dir(job.id) / "input" / "mask.img"
    if not mask.is_file():
        raise not_found("mask")
    return _immutable_file(mask, _sniff_image(mask))


def _immutable_file(path, media_type: str) -> Response:
    return FileResponse(path, media_type=media_type, headers={
        "Cache-Control": "private, max-age=31536000, immutable", "X-Content-Type-Options": "nosniff"})


def _sniff_image(path) -> str:
    """The media type of a stored drawing or mask by its first bytes (both are kept as ``.img``)."""
    with open(path, "rb") as handle:
        head = handle.read(12)
    if head.startswith(b"\x89PNG"):
        return "image/png"
    if head.startswith(b"\xff\xd8"):
        return "image/jpeg"
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "image/webp"
    return "image/heic" if head[4:8] == b"ftyp" else "application/octet-stream"


@router.delete("/jobs/{job_id}/record", status_code=204, response_class=Response,
               summary="Remove a finished job: its row and its files",
               responses={204: {"description": "removed"}, **error_responses(404, 409, 422, *AUTH_ERRORS)})
async def remove_job(job: OwnedJob, request: Request, db: DatabaseDep) -> Response:
    """Only a finished (succeeded, failed or canceled) job; cancel a queued or running one first
    (`DELETE /v1/jobs/{id}`), otherwise 409 `conflict`."""
    if not job.is_terminal:
        raise ApiError(409, "conflict", f"the job is {job.status}; cancel it before removing it")
    await db.session(functools.partial(repository.delete_job, job_id=job.id))
    # Rows first: a reader never sees a row without its files.
    await run_in_threadpool(request.app.state.store.delete, job.id)
    return Response(status_code=204)
