"""The OpenAPI document: every operation documented with examples, every error body shared."""

from __future__ import annotations

import pytest


@pytest.fixture
def spec(client):
    return client.get("/openapi.json").json()


def test_docs_page_is_served(client):
    response = client.get("/docs")
    assert response.status_code == 200 and "swagger" in response.text.lower()


def test_every_error_answer_is_the_error_body_with_examples(spec):
    for path, methods in spec["paths"].items():
        for method, operation in methods.items():
            for status, answer in operation["responses"].items():
                if not status.startswith(("4", "5")) or path == "/readyz":
                    continue
                content = answer["content"]["application/json"]
                assert content["schema"] == {"$ref": "#/components/schemas/ErrorBody"}, (path, status)
                examples = content["examples"].values()
                assert examples and all(set(e["value"]) <= {"code", "message", "field"}
                                        for e in examples), (path, method, status)


def test_every_request_part_has_an_example(spec):
    for path, methods in spec["paths"].items():
        for method, operation in methods.items():
            for parameter in operation.get("parameters", []):
                assert parameter.get("examples") or parameter["schema"].get("examples"), \
                    (path, method, parameter["name"])
            if "requestBody" in operation:
                body = operation["requestBody"]["content"]["multipart/form-data"]
                assert {"drawing", "mesh"} <= set(body["examples"])
    for name in ("JobOut", "JobList", "Readiness"):
        assert spec["components"]["schemas"][name]["examples"], name


def test_v1_operations_require_the_bearer_scheme(spec):
    assert spec["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    for path, methods in spec["paths"].items():
        for operation in methods.values():
            assert bool(operation.get("security")) == path.startswith("/v1"), path
            if path.startswith("/v1"):
                assert {"401", "429", "503"} <= set(operation["responses"]), path


def test_the_web_page_is_served_at_the_root_when_present(client):
    from api.main import STATIC_DIR

    if not (STATIC_DIR / "index.html").is_file():
        pytest.skip("api/static/index.html is not in this checkout")
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert page.content == (STATIC_DIR / "index.html").read_bytes()
