"""Every error code the service can return is an `ErrorCode`, the OpenAPI schema's enum and a row
of the README's table: the three agree, and no code is raised that the enum does not list."""

from __future__ import annotations

import ast
import re

import pytest

from pipeline.errors import ErrorCode, InputError
from tests.conftest import REPO

# Calls whose first string argument (or ``code=``) is an error code answered to a client.
RAISERS = {"InputError", "ApiError", "_unauthorized", "error_response", "error_body", "mark_failed",
           "_fail", "JobError", "ErrorBody"}


def _raised_codes() -> dict[str, str]:
    """Code → first place it is raised, from the source of every package a client talks to."""
    found: dict[str, str] = {}
    for package in ("pipeline", "store", "worker", "api"):
        for path in sorted((REPO / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.Call):
                    continue
                name = getattr(node.func, "id", getattr(node.func, "attr", None))
                if name not in RAISERS:
                    continue
                args = [a for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
                args += [k.value for k in node.keywords if k.arg == "code" and isinstance(k.value, ast.Constant)]
                for arg in args[:1]:
                    if re.fullmatch(r"[a-z_]+", arg.value):
                        found.setdefault(arg.value, f"{path.relative_to(REPO)}:{node.lineno}")
            # Bodies written by hand (ASGI middleware answering before the app does).
            for code in re.findall(r"""["']code["']\s*:\s*["']([a-z_]+)["']""", path.read_text(encoding="utf-8")):
                found.setdefault(code, str(path.relative_to(REPO)))
    return found


def test_every_raised_code_is_listed():
    raised = _raised_codes()
    assert len(raised) > 20  # the scan found the raisers
    assert {code: where for code, where in raised.items() if code not in ErrorCode.__members__} == {}


def test_every_listed_code_has_a_description_and_a_kind():
    for code in ErrorCode:
        assert code.description and code.kind in ("input", "request", "service")
        assert code.value == code.name


def test_an_unlisted_code_cannot_be_raised():
    with pytest.raises(ValueError):
        InputError("no_such_code", "a typo in a code")
    assert InputError("invalid_mesh", "bad").code is ErrorCode.invalid_mesh


def test_the_openapi_schema_lists_exactly_the_enum(app):
    schema = app.openapi()["components"]["schemas"]
    ref = "#/components/schemas/ErrorCode"
    assert schema["ErrorBody"]["properties"]["code"]["$ref"] == ref
    assert schema["JobError"]["properties"]["code"]["$ref"] == ref
    assert schema["ErrorCode"]["enum"] == [code.value for code in ErrorCode]


def test_the_readme_table_is_generated_from_the_enum():
    import importlib.util

    spec = importlib.util.spec_from_file_location("error_codes", REPO / "tools" / "error_codes.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    table = tool.readme_table(readme)
    assert table == tool.table()
    rows = re.findall(r"^\| `([a-z_]+)` \|", table, flags=re.M)
    assert rows == [c.value for kind in ("input", "request", "service") for c in ErrorCode if c.kind == kind]
    assert sorted(rows) == sorted(c.value for c in ErrorCode)


def test_a_refusal_body_carries_a_listed_code(client):
    response = client.get("/v1/jobs")  # no key
    assert response.status_code == 401
    assert ErrorCode(response.json()["code"]) is ErrorCode.unauthorized
    response = client.request("PATCH", "/v1/jobs")
    assert response.status_code == 405 and response.json()["code"] == "method_not_allowed"
