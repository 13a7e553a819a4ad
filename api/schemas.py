"""Request and response bodies of the HTTP API, with the examples shown at ``/docs``.

The database rows (store.models) never leave the API: routes turn them into these models.
"""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from pipeline.config import AnimateOptions
from pipeline.errors import ErrorCode

JobStatusName = Literal["queued", "running", "succeeded", "failed", "canceled"]
_JOB_ID = "0b9a2c3e-5d1f-4f6a-9c1e-2a7f3d4b5c6d"


class ErrorBody(BaseModel):
    """Every error answer: a stable machine code, a readable message, the offending field."""

    code: ErrorCode = Field(description="stable identifier clients can match on (README: error codes)")
    message: str
    field: str | None = Field(None, description="request field at fault, when there is one")


def _error(code: str, message: str, field: str | None = None) -> dict:
    return {"value": {"code": code, "message": message, "field": field}}


ERROR_EXAMPLES: dict[int, dict[str, dict]] = {
    400: {"malformed_body": _error("malformed_body", "the multipart body could not be parsed")},
    401: {"unauthorized": _error("unauthorized", "send `Authorization: Bearer <api key>`"),
          "invalid_api_key": _error("invalid_api_key", "the API key is unknown or revoked")},
    404: {"not_found": _error("not_found", "job not found")},
    409: {"idempotency_conflict": _error(
        "idempotency_conflict", "Idempotency-Key 'k1' was used with a different request body",
        "Idempotency-Key"),
          "conflict": _error("conflict", f"job {_JOB_ID} is running; only a succeeded job can be "
                             "remixed or corrected", "from_job")},
    413: {"upload_too_large": _error("upload_too_large",
                                     "the request body is larger than 26214400 bytes")},
    415: {"unsupported_media_type": _error(
        "unsupported_media_type", "the sketch file looks like GLB; accepted: png, jpeg, webp",
        "sketch")},
    416: {"range_not_satisfiable": _error("range_not_satisfiable",
                                          "bytes=900000- is outside the 48213 bytes of preview.mp4")},
    422: {
        "invalid_options": _error("invalid_options", "frames: Input should be less than or equal "
                                  "to 240", "options.frames"),
        "prompt_empty": _error("prompt_empty", "the prompt is empty; describe the motion, e.g. "
                               "'a dog running happily'", "prompt"),
        "image_too_large": _error("image_too_large", "the sketch image has 20000×20000 pixels; at "
                                  "most 40000000 pixels are allowed", "sketch"),
        "mesh_too_large": _error("mesh_too_large", "the mesh has 250000 vertices and 500000 "
                                 "faces; the budget is 200000 vertices and 400000 faces", "mesh"),
        "unsupported_format": _error("unsupported_format", "buffers[0] points at 'scene.bin'; only embedded "
                               "data is accepted (use GLB or data: URIs)", "mesh"),
        "invalid_request": _error("invalid_request", "limit: Input should be less than or equal "
                                  "to 100", "limit"),
        "job_too_costly": _error("job_too_costly", "these options need about 820 s of worker time; "
                                 "the limit is 600 s (use fewer frames or iterations, or a smaller "
                                 "render size or supersample)", "options"),
    },
    429: {"rate_limited": _error("rate_limited", "more than 60 write requests in 60 s; retry in "
                                 "12 s"),
          "too_many_active_jobs": _error("too_many_active_jobs", "this key already has 4 active "
                                         "jobs (limit 4); wait for one to finish or cancel one")},
    500: {"internal_error": _error("internal_error", "internal server error")},
    503: {"service_unavailable": _error("service_unavailable", "the job queue is unreachable; "
                                        "try again shortly"),
          "guidance_unavailable": _error("guidance_unavailable", "MoSDS guidance needs a GPU worker "
                                         "and none is running; submit with guidance.backend "
                                         "\"none\" or try again later", "options.guidance.backend")},
    507: {"storage_full": _error("storage_full", "the artifact disk is full (1048576 bytes free; "
                                 "268435456 are kept free); try again later")},
}

_ERROR_DESCRIPTIONS = {
    400: "Malformed request body", 401: "Missing, unknown or revoked API key",
    404: "No such job for this key", 409: "Idempotency-Key reused with a different body, or "
    "`from_job` names a job that has not succeeded",
    413: "Upload larger than the limit", 415: "File content is not an accepted format",
    416: "Range outside the file", 422: "Invalid input",
    429: "Rate limit or active-job limit reached (see Retry-After)",
    500: "Server fault", 503: "A dependency (database, Redis, a GPU worker) is unavailable",
    507: "The artifact disk is full (see Retry-After)",
}


