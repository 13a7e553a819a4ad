"""Typed errors. Users can cause `InputError`s; every one carries a stable `code`.

Every code the service answers with is an `ErrorCode`: the API's error bodies (``{code, message,
field}``), the ``error.code`` of a failed job, and the framework's own refusals. The OpenAPI
schema's ``code`` enum and the README's table (``tools/error_codes.py``) are generated from it.
The API maps an `InputError` to a 4xx body; the worker fails the job with the same code and
message. Everything else is a bug or an environment problem.
"""

from __future__ import annotations

import enum


class ErrorCode(enum.StrEnum):
    """Stable identifiers clients match on. Add a code here before raising it."""

    # The user's input (HTTP 422 at submit; or the job fails with it when found later)
    no_shape_found = "no_shape_found"
    invalid_image = "invalid_image"
    invalid_crop = "invalid_crop"
    image_too_large = "image_too_large"
    unsupported_format = "unsupported_format"
    mesh_too_large = "mesh_too_large"
    invalid_mesh = "invalid_mesh"
    invalid_rig = "invalid_rig"
    invalid_joints = "invalid_joints"
    invalid_mask = "invalid_mask"
    invalid_motion = "invalid_motion"
    motion_too_large = "motion_too_large"
    motion_unmappable = "motion_unmappable"
    prompt_empty = "prompt_empty"
    prompt_too_long = "prompt_too_long"
    prompt_invalid = "prompt_invalid"
    invalid_options = "invalid_options"
    job_too_costly = "job_too_costly"
    guidance_unavailable = "guidance_unavailable"
    model_unavailable = "model_unavailable"
    invalid_clip = "invalid_clip"
    duplicate_clip_name = "duplicate_clip_name"
    too_many_clips = "too_many_clips"
    # The request itself
    bad_request = "bad_request"
    malformed_body = "malformed_body"
    missing_upload = "missing_upload"
    empty_upload = "empty_upload"
    invalid_request = "invalid_request"
    invalid_cursor = "invalid_cursor"
    unauthorized = "unauthorized"
    invalid_api_key = "invalid_api_key"
    forbidden = "forbidden"
    not_found = "not_found"
    method_not_allowed = "method_not_allowed"
    not_acceptable = "not_acceptable"
    conflict = "conflict"
    idempotency_conflict = "idempotency_conflict"
    upload_too_large = "upload_too_large"
    unsupported_media_type = "unsupported_media_type"
    range_not_satisfiable = "range_not_satisfiable"
    rate_limited = "rate_limited"
    too_many_active_jobs = "too_many_active_jobs"
    request_timeout = "request_timeout"
    http_error = "http_error"
    # The service (an answer, or a job that failed for reasons not the user's)
    internal_error = "internal_error"
    service_unavailable = "service_unavailable"
    storage_full = "storage_full"
    stage_timeout = "stage_timeout"
    job_timeout = "job_timeout"
    worker_lost = "worker_lost"
    simulation_diverged = "simulation_diverged"
    export_failed = "export_failed"

    @property
    def description(self) -> str:
        return _DESCRIPTIONS[self]

    @property
    def kind(self) -> str:
        """``input``, ``request`` or ``service`` (the README table's grouping)."""
        return _KINDS[self]


