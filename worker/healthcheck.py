"""Container health check: ``python -m worker.healthcheck`` (exit 0 healthy, 1 not).

``S2M_ROLE=api`` asks the local API's /healthz; ``S2M_ROLE=worker`` pings the Celery nodes and
wants an answer from one running in this container (node names end in ``@<hostname>``).
"""

from __future__ import annotations

import os
import socket
import sys
import urllib.request


def api_healthy(port: int) -> bool:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=5) as response:
            return response.status == 200
    except OSError:
        return False


def worker_healthy() -> bool:
    from worker.celery_app import app

    suffix = "@" + socket.gethostname()
    try:
        replies = app.control.ping(timeout=3.0)
    except Exception:
        return False
    return any(name.endswith(suffix) for reply in replies for name in reply)


def main() -> int:
    role = os.environ.get("S2M_ROLE", "api")
    healthy = worker_healthy() if role == "worker" else api_healthy(int(os.environ.get("S2M_PORT", "8000")))
    return 0 if healthy else 1


if __name__ == "__main__":
    sys.exit(main())
