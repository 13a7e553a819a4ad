"""An open-loop HTTP/1.1 GET load generator: requests start on a fixed schedule, whatever the
server's latency, and each latency is counted from the request's *scheduled* start, so a server
that falls behind shows its queueing delay instead of slowing the load down (no coordinated
omission).

It speaks just enough HTTP/1.1 over keep-alive connections (asyncio streams, a few tens of
microseconds of CPU per request) to pace hundreds of requests a second from one Python process.

    python bench/loadgen.py --url http://127.0.0.1:8000/v1/jobs/ID --rate 200 --seconds 30 \\
        --header "Authorization: Bearer s2m_..."          # prints one JSON line

Arrivals are Poisson by default (``--arrivals uniform`` for a metronome).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import time
from urllib.parse import urlsplit


class Connection:
    """One keep-alive connection; `get` sends the prepared request and reads one response."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, host: str, port: int) -> "Connection":
        return cls(*await asyncio.open_connection(host, port))

    async def get(self, request: bytes) -> int:
        """Send ``request``; return the status code after reading the whole body."""
        self.writer.write(request)
        head = await self.reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        length = 0
        for line in head.split(b"\r\n")[1:]:
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value)
        if length:
            await self.reader.readexactly(length)
        return status

    def close(self) -> None:
        self.writer.close()


def schedule(rate: float, seconds: float, arrivals: str, seed: int = 0) -> list[float]:
    """Start offsets in seconds: ``rate × seconds`` of them, Poisson or evenly spaced."""
    count = int(rate * seconds)
    if arrivals == "uniform":
        return [i / rate for i in range(count)]
    rng, t, times = random.Random(seed), 0.0, []
    for _ in range(count):
        times.append(t)
        t += rng.expovariate(rate)
    return times


async def run(url: str, headers: dict[str, str], rate: float, seconds: float,
              arrivals: str = "poisson", connections: int = 64, timeout: float = 10.0,
              warmup: float = 0.0) -> dict:
    """Fire the schedule at ``url``; return latency percentiles (ms), achieved rate and errors
    of the ``seconds`` after a ``warmup`` at the same rate (connections, pools and caches of a
    fresh server fill up then; its latencies are not counted)."""
    parts = urlsplit(url)
    host, port = parts.hostname, parts.port or 80
    path = parts.path + (f"?{parts.query}" if parts.query else "")
    lines = [f"GET {path} HTTP/1.1", f"Host: {host}:{port}"] + [f"{k}: {v}" for k, v in headers.items()]
    request = ("\r\n".join(lines) + "\r\n\r\n").encode()

    idle: asyncio.Queue[Connection] = asyncio.Queue()
    for _ in range(connections):
        idle.put_nowait(await Connection.open(host, port))
    latencies: list[float] = []
    errors = {"status": 0, "io": 0}

    async def one(scheduled: float, counted: bool) -> None:
        connection = await idle.get()
        failed = None
        try:
            if await asyncio.wait_for(connection.get(request), timeout) != 200:
                failed = "status"
            idle.put_nowait(connection)
        except (OSError, asyncio.TimeoutError, asyncio.IncompleteReadError, ValueError):
            failed = "io"
            connection.close()
            idle.put_nowait(await Connection.open(host, port))
        if counted:
            latencies.append(time.perf_counter() - scheduled)
            if failed:
                errors[failed] += 1

    tasks = []
    start = time.perf_counter()
    for offset in schedule(rate, warmup + seconds, arrivals):
        delay = start + offset - time.perf_counter()
        if delay > 0:
            await asyncio.sleep(delay)
        tasks.append(asyncio.create_task(one(start + offset, counted=offset >= warmup)))
    await asyncio.gather(*tasks)
    elapsed = time.perf_counter() - start - warmup
    while not idle.empty():
        idle.get_nowait().close()
    latencies.sort()

    def pct(q: float) -> float:
        return 1000.0 * latencies[min(len(latencies) - 1, int(q * len(latencies)))]

    return {"requests": len(latencies), "achieved_rps": len(latencies) / elapsed,
            "p50_ms": pct(0.50), "p90_ms": pct(0.90), "p99_ms": pct(0.99),
            "max_ms": 1000.0 * latencies[-1], "errors": errors["status"] + errors["io"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", required=True)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--arrivals", choices=("poisson", "uniform"), default="poisson")
    parser.add_argument("--warmup", type=float, default=5.0, help="seconds not counted")
    parser.add_argument("--connections", type=int, default=64)
    parser.add_argument("--header", action="append", default=[], help='"Name: value"')
    args = parser.parse_args()
    headers = dict(h.split(":", 1) for h in args.header)
    headers = {k.strip(): v.strip() for k, v in headers.items()}
    try:
        from uvloop import run as run_loop  # the lighter event loop, when installed
    except ImportError:
        run_loop = asyncio.run
    print(json.dumps(run_loop(run(args.url, headers, args.rate, args.seconds, args.arrivals,
                                  args.connections, warmup=args.warmup))))


if __name__ == "__main__":
    main()
