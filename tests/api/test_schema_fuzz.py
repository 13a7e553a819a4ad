"""Property-based fuzzing of the OpenAPI schema with schemathesis, with a valid key.

Every operation gets generated requests (bodies, query strings, headers, path ids); each answer
must be no 5xx, carry a documented status code, content type and headers, and match the
documented schema. The last test reads the app's own request counter to prove that at least
1,000 requests were sent and none of them was answered 5xx.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given
from hypothesis import settings as hypothesis_settings
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.api.conftest import make_app

EXAMPLES_PER_OPERATION = 150
EXTRA_EXAMPLES = 60
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_headers_conformance, response_schema_conformance]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fuzz_app(settings):
    # Limits off: the fuzzer is one key sending many requests, which is not what we test here.
    return make_app(settings, rate_limit_reads_per_minute=0, rate_limit_writes_per_minute=0,
                    max_active_jobs=0)


@pytest.fixture(scope="module")
def fuzz_token(settings):
    from store import repository
    from store.db import session_scope

    with session_scope(settings.database_url) as session:
        _, token = repository.create_api_key(session, name="fuzzer")
    return token


def _operations(app):
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    return [result.ok() for result in schema.get_all_operations()]


def _operation_id(operation) -> str:
    return f"{operation.method.upper()} {operation.path}"


OPERATIONS = ["POST /v1/jobs", "GET /v1/jobs", "GET /v1/jobs/{job_id}", "DELETE /v1/jobs/{job_id}",
              "GET /v1/jobs/{job_id}/events", "GET /v1/jobs/{job_id}/artifacts/{name}",
              "GET /healthz", "GET /readyz", "GET /metrics", "GET /limits",
              "GET /v1/jobs/{job_id}/input", "GET /v1/jobs/{job_id}/input/mask",
              # Last: its real-job case removes the finished job the other real-job cases read.
              "DELETE /v1/jobs/{job_id}/record"]


def test_the_schema_lists_every_operation(fuzz_app):
    assert sorted(_operation_id(op) for op in _operations(fuzz_app)) == sorted(OPERATIONS)


@pytest.fixture(scope="module")
def finished_job_id(settings, fuzz_app, fuzz_token):
    """A succeeded job of the fuzzing key with artifacts, so job routes also hit real rows."""
    from fastapi.testclient import TestClient

    from store import repository
    from store.db import session_scope
    from tests.api.conftest import drawing_png

    with TestClient(fuzz_app) as client:
        response = client.post("/v1/jobs", files={"sketch": ("a.png", drawing_png(), "image/png")},
                               data={"prompt": "a cat jumping"},
                               headers={"Authorization": f"Bearer {fuzz_token}"})
    job_id = response.json()["id"]
    store = fuzz_app.state.store
    with session_scope(settings.database_url) as session:
        infos = [store.put(job_id, "preview.mp4", b"\0" * 4096),
                 store.put(job_id, "report.json", b'{"ok": true}')]
        repository.record_artifacts(session, job_id=job_id, stage="render", infos=infos)
        repository.mark_succeeded(session, job_id=job_id)
    return job_id


CASES = ([(op, "positive", False) for op in OPERATIONS]
         + [(op, "positive", True) for op in OPERATIONS if "{job_id}" in op]
         + [(op, "negative", False) for op in OPERATIONS if op.startswith(("POST", "GET /v1"))])


@pytest.mark.parametrize("operation_id, mode, real_job", CASES,
                         ids=[f"{op}-{mode}{'-real-job' if real else ''}" for op, mode, real in CASES])
def test_every_operation_conforms_to_its_schema(fuzz_app, fuzz_token, finished_job_id,
                                                operation_id, mode, real_job):
    operation = next(op for op in _operations(fuzz_app) if _operation_id(op) == operation_id)
    headers = {"Authorization": f"Bearer {fuzz_token}"}
    strategy = operation.as_strategy(
        GenerationMode(mode), path_parameters={"job_id": finished_job_id} if real_job else None)
    examples = EXAMPLES_PER_OPERATION if mode == "positive" and not real_job else EXTRA_EXAMPLES

    @given(case=strategy)
    @hypothesis_settings(max_examples=examples, deadline=None, derandomize=True,
                         phases=[Phase.explicit, Phase.generate], database=None,
                         suppress_health_check=list(HealthCheck))
    def fuzz(case):
        case.call_and_validate(headers=headers, checks=CHECKS)

    fuzz()


def test_fuzzing_sent_over_1000_requests_and_none_was_a_server_error(fuzz_app):
    from prometheus_client import generate_latest
    from prometheus_client.parser import text_string_to_metric_families

    text = generate_latest(fuzz_app.state.metrics.registry).decode()
    by_status: dict[str, float] = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == "s2m_http_requests_total":
                by_status[sample.labels["status"]] = by_status.get(sample.labels["status"], 0) + sample.value
    assert sum(by_status.values()) >= 1000, by_status
    assert not [s for s in by_status if s.startswith("5")], by_status
