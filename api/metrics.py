"""Prometheus metrics of one app: its own registry (no process-wide globals), so two apps in one
process (tests) never share counters.

* ``s2m_http_requests_total{method,route,status}`` and ``s2m_http_request_duration_seconds``:
  counted by an ASGI middleware, labelled with the route *template* (``/v1/jobs/{job_id}``), so
  ids never explode the label space.
* ``s2m_jobs{status}``, ``s2m_queue_depth{queue}`` and ``s2m_stage_duration_seconds{stage}``:
  read from the job store and the broker when Prometheus scrapes (they describe the whole
  service, not this process), through callables the app provides.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import GaugeMetricFamily, HistogramMetricFamily

log = logging.getLogger(__name__)

STAGE_BUCKETS = (1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0)


class ServiceCollector:
    """Scrape-time gauges of jobs, queues and stage durations."""

    def __init__(self, jobs_by_status: Callable[[], dict[str, int]],
                 queue_depths: Callable[[], dict[str, int]],
                 stage_durations: Callable[[], dict[str, list[float]]]):
        self.jobs_by_status = jobs_by_status
        self.queue_depths = queue_depths
        self.stage_durations = stage_durations

    def _safe(self, read: Callable, what: str) -> dict:
        try:
            return read()
        except Exception:  # a scrape must not fail because the database or Redis blinked
            log.warning("metrics: could not read %s", what, exc_info=True)
            return {}

    def collect(self) -> Iterable:
        jobs = GaugeMetricFamily("s2m_jobs", "Jobs in the store by status", labels=["status"])
        for status, count in sorted(self._safe(self.jobs_by_status, "jobs").items()):
            jobs.add_metric([status], count)
        yield jobs
        depth = GaugeMetricFamily("s2m_queue_depth", "Messages waiting in a broker queue",
                                  labels=["queue"])
        for queue, count in sorted(self._safe(self.queue_depths, "queues").items()):
            depth.add_metric([queue], count)
        yield depth
        stages = HistogramMetricFamily("s2m_stage_duration_seconds",
                                       "Wall time of finished stage runs", labels=["stage"])
        for stage, seconds in sorted(self._safe(self.stage_durations, "stages").items()):
            buckets = [(str(b), sum(1 for s in seconds if s <= b)) for b in STAGE_BUCKETS]
            buckets.append(("+Inf", len(seconds)))
            stages.add_metric([stage], buckets, sum_value=float(sum(seconds)))
        yield stages

    def describe(self) -> Iterable:
        return []  # scrape-time values; do not collect at registration


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter("s2m_http_requests_total", "HTTP requests",
                                ["method", "route", "status"], registry=self.registry)
        self.latency = Histogram("s2m_http_request_duration_seconds", "HTTP request latency",
                                 ["method", "route"], registry=self.registry,
                                 buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 10))

    def add_service_collector(self, collector: ServiceCollector) -> None:
        self.registry.register(collector)


class MetricsMiddleware:
    """Pure ASGI middleware (streams and SSE pass through untouched)."""

    def __init__(self, app, metrics: Metrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = {"code": 500}
        start = time.perf_counter()

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            method = scope.get("method", "GET")
            self.metrics.requests.labels(method, template, str(status["code"])).inc()
            self.metrics.latency.labels(method, template).observe(time.perf_counter() - start)