def error_responses(*statuses: int) -> dict:
    """OpenAPI ``responses`` entries for these error statuses, with examples."""
    out = {}
    for status in statuses:
        entry = {"model": ErrorBody, "description": _ERROR_DESCRIPTIONS[status],
                 "content": {"application/json": {"examples": ERROR_EXAMPLES[status]}}}
        if status in (429, 503, 507):
            entry["headers"] = {"Retry-After": {"description": "seconds to wait",
                                                "schema": {"type": "string"}}}
        out[status] = entry
    return out


AUTH_ERRORS = (401, 429, 503, 500)


class JobError(BaseModel):
    code: ErrorCode
    message: str


class ArtifactOut(BaseModel):
    name: str
    size: int
    media_type: str
    checksum: str = Field(description="sha256 hex of the bytes; also the ETag")
    url: str


class StageTiming(BaseModel):
    stage: str
    attempt: int
    outcome: str
    seconds: float | None = Field(None, description="null while the stage runs")


class StageProgress(BaseModel):
    """One stage of the pipeline (all of them, in order) and how far this job is through it."""

    stage: str
    label: str = Field(description="what the web page calls the stage")
    state: Literal["pending", "running", "done", "failed", "canceled"]
    fraction: float = Field(ge=0.0, le=1.0, description="of this stage's own work")


class JobLinks(BaseModel):
    self: str
    events: str
    artifacts: dict[str, str] = Field(default_factory=dict,
                                      description="artifact name → download URL")


class Interpretation(BaseModel):
    text: str = Field(description="the motion program read from the prompt, e.g. "
                                  "'walk forward, then jump + left hand: wave'")
    main_action: str = Field(description="the prompt's single-action class")
    main_verb: str = Field("", description="the program's main action, the library verb of the mention "
                                           "the single-action class goes by (class 'idle', verb 'sit')")
    unused_words: list[str] = Field(default_factory=list, description="words no rule read")
    understood: bool = Field(description="false when the word rules read no motion (the sentence "
                                         "model then picks the action when the job runs)")


class ClipOut(BaseModel):
    """One clip of the job: one named animation in animation.glb."""

    name: str
    prompt: str
    frames: int = Field(description="the clip's frames (its own or the job's options.frames)")
    fps: int
    root_motion: Literal["travel", "in_place"]


class JobOut(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": _JOB_ID, "status": "running", "stage": "optimize", "progress": 0.42,
        "message": "optimize: iteration 63/150", "queue_position": None,
        "prompt": "a dog running happily", "input_kind": "sketch",
        "options": {"frames": 48}, "attempts": 1,
        "created_at": "2026-12-14T05:00:00Z", "started_at": "2026-12-14T05:00:01Z",
        "finished_at": None, "timings": {"init": 3.1},
        "stages": [{"stage": "init", "attempt": 1, "outcome": "succeeded", "seconds": 3.1},
                   {"stage": "optimize", "attempt": 1, "outcome": "running", "seconds": None}],
        "error": None,
        "artifacts": [{"name": "rig.glb", "size": 182344, "media_type": "model/gltf-binary",
                       "checksum": "5f2b…", "url": f"/v1/jobs/{_JOB_ID}/artifacts/rig.glb"}],
        "links": {"self": f"/v1/jobs/{_JOB_ID}", "events": f"/v1/jobs/{_JOB_ID}/events",
                  "artifacts": {"rig.glb": f"/v1/jobs/{_JOB_ID}/artifacts/rig.glb"}},
    }]})

    id: uuid.UUID
    status: JobStatusName
    stage: str | None = Field(None, description="the stage running now (or the last one)")
    progress: float = Field(ge=0.0, le=1.0)
    message: str
    queue_position: int | None = Field(None, description="1 = next to start; null unless queued")
    prompt: str
    input_kind: Literal["sketch", "mesh"]
    mode: Literal["new", "remix", "correction"] = Field(
        "new", description="new: an upload; remix: another job's rig with a new motion (no "
                           "rigging); correction: another job's drawing rigged from a corrected "
                           "mask or joints")
    from_job: uuid.UUID | None = Field(None, description="the job a remix or correction was made from")
    options: AnimateOptions = Field(description="the effective options (defaults filled in)")
    attempts: int
    created_at: dt.datetime
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None
    timings: dict[str, float] = Field(default_factory=dict,
                                      description="seconds of each finished stage")
    stages: list[StageTiming] = Field(default_factory=list, description="every attempt, oldest first")
    stage_progress: list[StageProgress] = Field(
        default_factory=list, description="every stage of the pipeline in order, with its state")
    error: JobError | None = None
    artifacts: list[ArtifactOut] = Field(default_factory=list)
    links: JobLinks
    interpretation: Interpretation | None = Field(None, description="what the prompt was read as "
                                                  "(report.json has what was performed)")
    clips: list[ClipOut] = Field(default_factory=list, description="the job's clips in order "
                                 "(one clip named 'animation' for a job with a single prompt)")


