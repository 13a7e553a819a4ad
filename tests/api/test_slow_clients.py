"""Slow clients against a real `sketch2motion serve`: connections that trickle their headers or
go silent inside a body are cut off after the configured timeouts, while other clients are served
as usual the whole time."""

from __future__ import annotations

import os
import secrets
import socket
import subprocess
import threading
import time

import httpx
import pytest

from tests.api.conftest import REPO, free_port, key_maker, wait_for_port
from api.cli import stop_process
from tests.api.test_live import CLI

pytestmark = [pytest.mark.slow, pytest.mark.services]
HEADER_TIMEOUT_S, BODY_TIMEOUT_S = 1.0, 2.0


@pytest.fixture(scope="module")
def server(settings, tmp_path_factory):
    log = tmp_path_factory.mktemp("slow-clients") / "server.log"
    port = free_port()
    env = {**os.environ, "S2M_DATABASE_URL": settings.database_url,
           "S2M_BROKER_URL": settings.broker_url, "S2M_ARTIFACT_ROOT": str(settings.artifact_root),
           "S2M_QUEUE_PREFIX": f"slow{secrets.token_hex(3)}.",
           "S2M_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S), "S2M_BODY_TIMEOUT_S": str(BODY_TIMEOUT_S)}
    process = subprocess.Popen([*CLI, "serve", "--host", "127.0.0.1", "--port", str(port),
                                "--log-level", "warning"], cwd=REPO, env=env,
                               stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    try:
        wait_for_port(port, timeout=60, proc=process)
        yield port
    finally:
        stop_process(process)


class SlowConnection(threading.Thread):
    """Sends ``head`` then one byte of ``trickle`` every ``interval`` s; records when the server
    closed the connection and what it answered."""

    def __init__(self, port: int, head: bytes, trickle: bytes = b"", interval: float = 0.25):
        super().__init__(daemon=True)
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=30)
        self.head, self.trickle, self.interval = head, trickle, interval
        self.opened = time.monotonic()
        self.closed_after: float | None = None
        self.answer = b""

    def run(self) -> None:
        try:
            self.sock.sendall(self.head)
            self.sock.settimeout(self.interval)
            position = 0
            while True:
                try:
                    data = self.sock.recv(4096)
                    if not data:
                        break
                    self.answer += data
                except socket.timeout:
                    if position < len(self.trickle):
                        self.sock.sendall(self.trickle[position:position + 1])
                        position += 1
        except OSError:
            pass
        self.closed_after = time.monotonic() - self.opened
        self.sock.close()


def test_slow_clients_are_cut_off_while_others_are_served(server, settings):
    token = key_maker(settings, "slow")().token
    slow_headers = [SlowConnection(server, b"GET /healthz HTTP/1.1\r\n",
                                   trickle=b"X-Padding: " + b"a" * 200 + b"\r\n\r\n") for _ in range(20)]
    silent_before_any_byte = [SlowConnection(server, b"") for _ in range(5)]
    body_head = (f"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n"
                 "Content-Type: multipart/form-data; boundary=b\r\nContent-Length: 100000\r\n\r\n"
                 "--b\r\n").encode()
    silent_bodies = [SlowConnection(server, body_head) for _ in range(5)]
    # A body that keeps trickling (a byte every 0.5 s, under the silence limit) is not cut off.
    trickling_body = SlowConnection(server, body_head, trickle=b"x" * 100, interval=0.5)
    everyone = slow_headers + silent_before_any_byte + silent_bodies + [trickling_body]
    for connection in everyone:
        connection.start()
    latencies = []
    with httpx.Client(base_url=f"http://127.0.0.1:{server}", timeout=5) as client:
        deadline = time.monotonic() + BODY_TIMEOUT_S + 2.5
        while time.monotonic() < deadline:
            t0 = time.monotonic()
            assert client.get("/healthz").json() == {"status": "ok"}
            latencies.append(time.monotonic() - t0)
            time.sleep(0.05)
    for connection in slow_headers + silent_before_any_byte + silent_bodies:
        connection.join(10)
    assert len(latencies) > 30 and max(latencies) < 0.5, (len(latencies), max(latencies))
    for connection in slow_headers + silent_before_any_byte:
        assert connection.closed_after is not None
        assert HEADER_TIMEOUT_S - 0.2 < connection.closed_after < HEADER_TIMEOUT_S + 1.5
        assert connection.answer.startswith(b"HTTP/1.1 408 ")
        assert b'"code":"request_timeout"' in connection.answer
    for connection in silent_bodies:
        assert connection.closed_after is not None
        assert BODY_TIMEOUT_S - 0.2 < connection.closed_after < BODY_TIMEOUT_S + 1.5
    assert trickling_body.is_alive()  # still sending, still open after more than the silence limit
    trickling_body.sock.close()
