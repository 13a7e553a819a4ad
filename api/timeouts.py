"""Read timeouts for slow clients, as a uvicorn HTTP protocol (``http="api.timeouts:..."``).

uvicorn waits for a request's headers and body for as long as the client keeps the connection
open, so a few thousand connections that trickle bytes (or send nothing) hold the server's sockets
for ever. `SlowClientProtocol` closes a connection whose request line and headers are not complete
``header_timeout_s`` after its first byte (or after the connection opened), and one whose body
goes silent for ``body_timeout_s``. Other connections are not affected: each has its own timers
on the event loop. The values come from the API settings (``S2M_HEADER_TIMEOUT_S``,
``S2M_BODY_TIMEOUT_S``), read when the protocol class is first used in a process.
"""

from __future__ import annotations

import asyncio
import functools

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

_REQUEST_TIMEOUT = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\n"
                    b"connection: close\r\ncontent-length: %d\r\n\r\n%s")


@functools.lru_cache(maxsize=1)
def _configured() -> tuple[float, float]:
    from api.config import get_api_settings

    settings = get_api_settings()
    return settings.header_timeout_s, settings.body_timeout_s


def _timeout_body(what: str) -> bytes:
    return (b'{"code":"request_timeout","message":"the request\'s %s arrived too slowly",'
            b'"field":null}' % what.encode())


class SlowClientProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a header deadline and a body-silence timeout."""

    header_timeout_s: float | None = None  # None: from the settings
    body_timeout_s: float | None = None

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        header_s, body_s = _configured()
        self._header_s = self.header_timeout_s if self.header_timeout_s is not None else header_s
        self._body_s = self.body_timeout_s if self.body_timeout_s is not None else body_s
        self._read_timer: asyncio.TimerHandle | None = None

    # --- timers -------------------------------------------------------------------------------

    def _arm(self, seconds: float, handler) -> None:
        self._disarm()
        if seconds > 0:
            self._read_timer = self.loop.call_later(seconds, handler)

    def _disarm(self) -> None:
        if self._read_timer is not None:
            self._read_timer.cancel()
            self._read_timer = None

    def _headers_too_slow(self) -> None:
        self._read_timer = None
        if self.transport.is_closing():
            return
        self.logger.info("closing a connection whose request headers took over %.0f s", self._header_s)
        body = _timeout_body("headers")
        self.transport.write(_REQUEST_TIMEOUT % (len(body), body))
        self.transport.close()

    def _body_too_slow(self) -> None:
        self._read_timer = None
        if self.transport.is_closing():
            return
        if self.flow.read_paused:  # we stopped reading (the app is behind), not the client
            self._arm(self._body_s, self._body_too_slow)
            return
        self.logger.info("closing a connection whose request body was silent for %.0f s", self._body_s)
        if self.cycle is not None and not self.cycle.response_started:
            body = _timeout_body("body")
            self.transport.write(_REQUEST_TIMEOUT % (len(body), body))
        # The app sees `http.disconnect` from its next receive() and stops reading.
        self.transport.close()

    # --- protocol and parser callbacks ----------------------------------------------------------

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._arm(self._header_s, self._headers_too_slow)

    def connection_lost(self, exc) -> None:
        self._disarm()
        super().connection_lost(exc)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        # A keep-alive connection's next request gets a fresh header deadline.
        if self._read_timer is None:
            self._arm(self._header_s, self._headers_too_slow)

    def on_headers_complete(self) -> None:
        self._disarm()
        super().on_headers_complete()
        if self.cycle is not None and self.cycle.more_body and self.parser is not None:
            self._arm(self._body_s, self._body_too_slow)

    def on_body(self, body: bytes) -> None:
        super().on_body(body)
        self._arm(self._body_s, self._body_too_slow)

    def on_message_complete(self) -> None:
        self._disarm()
        super().on_message_complete()