class JobList(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "data": [], "next_cursor": "MjAyNi0xMi0xNFQwNTowMDowMFp8MGI5YTJjM2U"}]})

    data: list[JobOut]
    next_cursor: str | None = Field(None, description="pass as `cursor` for the next page")


class CheckResult(BaseModel):
    ok: bool
    detail: str = ""
    free_bytes: int | None = Field(None, description="storage check: free bytes on the artifact disk")


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "status": "ready", "checks": {"database": {"ok": True, "detail": ""},
                                      "broker": {"ok": True, "detail": ""},
                                      "storage": {"ok": True, "detail": "", "free_bytes": 52428800000}}}]})

    status: Literal["ready", "not_ready"]
    checks: dict[str, CheckResult]


# The multipart body of POST /v1/jobs, written out by hand because the route reads the stream
# itself (to enforce the size limit while receiving).
CREATE_JOB_BODY = {
    "required": True,
    "content": {"multipart/form-data": {
        "schema": {
            "type": "object",
            "properties": {
                "sketch": {"type": "string", "format": "binary",
                           "description": "a drawing: PNG, JPEG or WebP (send this or `mesh`)"},
                "mesh": {"type": "string", "format": "binary",
                         "description": "a mesh, rigged or not: GLB, glTF (embedded data), OBJ or PLY"},
                "mask": {"type": "string", "format": "binary",
                         "description": "optional foreground mask of the drawing (white = inside)"},
                "motion": {"type": "string", "format": "binary",
                           "description": "optional BVH motion capture clip retargeted onto the rig "
                                          "instead of motion from the prompt (frames default to "
                                          "the clip's length); with `clips`, the motion of the "
                                          "clip whose source is \"bvh\""},
                "prompt": {"type": "string", "minLength": 1, "maxLength": 500,
                           "description": "the motion, e.g. 'a dog running happily' (optional "
                                          "with `motion`)"},
                "options": {"type": "string", "description": "JSON object of AnimateOptions, "
                            "e.g. {\"frames\": 48, \"fps\": 24} (with `from_job`: left out, "
                            "the source job's)"},
                "from_job": {"type": "string", "format": "uuid",
                             "description": "remix or correct one of this key's succeeded jobs "
                                            "(send no `sketch`/`mesh`)"},
                "joints": {"type": "string", "format": "binary",
                           "description": "with `from_job`: its joints.json with moved `pixel`s "
                                          "(and changed labels, sides or parents)"},
            },
        },
        "encoding": {"sketch": {"contentType": "image/png, image/jpeg, image/webp"},
                     "mask": {"contentType": "image/png, image/jpeg, image/webp"},
                     "joints": {"contentType": "application/json"},
                     "motion": {"contentType": "application/octet-stream, text/plain"},
                     "mesh": {"contentType": "model/gltf-binary, model/gltf+json, model/obj, "
                              "application/ply, application/octet-stream"}},
        "examples": {"remix": {"summary": "another motion for a finished job's rig", "value": {
            "from_job": _JOB_ID, "prompt": "a dog jumping"}},
            "drawing": {"summary": "a drawing and a prompt", "value": {
            "sketch": "(binary PNG)", "prompt": "a dog running happily",
            "options": "{\"frames\": 48, \"fps\": 24, \"render\": {\"size\": 256}}"}},
            "mesh": {"summary": "a rigged GLB", "value": {
                "mesh": "(binary GLB)", "prompt": "a bird flapping its wings"}}},
    }},
}
