"""The API reaches the database one way: `api.database.Database`, under its ration of sessions.

Statically, no module of `api` but `api/database.py` imports the store's engines or sessions.
At run time, every route of the app is requested while the engine functions insist on running
inside a rationed call; a route that reached the database any other way fails here, and a route
added to the app without a request below fails `test_every_route_is_requested`.
"""

from __future__ import annotations

import ast

import pytest

from tests.api.conftest import REPO
from tests.api.test_jobs import post_job

# Of `store.db`, the API may import only the schema migration (run at start, not per request).
OUTSIDE_THE_RATION = {"upgrade_database", "POOL_SIZE"}


def _store_db_imports(path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "store.db":
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module == "store" and \
                any(alias.name == "db" for alias in node.names):
            names.add("*")
        elif isinstance(node, ast.Import) and any(alias.name == "store.db" for alias in node.names):
            names.add("*")
    return names


def test_only_the_database_module_imports_the_store_sessions():
    offenders = {}
    for path in sorted((REPO / "api").rglob("*.py")):
        if path.name == "database.py" and path.parent == REPO / "api":
            continue
        names = _store_db_imports(path) - OUTSIDE_THE_RATION
        if names:
            offenders[str(path.relative_to(REPO))] = sorted(names)
    assert offenders == {}
    assert {"read_only_engine", "session_scope"} <= _store_db_imports(REPO / "api" / "database.py")


@pytest.fixture
def guarded(monkeypatch):
    """Patch the store's engine functions to record whether each use ran under the ration."""
    from api import database
    from store import db

    uses: list[tuple[str, bool]] = []
    for name in ("get_session_factory", "read_only_engine", "get_engine"):
        original = getattr(db, name)

        def checked(*args, _original=original, _name=name, **kwargs):
            uses.append((_name, database.in_ration()))
            return _original(*args, **kwargs)

        monkeypatch.setattr(db, name, checked)
        if hasattr(database, name):  # the module's own reference (from store.db import ...)
            monkeypatch.setattr(database, name, checked)
    return uses


def _finished_job(client, key, settings) -> str:
    from store import repository
    from store.artifacts import store_from_settings
    from store.db import session_scope

    job = post_job(client, key).json()
    store = store_from_settings(settings)
    with session_scope(settings.database_url) as session:
        infos = [store.put(job["id"], "report.json", b'{"frames": 12}')]
        repository.record_artifacts(session, job_id=job["id"], stage="render", infos=infos)
        repository.mark_succeeded(session, job_id=job["id"])
    return job["id"]


def _requests(job_id: str) -> list[tuple[str, str, str]]:
    """(method, route path, URL): one request per route of the app."""
    return [
        ("POST", "/v1/jobs", "/v1/jobs"),
        ("GET", "/v1/jobs", "/v1/jobs?limit=5"),
        ("GET", "/v1/jobs/{job_id}", f"/v1/jobs/{job_id}"),
        ("DELETE", "/v1/jobs/{job_id}", f"/v1/jobs/{job_id}"),
        ("GET", "/v1/jobs/{job_id}/events", f"/v1/jobs/{job_id}/events"),
        ("GET", "/v1/jobs/{job_id}/artifacts/{name}", f"/v1/jobs/{job_id}/artifacts/report.json"),
        ("GET", "/v1/jobs/{job_id}/input", f"/v1/jobs/{job_id}/input"),
        ("GET", "/v1/jobs/{job_id}/input/mask", f"/v1/jobs/{job_id}/input/mask"),
        ("GET", "/limits", "/limits"),
        ("GET", "/healthz", "/healthz"),
        ("GET", "/readyz", "/readyz"),
        ("GET", "/metrics", "/metrics"),
        ("DELETE", "/v1/jobs/{job_id}/record", f"/v1/jobs/{job_id}/record"),   # last: it removes the job
    ]


def test_every_route_is_requested(app):
    routes = {(method, path) for path, item in app.openapi()["paths"].items() for method in item}
    requested = {(method.lower(), path) for method, path, _ in _requests("x")}
    assert routes == requested


def test_no_route_reaches_the_database_outside_the_ration(client, key, settings, guarded):
    job_id = _finished_job(client, key, settings)
    guarded.clear()
    for method, _, url in _requests(job_id):
        if method == "POST":
            response = post_job(client, key)
        else:
            response = client.request(method, url, headers=key.headers)
        assert response.status_code < 500, (url, response.text)
    assert guarded, "no route touched the database: the guard is not in place"
    assert [use for use in guarded if not use[1]] == []


def test_work_outside_the_ration_is_refused_where_it_would_block(settings):
    from api.database import Database

    db = Database(settings.database_url, slots=1)
    with pytest.raises(RuntimeError, match="outside the ration"):
        db.session_here(lambda session: None)


def test_the_ration_caps_concurrent_work_at_its_slots(settings):
    """Eight concurrent calls through two slots: at most two run at once."""
    import asyncio
    import threading
    import time

    from api.database import Database

    db = Database(settings.database_url, slots=2)
    lock, running, peak = threading.Lock(), [0], [0]

    def work() -> None:
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        time.sleep(0.05)
        with lock:
            running[0] -= 1

    async def main() -> None:
        await asyncio.gather(*(db.call(work) for _ in range(8)))

    asyncio.run(main())
    assert peak[0] == 2

