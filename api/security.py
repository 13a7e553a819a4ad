"""Browser-facing protection headers, on every response.

The web page keeps the API key in ``localStorage``, so an injected script or a page framing ours
could read it or click for the user. The Content-Security-Policy allows scripts only from this
origin plus the page's own inline import map and ``onerror`` handler, by their sha256 (computed
from ``index.html`` when the app starts, so editing the page cannot silently break it); images and
video may come from ``blob:`` URLs (previews of local files and downloaded artifacts). Framing is
refused twice: ``frame-ancestors 'none'`` and ``X-Frame-Options: DENY`` for older browsers.
FastAPI's ``/docs`` page loads Swagger UI from a CDN with an inline script, so it gets every
header but the policy.
"""

from __future__ import annotations

import base64
import hashlib
import html
import re
from pathlib import Path

_INLINE_SCRIPT = re.compile(r"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", re.S | re.I)
_HANDLER_ATTRIBUTE = re.compile(r"\son[a-z]+=\"([^\"]*)\"", re.I)


def _source_hash(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def content_security_policy(index_html: Path | None) -> str:
    """The policy for the API and its web page (``index_html`` gives the inline script hashes)."""
    scripts, handlers = [], []
    if index_html is not None and index_html.is_file():
        page = index_html.read_text(encoding="utf-8")
        scripts = [_source_hash(body) for body in _INLINE_SCRIPT.findall(page)]
        handlers = [_source_hash(html.unescape(body)) for body in _HANDLER_ATTRIBUTE.findall(page)]
    script_src = ["'self'", *scripts] + (["'unsafe-hashes'", *handlers] if handlers else [])
    directives = {
        "default-src": ["'self'"],
        "script-src": script_src,
        "style-src": ["'self'"],
        "img-src": ["'self'", "data:", "blob:"],
        "media-src": ["'self'", "blob:"],
        "connect-src": ["'self'", "blob:", "data:"],
        "worker-src": ["'self'", "blob:"],
        "object-src": ["'none'"],
        "base-uri": ["'none'"],
        "form-action": ["'self'"],
        "frame-ancestors": ["'none'"],
    }
    return "; ".join(f"{name} {' '.join(values)}" for name, values in directives.items())


class SecurityHeadersMiddleware:
    """Pure ASGI middleware adding the headers to every HTTP response (streams included)."""

    def __init__(self, app, *, csp: str, without_csp: tuple[str, ...] = ("/docs",)):
        self.app = app
        self.common = [(b"x-frame-options", b"DENY"), (b"x-content-type-options", b"nosniff"),
                       (b"referrer-policy", b"no-referrer")]
        self.policy = (b"content-security-policy", csp.encode())
        self.without_csp = without_csp

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = self.common
        if not scope.get("path", "").startswith(self.without_csp):
            headers = [self.policy, *self.common]

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                present = {name.lower() for name, _ in message.get("headers", [])}
                extra = [(n, v) for n, v in headers if n not in present]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        await self.app(scope, receive, send_with_headers)
