"""HTTP API benchmark: job reads under a fixed request rate, 2 MB uploads, SSE delivery latency.

Starts its own PostgreSQL database (on the local server), Redis server and `sketch2motion serve`
process, then measures from other processes:

1. ``GET /v1/jobs/{id}`` at a fixed arrival rate (default 200/s for 30 s after a 5 s warm-up),
   from `bench/loadgen.py`: Poisson arrivals, open loop, latency counted from each request's
   scheduled start, so a slow server cannot hide queueing delay. Two jobs are read: a running
   one with stage history (what polling clients mostly see) and a queued one (its queue position
   is one more count). The per-key rate limiter stays on (with a limit the run cannot reach), so
   its Redis call is part of every request. (wrk's per-connection ``delay()`` pacing is not used:
   it keeps the connections in step, so "200/s" arrives as bursts of all connections at once.)
2. ``POST /v1/jobs`` with a 2 MB PNG drawing (sequential), p50 / p99.
3. SSE: the time from committing a progress write to the job row until that event reaches an
   open ``/v1/jobs/{id}/events`` stream.

    .venv/bin/python bench/api.py [--rate 200] [--seconds 30] [--uploads 40] [--sse 40] [--workers 1]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import secrets
import shutil
import signal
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

from tools.processes import free_port, wait_for_port  # noqa: E402

PG_ADMIN_URL = os.environ.get("S2M_BENCH_PG_ADMIN", "postgresql://postgres@127.0.0.1:5432/test")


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
        wait_for_port(self.redis_port, timeout=60.0)
        self.port = free_port()
        env = {**os.environ, "S2M_DATABASE_URL": self.database_url,
               "S2M_BROKER_URL": f"redis://127.0.0.1:{self.redis_port}/0",
               "S2M_ARTIFACT_ROOT": str(self.tmp / "artifacts"), "S2M_QUEUE_PREFIX": "bench.",
               "S2M_RATE_LIMIT_READS_PER_MINUTE": str(10**9),
               "S2M_RATE_LIMIT_WRITES_PER_MINUTE": str(10**9),
               "S2M_MAX_ACTIVE_JOBS": "0", "S2M_EVENTS_POLL_S": "0.1"}
        os.environ.update({k: v for k, v in env.items() if k.startswith("S2M_")})
        self.server = subprocess.Popen(
            [sys.executable, "-c", "from pipeline.cli import main; main()", "serve", "--port",
             str(self.port), "--workers", str(workers), "--log-level", "warning"],
            cwd=REPO, env=env)
        wait_for_port(self.port, timeout=60.0)
        from store import repository
        from store.db import session_scope

        with session_scope(self.database_url) as session:
            _, self.token = repository.create_api_key(session, name="bench")
        self.base_url = f"http://127.0.0.1:{self.port}"

    @property
    def headers(self) -> dict:
        return {"Authorization": f"Bearer {self.token}"}

    def close(self) -> None:
        import psycopg

        from store.db import dispose_engines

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


def server_cpu_seconds(service: Service) -> float:
    import psutil

    root = psutil.Process(service.server.pid)
    return sum(sum(p.cpu_times()[:2]) for p in [root, *root.children(recursive=True)])


def reads(service: Service, job_id: str, rate: float, seconds: float, warmup: float = 5.0) -> dict:
    """``GET /v1/jobs/{id}`` from `bench/loadgen.py` in its own process: Poisson arrivals at
    ``rate``, open loop, latency from each request's scheduled start; plus the API's CPU time
    per request."""
    before = server_cpu_seconds(service)
    out = subprocess.run(
        [sys.executable, str(REPO / "bench" / "loadgen.py"), "--url",
         f"{service.base_url}/v1/jobs/{job_id}", "--rate", str(rate), "--seconds", str(seconds),
         "--warmup", str(warmup), "--header", f"Authorization: Bearer {service.token}"],
        capture_output=True, text=True, check=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    result["server_cpu_ms"] = 1000 * (server_cpu_seconds(service) - before) / (rate * (seconds + warmup))
    return result


def running_job(service: Service, png: bytes) -> str:
    """A job in the middle of its pipeline, as polling clients mostly see one: running, its
    first stage done, the second in progress."""
    from store import repository
    from store.db import session_scope
    from store.models import StageOutcome

    job_id = create_job(service, png)
    with session_scope(service.database_url) as session:
        repository.acquire_lease(session, job_id=job_id, token="bench", seconds=3600)
        done = repository.start_stage(session, job_id=job_id, stage="init", worker_host="bench",
                                      task_id=None, progress=0.0, token="bench")
        repository.finish_stage(session, run_id=done.id, outcome=StageOutcome.succeeded)
        repository.start_stage(session, job_id=job_id, stage="optimize", worker_host="bench",
                               task_id=None, progress=0.3, token="bench")
        repository.write_progress(session, job_id=job_id, token="bench", progress=0.4,
                                  message="optimize: iteration 40/100", lease_seconds=3600)
    return job_id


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
    from store import repository
    from store.db import session_scope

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

        running = reads(service, running_job(service, drawing_png()), args.rate, args.seconds)
        queued = reads(service, create_job(service, drawing_png()), args.rate, args.seconds)
        ups = uploads(service, args.uploads)
        sse = sse_latency(service, create_job(service, drawing_png()), args.sse)
    finally:
        service.close()
    print(f"\nmachine: {os.cpu_count()}-core CPU, uvicorn workers: {args.workers}, "
          "PostgreSQL + Redis on localhost\n")
    print("| measurement | n | p50 ms | p99 ms | max ms | other |")
    print("| --- | ---: | ---: | ---: | ---: | --- |")
    for label, r in (("running", running), ("queued", queued)):
        print(f"| GET /v1/jobs/{{id}} ({label} job) at {args.rate:.0f}/s for {args.seconds:.0f} s | "
              f"{r['requests']} | {r['p50_ms']:.1f} | {r['p99_ms']:.1f} | {r['max_ms']:.1f} | "
              f"achieved {r['achieved_rps']:.0f}/s, errors {r['errors']}, API CPU "
              f"{r['server_cpu_ms']:.2f} ms/request |")
    print(f"| POST /v1/jobs, {ups['bytes'] / 1e6:.1f} MB PNG | {ups['uploads']} | {ups['p50_ms']:.1f} | "
          f"{ups['p99_ms']:.1f} | {ups['max_ms']:.1f} | sequential |")
    print(f"| SSE: progress commit → event at client | {sse['delivered']}/{sse['writes']} | "
          f"{sse['p50_ms']:.1f} | {sse['p99_ms']:.1f} | {sse['max_ms']:.1f} | poll 0.1 s |")


if __name__ == "__main__":
    main()
