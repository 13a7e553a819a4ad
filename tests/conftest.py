"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The database fixtures (pg_url, sqlite_url, db_url, migrated_url) of the store and worker tests.
pytest_plugins = ["tests.store.database"]

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts"


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    """Where tests leave pictures and files for a person to look at (git-ignored)."""
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def gltf_validator():
    """Validate GLB files with the Khronos glTF-Validator; asserts zero errors and returns the report."""
    from tools.gltf_validator import error_messages, validate_files, validator_available

    if not validator_available():
        pytest.fail("the Khronos glTF-Validator is not installed: run scripts/setup.sh (npm install)")

    def check(*paths):
        reports = validate_files(list(paths))
        for rep in reports:
            errors = error_messages(rep)
            assert not errors, f"{rep.get('file')}: {errors[:5]}"
        return reports[0] if len(reports) == 1 else reports

    return check


# Fixtures that reach the real PostgreSQL server or start Redis: a test using any of them (directly
# or through other fixtures) belongs to the `services` tier, which `make test-fast` leaves out.
SERVICE_FIXTURES = frozenset({"pg_admin", "pg_url", "pg_database", "redis_server", "live_service"})


def pytest_collection_modifyitems(config, items):
    for item in items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        # `db_url` picks its backend at run time; its PostgreSQL half needs the server.
        if SERVICE_FIXTURES.intersection(item.fixturenames) or params.get("db_url") == "postgresql":
            item.add_marker(pytest.mark.services)
