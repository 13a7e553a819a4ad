"""Health, readiness (a Redis we stop and start again) and Prometheus metrics."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.api.conftest import RedisServer, free_port, make_app
from tests.api.test_jobs import post_job


def test_healthz_needs_nothing(client):
    response = client.get("/healthz")
    assert (response.status_code, response.json()) == (200, {"status": "ok"})


def test_readyz_follows_the_broker_down_and_up(settings, tmp_path):
    redis = RedisServer(free_port(), tmp_path).start()
    try:
        app = make_app(settings, broker_url=redis.url, ready_timeout_s=1.0)
        with TestClient(app) as client:
            up = client.get("/readyz")
            assert up.status_code == 200 and up.json()["status"] == "ready"
            redis.stop()
            down = client.get("/readyz")
            assert down.status_code == 503
            assert down.json()["checks"]["broker"]["ok"] is False
            assert down.json()["checks"]["database"]["ok"] is True
            assert down.headers["retry-after"] == "5"
            redis.start()
            again = client.get("/readyz")
            assert again.status_code == 200 and again.json()["checks"]["broker"]["ok"] is True
    finally:
        redis.stop()


def test_readyz_reports_an_unreachable_database(settings):
    app = make_app(settings, database_url="postgresql+psycopg://postgres@127.0.0.1:1/none")
    with TestClient(app) as client:
        response = client.get("/readyz")
    assert response.status_code == 503
    assert response.json()["checks"]["database"]["ok"] is False


def test_v1_answers_503_not_500_when_the_database_is_gone(settings, key):
    app = make_app(settings, database_url="postgresql+psycopg://postgres@127.0.0.1:1/none")
    with TestClient(app) as client:
        response = client.get("/v1/jobs", headers=key.headers)
    assert (response.status_code, response.json()["code"]) == (503, "service_unavailable")


def test_v1_answers_503_not_500_when_redis_is_gone(settings, key, tmp_path):
    redis = RedisServer(free_port(), tmp_path).start()
    app = make_app(settings, broker_url=redis.url)
    redis.stop()
    with TestClient(app) as client:
        response = client.get("/v1/jobs", headers=key.headers)
    assert (response.status_code, response.json()["code"]) == (503, "service_unavailable")
    assert response.headers["retry-after"] == "5"


def metric(text: str, name: str, **labels) -> float:
    from prometheus_client.parser import text_string_to_metric_families

    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == name and all(sample.labels.get(k) == v for k, v in labels.items()):
                return sample.value
    raise KeyError(f"{name}{labels}")


def test_metrics_count_requests_by_route_and_code_and_jobs_by_status(client, key, settings):
    job = post_job(client, key).json()
    client.get(f"/v1/jobs/{job['id']}", headers=key.headers)
    client.get(f"/v1/jobs/{job['id']}", headers=key.headers)
    client.get("/v1/jobs/00000000-0000-0000-0000-000000000000", headers=key.headers)
    text = client.get("/metrics").text
    route = "/v1/jobs/{job_id}"
    assert metric(text, "s2m_http_requests_total", route=route, status="200", method="GET") == 2
    assert metric(text, "s2m_http_requests_total", route=route, status="404", method="GET") == 1
    assert metric(text, "s2m_http_requests_total", route="/v1/jobs", status="202", method="POST") == 1
    assert metric(text, "s2m_jobs", status="queued") >= 1
    assert metric(text, "s2m_queue_depth", queue="cpu") >= 0
    assert "s2m_stage_duration_seconds" in text
    assert "job_id=" not in text and job["id"] not in text  # ids never become labels
