"""HTTP API benchmark: job reads under a fixed request rate, 2 MB uploads, SSE delivery latency.

Starts its own PostgreSQL database (on the local server), Redis server and `sketch2motion serve`
process, then measures from this (separate) process:

1. ``GET /v1/jobs/{id}`` at a fixed arrival rate (default 200/s for 30 s), open loop: latency is
   counted from each request's scheduled start, so a slow server cannot hide queueing delay.
2. ``POST /v1/jobs`` with a 2 MB PNG drawing (sequential), p50 / p99.
   wrk (``apt-get install wrk``) is used when present: the Python client cannot send 200/s here.
3. SSE: the time from committing a progress write to the job row until that event reaches an
   open ``/v1/jobs/{id}/events`` stream.

    .venv/bin/python bench/api.py [--rate 200] [--seconds 30] [--uploads 40] [--sse 40]
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
PG_ADMIN_URL = os.environ.get("S2M_BENCH_PG_ADMIN", "postgresql://postgres@127.0.0.1:5432/test")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for_port(port: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError(f"port {port} did not open")


def percentiles(values: list[float]) -> tuple[float, float, float]:
    arr = np.asarray(values) * 1000.0
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99)), float(arr.max())


def noise_png(target_bytes: int) -> bytes:
    """A PNG of about ``target_bytes`` (noise does not compress), with a dark blob to rig."""
    from PIL import Image, ImageDraw

    def make(side: int) -> bytes:
        pixels = np.random.default_rng(0).integers(0, 256, (side, side, 3), dtype=np.uint8)
        image = Image.fromarray(pixels)
        ImageDraw.Draw(image).ellipse([side * 0.3, side * 0.4, side * 0.7, side * 0.6], fill=(30, 30, 30))
        buffer = io.BytesIO()
        image.save(buffer, "PNG", compress_level=1)
        return buffer.getvalue()

    side = int((target_bytes / 3) ** 0.5)
    first = make(side)
    return make(int(side * (target_bytes / len(first)) ** 0.5))


class Service:
    """A private database, Redis and API server for the run."""

    def __init__(self, workers: int):
        import psycopg

        self.tmp = Path(tempfile.mkdtemp(prefix="s2m-bench-"))
        self.db_name = f"s2m_bench_{secrets.token_hex(4)}"
        with psycopg.connect(PG_ADMIN_URL, autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{self.db_name}"')
        base = PG_ADMIN_URL.rsplit("/", 1)[0].replace("postgresql://", "postgresql+psycopg://", 1)
        self.database_url = f"{base}/{self.db_name}"
        self.redis_port = free_port()
        self.redis = subprocess.Popen(
            ["redis-server", "--port", str(self.redis_port), "--save", "", "--appendonly", "no",
             "--dir", str(self.tmp)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for_port(self.redis_port)
        self.port = free_port()
        env = {**os.environ, "S2M_DATABASE_URL": self.database_url,
               "S2M_BROKER_URL": f"redis://127.0.0.1:{self.redis_port}/0",
               "S2M_ARTIFACT_ROOT": str(self.tmp / "artifacts"), "S2M_QUEUE_PREFIX": "bench.",
               "S2M_RATE_LIMIT_READS_PER_MINUTE": "0", "S2M_RATE_LIMIT_WRITES_PER_MINUTE": "0",
               "S2M_MAX_ACTIVE_JOBS": "0", "S2M_EVENTS_POLL_S": "0.1"}
        os.environ.update({k: v for k, v in env.items() if k.startswith("S2M_")})
        self.server = subprocess.Popen(
            [sys.executable, "-c", "from pipeline.cli import main; main()", "serve", "--port",
             str(self.port), "--workers", str(workers), "--log-level", "warning"],
            cwd=REPO, env=env)
        wait_for_port(self.port)
        from worker import repository
        from worker.db import session_scope

        with session_scope(self.database_url) as session:
            _, self.token = repository.create_api_key(session, name="bench")
        self.base_url = f"http://127.0.0.1:{self.port}"

    @property
    def headers(self) -> dict:
        return {"Authorization": f"Bearer {self.token}"}

    def close(self) -> None:
        import psycopg

        from worker.db import dispose_engines

        for proc in (self.server, self.redis):
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=30)
        dispose_engines()
        with psycopg.connect(PG_ADMIN_URL, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{self.db_name}" WITH (FORCE)')
        shutil.rmtree(self.tmp, ignore_errors=True)


def create_job(service: Service, png: bytes) -> str:
    response = httpx.post(f"{service.base_url}/v1/jobs", headers=service.headers, timeout=60,
                          files={"sketch": ("d.png", png, "image/png")},
                          data={"prompt": "a dog running happily"})
    response.raise_for_status()
    return response.json()["id"]


async def fixed_rate_reads(service: Service, job_id: str, rate: float, seconds: float) -> dict:
    limits = httpx.Limits(max_connections=64, max_keepalive_connections=64)
    latencies: list[float] = []
    errors = 0
    async with httpx.AsyncClient(base_url=service.base_url, headers=service.headers,
                                 limits=limits, timeout=10) as client:
        async def one(scheduled: float) -> None:
            nonlocal errors
            try:
                response = await client.get(f"/v1/jobs/{job_id}")
                if response.status_code != 200:
                    errors += 1
            except httpx.HTTPError:
                errors += 1
            latencies.append(time.perf_counter() - scheduled)

        start = time.perf_counter()
        tasks = []
        for i in range(int(rate * seconds)):
            scheduled = start + i / rate
            delay = scheduled - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            tasks.append(asyncio.create_task(one(scheduled)))
        await asyncio.gather(*tasks)
        elapsed = time.perf_counter() - start
    p50, p99, worst = percentiles(latencies)
    return {"requests": len(latencies), "achieved_rps": len(latencies) / elapsed, "p50_ms": p50,
            "p99_ms": p99, "max_ms": worst, "errors": errors}


_WRK_SCRIPT = """
wrk.method = "GET"
wrk.headers["Authorization"] = "Bearer %(token)s"
function delay() return %(delay_ms)d end
done = function(summary, latency, requests)
  local e = summary.errors
  io.write(string.format("WRK %%d %%d %%d %%d %%d %%d\\n", summary.requests,
    latency:percentile(50), latency:percentile(99), latency.max,
    e.connect + e.read + e.write + e.timeout + e.status, summary.duration))
