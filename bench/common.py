"""Shared helpers of the benchmarks: a peak-RSS sampler, growth-exponent fits, table printing."""

from __future__ import annotations

import os
import resource
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "out"
_PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    """Current resident set size of this process (MiB)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * _PAGE / 2**20


def peak_rss_mb() -> float:
    """Peak RSS of this process so far (MiB; Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class Measurement:
    seconds: float = 0.0
    peak_mb: float = 0.0     # highest RSS sampled while the block ran
    start_mb: float = 0.0    # RSS when it started (imports, earlier allocations)


@contextmanager
def measure(interval: float = 0.01):
    """Time a block and sample its RSS every ``interval`` s from a thread (ru_maxrss only ever
    grows, so it cannot tell one block's peak from an earlier one's)."""
    m = Measurement()
    m.start_mb = m.peak_mb = rss_mb()
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            m.peak_mb = max(m.peak_mb, rss_mb())
            stop.wait(interval)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    t0 = time.perf_counter()
    try:
        yield m
    finally:
        m.seconds = time.perf_counter() - t0
        stop.set()
        thread.join()
        m.peak_mb = max(m.peak_mb, rss_mb())


def growth_exponent(sizes, seconds) -> float:
    """Least-squares slope of log(time) against log(size): t ∝ size^k."""
    x, y = np.log(np.asarray(sizes, float)), np.log(np.maximum(np.asarray(seconds, float), 1e-9))
    if len(x) < 2 or np.ptp(x) == 0:
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def print_table(header: list[str], rows: list[list], title: str = "") -> str:
    """Print (and return) a markdown table."""
    def fmt(v):
        if isinstance(v, float):
            return "—" if np.isnan(v) else (f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}")
        return str(v)
    lines = ([f"### {title}", ""] if title else []) + [
        "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    text = "\n".join(lines)
    print(text + "\n", flush=True)
    return text


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()}-core CPU ({cpu})"
