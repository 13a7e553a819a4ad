"""``/v1/jobs/{id}/artifacts/{name}``: downloads with ETag, Cache-Control and byte ranges."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Path, Request
from fastapi.responses import Response, StreamingResponse

from api.deps import OwnedJob
from api.errors import ApiError, not_found
from api.schemas import AUTH_ERRORS, error_responses
from store.artifacts import ARTIFACT_NAME, ArtifactNotFound

router = APIRouter(prefix="/v1/jobs", tags=["artifacts"])

_CHUNK = 256 * 1024
_RANGE = re.compile(r"^bytes=(\d*)-(\d*)$")
_MEDIA = {"model/gltf-binary": {"schema": {"type": "string", "format": "binary"}},
          "video/mp4": {"schema": {"type": "string", "format": "binary"}},
          "image/png": {"schema": {"type": "string", "format": "binary"}},
          "application/json": {"schema": {}},
          "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}


def parse_range(header: str | None, size: int) -> tuple[int, int] | None:
    """The inclusive byte span of a single ``Range: bytes=a-b`` header, None to send it all.

    Malformed or multi-part ranges are ignored (RFC 9110 allows it); an unsatisfiable one is 416.
    """
    if not header:
        return None
    match = _RANGE.match(header.strip())
    if match is None:
        return None
    first, last = match.groups()
    if not first and not last:
        return None
    if not first:  # suffix range: the last N bytes
        length = int(last)
        if length == 0:
            raise _unsatisfiable(header, size)
        return max(size - length, 0), size - 1
    start = int(first)
    end = min(int(last), size - 1) if last else size - 1
    if last and int(last) < start:
        return None
    if start >= size:
        raise _unsatisfiable(header, size)
    return start, end


def _unsatisfiable(header: str, size: int) -> ApiError:
    return ApiError(416, "range_not_satisfiable", f"{header[:60]} is outside the {size} bytes of "
                    "the file", field="Range", headers={"Content-Range": f"bytes */{size}"})


def _read_span(path, start: int, end: int):
    with open(path, "rb") as handle:
        handle.seek(start)
        remaining = end - start + 1
        while remaining > 0:
            chunk = handle.read(min(_CHUNK, remaining))
            if not chunk:
                return
            remaining -= len(chunk)
            yield chunk


@router.get(
    "/{job_id}/artifacts/{name}", summary="Download an artifact",
    response_class=Response,
    responses={200: {"description": "the file", "content": _MEDIA},
               206: {"description": "the requested byte range", "content": _MEDIA,
                     "headers": {"Content-Range": {"schema": {"type": "string"}}}},
               304: {"description": "not modified (If-None-Match matched the ETag)"},
               **error_responses(404, 416, 422, *AUTH_ERRORS)})
def download_artifact(
    job: OwnedJob, request: Request,
    name: Annotated[str, Path(pattern=ARTIFACT_NAME.pattern, max_length=57,
                              description="e.g. animation.glb, animation.bvh, preview.mp4, thumbnail.png, "
                                          "contact_sheet.png, report.json",
                              openapi_examples={"glb": {"value": "animation.glb"},
                                                "video": {"value": "preview.mp4"}})],
) -> Response:
    """`animation.glb` (model/gltf-binary), `preview.mp4` (video/mp4, byte ranges for seeking),
    PNG pictures and JSON reports. Finished jobs' files are immutable and cacheable by ETag."""
    row = next((a for a in job.artifacts if a.name == name), None)
    if row is None:
        raise not_found("artifact")
    store = request.app.state.store
    try:
        path = store.path(job.id, name)
        size = path.stat().st_size
    except (FileNotFoundError, ArtifactNotFound, ValueError):
        raise not_found("artifact") from None
    etag = f'"{row.checksum}"'
    headers = {"ETag": etag, "Accept-Ranges": "bytes", "X-Content-Type-Options": "nosniff",
               "Cache-Control": ("private, max-age=31536000, immutable" if job.is_terminal
                                 else "private, no-cache")}
    if etag in [t.strip() for t in request.headers.get("if-none-match", "").split(",")]:
        return Response(status_code=304, headers=headers)
    if_range = request.headers.get("if-range")
    span = parse_range(request.headers.get("range"), size) if if_range in (None, etag) else None
    if span is None:
        headers["Content-Length"] = str(size)
        return StreamingResponse(_read_span(path, 0, size - 1), media_type=row.media_type,
                                 headers=headers)
    start, end = span
    headers["Content-Range"] = f"bytes {start}-{end}/{size}"
    headers["Content-Length"] = str(end - start + 1)
    return StreamingResponse(_read_span(path, start, end), status_code=206,
                             media_type=row.media_type, headers=headers)