end
"""


def wrk_reads(service: Service, job_id: str, rate: float, seconds: float,
              connections: int = 40, calibrate: bool = True) -> dict:
    """The same load from wrk (C, Debian package), paced per connection by a Lua delay().

    Each connection waits `delay` after each answer, so it sends 1 / (delay + latency) per
    second; a 5 s calibration run measures the latency to subtract. The achieved rate is
    reported.
    """
    latency_ms = 3.0
    if calibrate:
        latency_ms = wrk_reads(service, job_id, rate, 5, connections, calibrate=False)["p50_ms"]
    delay_ms = max(int(1000 * connections / rate - latency_ms), 0)
    script = service.tmp / "reads.lua"
    script.write_text(_WRK_SCRIPT % {"token": service.token, "delay_ms": delay_ms})
    out = subprocess.run(["wrk", "-t2", f"-c{connections}", f"-d{int(seconds)}s", "--latency",
                          "-s", str(script), f"{service.base_url}/v1/jobs/{job_id}"],
                         capture_output=True, text=True, check=True).stdout
    line = next(l for l in out.splitlines() if l.startswith("WRK "))
    requests, p50, p99, worst, errors, duration = map(int, line.split()[1:])
    return {"requests": requests, "achieved_rps": requests / (duration / 1e6),
            "p50_ms": p50 / 1000, "p99_ms": p99 / 1000, "max_ms": worst / 1000, "errors": errors}


def uploads(service: Service, count: int) -> dict:
    png = noise_png(2 * 1024 * 1024)
    times = []
    with httpx.Client(base_url=service.base_url, headers=service.headers, timeout=60) as client:
        for i in range(count):
            start = time.perf_counter()
            response = client.post("/v1/jobs", files={"sketch": ("d.png", png, "image/png")},
                                   data={"prompt": f"a dog running happily {i}"})
            times.append(time.perf_counter() - start)
            assert response.status_code == 202, response.text
    p50, p99, worst = percentiles(times)
    return {"uploads": count, "bytes": len(png), "p50_ms": p50, "p99_ms": p99, "max_ms": worst}


def sse_latency(service: Service, job_id: str, writes: int) -> dict:
    from worker import repository
    from worker.db import session_scope

    url = service.database_url
    with session_scope(url) as session:
        repository.acquire_lease(session, job_id=job_id, token="bench", seconds=600)
        repository.start_stage(session, job_id=job_id, stage="optimize", worker_host="bench",
                               task_id=None, progress=0.0, token="bench")
    received: dict[float, float] = {}
    ready = threading.Event()

    def listen() -> None:
        with httpx.Client(base_url=service.base_url, headers=service.headers, timeout=120) as client:
            with client.stream("GET", f"/v1/jobs/{job_id}/events") as stream:
                buffer = ""
                for chunk in stream.iter_text():
                    ready.set()
                    buffer += chunk
                    while "\n\n" in buffer:
                        block, buffer = buffer.split("\n\n", 1)
                        for line in block.splitlines():
                            if line.startswith("data: "):
                                data = json.loads(line[6:])
                                received.setdefault(data["progress"], time.perf_counter())
                        if "event: status" in block:
                            return

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    ready.wait(10)
    time.sleep(0.3)
    written: dict[float, float] = {}
    for i in range(1, writes + 1):
        fraction = round(i / (writes + 1), 4)
        with session_scope(url) as session:
            repository.write_progress(session, job_id=job_id, token="bench", progress=fraction,
                                      message=f"step {i}", lease_seconds=600)
        written[fraction] = time.perf_counter()  # after the commit
        time.sleep(0.25 + 0.1 * np.random.default_rng(i).random())
    with session_scope(url) as session:
        repository.mark_succeeded(session, job_id=job_id)
    listener.join(30)
    delays = [received[f] - t for f, t in written.items() if f in received]
    p50, p99, worst = percentiles(delays)
    return {"writes": writes, "delivered": len(delays), "p50_ms": p50, "p99_ms": p99, "max_ms": worst}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--uploads", type=int, default=40)
    parser.add_argument("--sse", type=int, default=40)
    parser.add_argument("--workers", type=int, default=1, help="uvicorn processes")
    args = parser.parse_args()
    service = Service(args.workers)
    try:
        from tests.api.conftest import drawing_png

        job_id = create_job(service, drawing_png())
        if shutil.which("wrk"):
            reads, client = wrk_reads(service, job_id, args.rate, args.seconds), "wrk"
        else:  # the Python client is CPU-bound near 100 requests/s here: numbers are a floor
            reads = asyncio.run(fixed_rate_reads(service, job_id, args.rate, args.seconds))
            client = "httpx (open loop)"
        ups = uploads(service, args.uploads)
        sse = sse_latency(service, create_job(service, drawing_png()), args.sse)
    finally:
        service.close()
    print(f"\nmachine: {os.cpu_count()}-core CPU, uvicorn workers: {args.workers}, "
          "PostgreSQL + Redis on localhost\n")
    print("| measurement | n | p50 ms | p99 ms | max ms | other |")
    print("| --- | ---: | ---: | ---: | ---: | --- |")
    print(f"| GET /v1/jobs/{{id}} at {args.rate:.0f}/s for {args.seconds:.0f} s | {reads['requests']} | "
          f"{reads['p50_ms']:.1f} | {reads['p99_ms']:.1f} | {reads['max_ms']:.1f} | "
          f"{client}: achieved {reads['achieved_rps']:.0f}/s, errors {reads['errors']} |")
    print(f"| POST /v1/jobs, {ups['bytes'] / 1e6:.1f} MB PNG | {ups['uploads']} | {ups['p50_ms']:.1f} | "
          f"{ups['p99_ms']:.1f} | {ups['max_ms']:.1f} | sequential |")
    print(f"| SSE: progress commit → event at client | {sse['delivered']}/{sse['writes']} | "
          f"{sse['p50_ms']:.1f} | {sse['p99_ms']:.1f} | {sse['max_ms']:.1f} | poll 0.1 s |")


if __name__ == "__main__":
    main()
