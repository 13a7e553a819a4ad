"""Job uploads: a streaming multipart reader with a hard size limit.

The request body is never buffered whole: parts are written chunk by chunk into a private
temporary directory, and the request is refused with 413 the moment the running total passes the
limit. Each file part keeps its first bytes (`UploadedFile.head`) for sniffing; what the files
contain is checked by `pipeline.io.inputs` (see `api.submit.check_form`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import ClientDisconnect, Request

from api.errors import ApiError
from pipeline.io.inputs import SNIFF_BYTES
from pipeline.io.limits import InputLimits

if TYPE_CHECKING:
    from python_multipart.multipart import MultipartCallbacks

FILE_FIELDS = ("sketch", "mesh", "mask", "joints", "motion")
TEXT_FIELDS = ("prompt", "options", "from_job", "clips")


@dataclass
class UploadedFile:
    field: str
    filename: str
    path: Path
    size: int = 0
    sha256: str = ""
    head: bytes = b""
    format: str | None = None


@dataclass
class JobForm:
    """The parsed multipart body of ``POST /v1/jobs``."""

    files: dict[str, UploadedFile] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)
    total_bytes: int = 0


# ----------------------------------------------------------------------------------------------
# Streaming multipart reader


class _FormCollector:
    """python-multipart callbacks that write file parts to disk and keep text parts in memory."""

    def __init__(self, tmpdir: Path, limits: InputLimits):
        self.tmpdir = tmpdir
        self.limits = limits
        self.form = JobForm()
        self._header_name = b""
        self._header_value = b""
        self._disposition = b""
        self._name: str | None = None
        self._file: UploadedFile | None = None
        self._handle: BinaryIO | None = None
        self._hash: hashlib._Hash | None = None
        self._text = bytearray()
        self.error: ApiError | None = None

    # python-multipart swallows nothing: an exception raised in a callback aborts `write`.
    def on_part_begin(self) -> None:
        self._disposition, self._name, self._file, self._text = b"", None, None, bytearray()

    def on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._header_name += data[start:end]

    def on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._header_value += data[start:end]

    def on_header_end(self) -> None:
        if self._header_name.strip().lower() == b"content-disposition":
            self._disposition = self._header_value
        self._header_name, self._header_value = b"", b""

    def on_headers_finished(self) -> None:
        _, params = parse_options_header(self._disposition)
        name = params.get(b"name", b"").decode("utf-8", "replace")
        if name not in FILE_FIELDS and name not in TEXT_FIELDS:
            raise ApiError(422, "invalid_request", f"unknown form field {name!r}; expected one of "
                           f"{', '.join(FILE_FIELDS + TEXT_FIELDS)}", field=name or None)
        if name in self.form.files or name in self.form.texts:
            raise ApiError(422, "invalid_request", f"form field {name!r} given twice", field=name)
        self._name = name
        if name in FILE_FIELDS:
            filename = params.get(b"filename", b"").decode("utf-8", "replace")
            # The user's file name is kept for display only; the path on disk is ours.
            self._file = UploadedFile(name, filename[:200], self.tmpdir / f"{name}.upload")
            self._handle = open(self._file.path, "wb")
            self._hash = hashlib.sha256()

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        chunk = data[start:end]
        if self._file is None:
            if len(self._text) + len(chunk) > self.limits.max_text_bytes:
                raise ApiError(422, "invalid_request", f"form field {self._name!r} is longer than "
                               f"{self.limits.max_text_bytes} bytes", field=self._name)
            self._text.extend(chunk)
            return
        if len(self._file.head) < SNIFF_BYTES:
            self._file.head += chunk[: SNIFF_BYTES - len(self._file.head)]
        self._file.size += len(chunk)
        assert self._hash is not None and self._handle is not None  # opened with the file part
        self._hash.update(chunk)
        self._handle.write(chunk)

    def on_part_end(self) -> None:
        if self._file is not None:
            assert self._hash is not None and self._handle is not None and self._name is not None
            self._handle.close()
            self._handle = None
            self._file.sha256 = self._hash.hexdigest()
            self.form.files[self._name] = self._file
        elif self._name is not None:
            try:
                self.form.texts[self._name] = self._text.decode("utf-8")
            except UnicodeDecodeError:
                raise ApiError(422, "invalid_request", f"form field {self._name!r} is not UTF-8",
                               field=self._name) from None

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()

    def callbacks(self) -> MultipartCallbacks:
        return {"on_part_begin": self.on_part_begin, "on_header_field": self.on_header_field,
                "on_header_value": self.on_header_value, "on_header_end": self.on_header_end,
                "on_headers_finished": self.on_headers_finished, "on_part_data": self.on_part_data,
                "on_part_end": self.on_part_end}


def too_large(limit: int) -> ApiError:
    return ApiError(413, "upload_too_large", f"the request body is larger than {limit} bytes")


async def read_job_form(request: Request, tmpdir: Path, limits: InputLimits) -> JobForm:
    """Stream a ``multipart/form-data`` body into ``tmpdir``; 413 as soon as it passes the limit."""
    content_type = request.headers.get("content-type", "")
    media_type, params = parse_options_header(content_type)
    if media_type != b"multipart/form-data":
        raise ApiError(415, "unsupported_media_type", "the body must be multipart/form-data")
    boundary = params.get(b"boundary")
    if not boundary:
        raise ApiError(400, "malformed_body", "multipart body without a boundary")
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limits.max_upload_bytes:
        raise too_large(limits.max_upload_bytes)

    collector = _FormCollector(tmpdir, limits)
    parser = MultipartParser(boundary, collector.callbacks())
    received = 0
    try:
        async for chunk in request.stream():
            received += len(chunk)
            if received > limits.max_upload_bytes:
                raise too_large(limits.max_upload_bytes)
            parser.write(chunk)
        parser.finalize()
    except FormParserError:
        raise ApiError(400, "malformed_body", "the multipart body could not be parsed") from None
    except ClientDisconnect:
        raise ApiError(400, "malformed_body", "the client disconnected during the upload") from None
    finally:
        collector.close()
    collector.form.total_bytes = received
    return collector.form