_INPUT = "input"
_REQUEST = "request"
_SERVICE = "service"
_DESCRIPTIONS: dict[ErrorCode, str] = {
    ErrorCode.no_shape_found: "the drawing (or mask) has no shape to rig: blank, too faint or too small",
    ErrorCode.invalid_image: "an image cannot be decoded, is truncated, or is too small",
    ErrorCode.invalid_crop: "a crop leaves less than 16 × 16 pixels of the displayed image",
    ErrorCode.image_too_large: "an image has more pixels than the limit",
    ErrorCode.unsupported_format: "a file is not a format or glTF feature the pipeline reads",
    ErrorCode.mesh_too_large: "a mesh has more vertices or faces than the budget",
    ErrorCode.invalid_mesh: "a mesh cannot be parsed or has unusable geometry",
    ErrorCode.invalid_rig: "a mesh's skeleton or skin cannot be used",
    ErrorCode.invalid_joints: "corrected joints do not fit the job's rig or drawing (the message "
                              "names the joint)",
    ErrorCode.invalid_mask: "a corrected mask is not the drawing's size",
    ErrorCode.invalid_motion: "a motion capture (BVH) file is malformed: truncated, NaN, unknown channels, no frames",
    ErrorCode.motion_too_large: "a motion capture file has more bytes, joints or frames than the limit",
    ErrorCode.motion_unmappable: "a motion capture skeleton has no legs, arms or spine to map onto the rig",
    ErrorCode.prompt_empty: "the prompt is empty",
    ErrorCode.prompt_too_long: "the prompt is longer than the limit",
    ErrorCode.prompt_invalid: "the prompt contains control characters",
    ErrorCode.invalid_options: "the options are not valid JSON or break a rule (the message says which)",
    ErrorCode.job_too_costly: "the options need more worker time than the limit (fewer frames or iterations)",
    ErrorCode.guidance_unavailable: "MoSDS guidance was asked for but no model or GPU worker is available",
    ErrorCode.model_unavailable: "a model the request needs (prompt encoder, metric model) cannot be loaded",
    ErrorCode.invalid_clip: "a clip's name, frames, fps or root motion breaks a rule (`field` names it)",
    ErrorCode.duplicate_clip_name: "two clips have the same name (names are compared ignoring case)",
    ErrorCode.too_many_clips: "a job has more clips than the limit (10), or none",
    ErrorCode.bad_request: "the HTTP request is malformed",
    ErrorCode.malformed_body: "the multipart body cannot be parsed",
    ErrorCode.missing_upload: "neither `sketch` nor `mesh` was sent",
    ErrorCode.empty_upload: "an uploaded file is empty",
    ErrorCode.invalid_request: "a field, header or parameter is invalid (`field` names it)",
    ErrorCode.invalid_cursor: "the `cursor` is not one this API returned",
    ErrorCode.unauthorized: "no `Authorization: Bearer <key>` header",
    ErrorCode.invalid_api_key: "the API key is unknown or revoked",
    ErrorCode.forbidden: "the request is not allowed",
    ErrorCode.not_found: "no such job or artifact for this key, or no such route",
    ErrorCode.method_not_allowed: "the route does not take this HTTP method",
    ErrorCode.not_acceptable: "no representation matches the Accept header",
    ErrorCode.conflict: "the request conflicts with the resource's state",
    ErrorCode.idempotency_conflict: "the Idempotency-Key was used with a different request",
    ErrorCode.upload_too_large: "the request body is larger than the limit",
    ErrorCode.unsupported_media_type: "a file's content is not a format its field accepts",
    ErrorCode.range_not_satisfiable: "the Range lies outside the artifact",
    ErrorCode.rate_limited: "too many requests for this key (see Retry-After)",
    ErrorCode.too_many_active_jobs: "this key has as many queued and running jobs as allowed",
    ErrorCode.request_timeout: "the request's headers or body arrived too slowly",
    ErrorCode.http_error: "another HTTP-level refusal (the status says which)",
    ErrorCode.internal_error: "a fault of the service (logged; the message stays generic)",
    ErrorCode.service_unavailable: "the database or the queue is unreachable; retry later",
    ErrorCode.storage_full: "the artifact disk is full (HTTP 507 at submit); try again later",
    ErrorCode.stage_timeout: "a stage ran past its time limit",
    ErrorCode.job_timeout: "the job ran past its wall-clock budget",
    ErrorCode.worker_lost: "a stage stopped its worker (killed, out of memory) too many times",
    ErrorCode.simulation_diverged: "the optimisation or the simulation produced NaN or inf",
    ErrorCode.export_failed: "an artifact could not be written",
}
_KINDS: dict[ErrorCode, str] = {
    **{c: _INPUT for c in (ErrorCode.no_shape_found, ErrorCode.invalid_image, ErrorCode.invalid_crop,
                           ErrorCode.image_too_large,
                           ErrorCode.unsupported_format, ErrorCode.mesh_too_large, ErrorCode.invalid_mesh,
                           ErrorCode.invalid_rig, ErrorCode.invalid_joints, ErrorCode.invalid_mask,
                           ErrorCode.invalid_motion, ErrorCode.motion_too_large,
                           ErrorCode.motion_unmappable, ErrorCode.prompt_empty, ErrorCode.prompt_too_long,
                           ErrorCode.prompt_invalid, ErrorCode.invalid_options, ErrorCode.job_too_costly,
                           ErrorCode.guidance_unavailable, ErrorCode.model_unavailable,
                           ErrorCode.invalid_clip, ErrorCode.duplicate_clip_name,
                           ErrorCode.too_many_clips)},
    **{c: _SERVICE for c in (ErrorCode.internal_error, ErrorCode.service_unavailable,
                             ErrorCode.storage_full, ErrorCode.stage_timeout, ErrorCode.job_timeout,
                             ErrorCode.worker_lost,
                             ErrorCode.simulation_diverged, ErrorCode.export_failed)},
}
_KINDS.update({c: _REQUEST for c in ErrorCode if c not in _KINDS})


class PipelineError(Exception):
    """Base of every error the pipeline raises on purpose."""


class InputError(PipelineError):
    """Something the user sent cannot be processed; ``code`` is an `ErrorCode` (a string that is
    not one is a bug, refused here so it cannot reach a client unlisted)."""

    def __init__(self, code: ErrorCode | str, message: str, field: str | None = None):
        self.code = ErrorCode(code)
        super().__init__(f"{self.code}: {message}")
        self.message = message
        self.field = field

    def to_dict(self) -> dict:
        return {"code": self.code.value, "message": self.message, "field": self.field}


class ConfigError(PipelineError):
    """Options or settings are inconsistent (a programming or deployment mistake)."""


class UnknownBackendError(ConfigError):
    def __init__(self, kind: str, name: str, valid: list[str]):
        super().__init__(f"unknown {kind} backend {name!r}; valid: {', '.join(sorted(valid))}")
        self.name = name
        self.valid = sorted(valid)


class ShapeError(PipelineError):
    """A tensor reached a public function with the wrong shape."""


class SimulationDivergedError(PipelineError):
    """A simulation or optimisation produced NaN or inf."""


class ExportError(PipelineError):
    """An artifact could not be written."""


class Canceled(PipelineError):
    """Raised from a progress callback to stop a stage cooperatively."""


def check_shape(name: str, shape: tuple, expected: tuple) -> None:
    """Raise `ShapeError` unless ``shape`` matches ``expected`` (``None`` = any size there)."""
    if len(shape) != len(expected) or any(e is not None and s != e for s, e in zip(shape, expected)):
        raise ShapeError(f"{name}: expected shape {expected}, got {tuple(shape)}")
