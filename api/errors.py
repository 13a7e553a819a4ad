"""One error shape for every failure: ``{"code", "message", "field"}``.

Every exception that can escape a route is mapped here, so a client never sees a traceback, a
framework-specific body or a 500 for something it sent. `ApiError` is what the API itself raises;
`pipeline.errors.InputError` (raised by validation in the pipeline and the worker) becomes a 422.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar, cast

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import TimeoutError as RedisTimeoutError
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException

from pipeline.errors import ErrorCode, InputError

# The database or Redis down or saturated: answered 503 with Retry-After, not 500.
_UNAVAILABLE = (OperationalError, InterfaceError, PoolTimeoutError, RedisConnectionError,
                RedisTimeoutError)

log = logging.getLogger(__name__)
E = TypeVar("E", bound=Exception)

# Codes a framework HTTPException (routing, method checks) is reported under.
_STATUS_CODES: dict[int, ErrorCode] = {
    400: ErrorCode.bad_request,
    401: ErrorCode.unauthorized,
    403: ErrorCode.forbidden,
    404: ErrorCode.not_found,
    405: ErrorCode.method_not_allowed,
    406: ErrorCode.not_acceptable,
    409: ErrorCode.conflict,
    413: ErrorCode.upload_too_large,
    415: ErrorCode.unsupported_media_type,
    416: ErrorCode.range_not_satisfiable,
    422: ErrorCode.invalid_request,
    429: ErrorCode.rate_limited,
    503: ErrorCode.service_unavailable,
}


class ApiError(Exception):
    """An error answered as ``status`` with body ``{code, message, field}`` and optional headers."""

    def __init__(self, status: int, code: ErrorCode | str, message: str, field: str | None = None,
                 headers: dict[str, str] | None = None):
        self.code = ErrorCode(code)  # an unlisted code is a bug, refused before it reaches a client
        super().__init__(f"{status} {self.code}: {message}")
        self.status = status
        self.message = message
        self.field = field
        self.headers = headers or {}


def not_found(what: str = "job") -> ApiError:
    """The same answer for "does not exist" and "belongs to someone else", so ids do not leak."""
    return ApiError(404, "not_found", f"{what} not found")


def error_body(code: ErrorCode | str, message: str, field: str | None = None) -> dict:
    return {"code": ErrorCode(code).value, "message": message, "field": field}


def error_response(status: int, code: ErrorCode | str, message: str, field: str | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(error_body(code, message, field), status_code=status, headers=headers)


def _validation_field(loc: tuple) -> str | None:
    # FastAPI locations look like ("query", "limit") or ("header", "idempotency-key").
    parts = [str(p) for p in loc if p not in ("body", "query", "path", "header", "cookie")]
    return ".".join(parts) or None


async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
    return error_response(exc.status, exc.code, exc.message, exc.field, exc.headers)


async def _input_error(request: Request, exc: InputError) -> JSONResponse:
    return error_response(422, exc.code, exc.message, exc.field)


async def _request_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = exc.errors()
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    field = _validation_field(tuple(first.get("loc", ())))
    message = str(first.get("msg", "invalid request"))
    return error_response(422, "invalid_request", f"{field}: {message}" if field else message, field)


async def _http_exception(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    code = _STATUS_CODES.get(exc.status_code, ErrorCode.http_error)
    message = exc.detail if isinstance(exc.detail, str) else code.replace("_", " ")
    headers = dict(exc.headers) if exc.headers else None
    return error_response(exc.status_code, code, message, None, headers)


async def _dependency_down(request: Request, exc: Exception) -> JSONResponse:
    # The database or Redis is unreachable or saturated: a server-side condition worth a retry.
    log.warning("dependency unavailable on %s %s: %s", request.method, request.url.path, exc)
    return error_response(503, "service_unavailable", "a backing service is unavailable; try "
                          "again shortly", headers={"Retry-After": "5"})


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    # Reached only by server faults (a bug or a dead dependency): log it, keep the body generic.
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return error_response(500, "internal_error", "internal server error")


def _handle(app: FastAPI, exc_type: type[E], handler: Callable[[Request, E], Awaitable[JSONResponse]]) -> None:
    # Starlette types every handler as taking any Exception; it calls this one with ``exc_type``s only.
    app.add_exception_handler(exc_type, cast(Any, handler))


def install_error_handlers(app: FastAPI) -> None:
    _handle(app, ApiError, _api_error)
    _handle(app, InputError, _input_error)
    _handle(app, RequestValidationError, _request_validation)
    _handle(app, StarletteHTTPException, _http_exception)
    for exc_type in _UNAVAILABLE:
        app.add_exception_handler(exc_type, _dependency_down)
    app.add_exception_handler(Exception, _unexpected)
