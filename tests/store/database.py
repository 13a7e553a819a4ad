"""Database fixtures (a pytest plugin loaded by tests/conftest.py): the real PostgreSQL server and
SQLite, isolated per test.

* `pg_url` — a fresh PostgreSQL schema per test (search_path set in the URL), dropped after.
* `sqlite_url` — an SQLite file in the test's tmp dir.
* `db_url` — both of the above, one after the other (parametrised).
* `migrated_url` — `db_url` with the schema migrated to head.
"""

from __future__ import annotations

import os
import uuid

import psycopg
import pytest

PG_ADMIN_URL = os.environ.get("S2M_TEST_PG_URL", "postgresql://postgres@127.0.0.1:5432/test")


def sqlalchemy_url(libpq_url: str, database: str | None = None, schema: str | None = None) -> str:
    base = libpq_url.replace("postgresql://", "postgresql+psycopg://", 1)
    if database:
        base = base.rsplit("/", 1)[0] + "/" + database
    if schema:
        base += f"?options=-csearch_path%3D{schema}"
    return base


@pytest.fixture(scope="session")
def pg_admin():
    try:
        connection = psycopg.connect(PG_ADMIN_URL, autocommit=True, connect_timeout=5)
    except psycopg.OperationalError as exc:
        pytest.fail(f"PostgreSQL at {PG_ADMIN_URL} is not reachable (run scripts/services.sh): {exc}")
    yield connection
    connection.close()


@pytest.fixture
def pg_url(pg_admin):
    from store.db import dispose_engines

    schema = f"s2m_w_{uuid.uuid4().hex[:12]}"
    pg_admin.execute(f'CREATE SCHEMA "{schema}"')
    yield sqlalchemy_url(PG_ADMIN_URL, schema=schema)
    dispose_engines()
    pg_admin.execute(f'DROP SCHEMA "{schema}" CASCADE')


@pytest.fixture
def sqlite_url(tmp_path):
    from store.db import dispose_engines

    yield f"sqlite:///{tmp_path / 'jobs.db'}"
    dispose_engines()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request):
    return request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "pg_url")


@pytest.fixture
def migrated_url(db_url):
    from store.db import upgrade_database

    upgrade_database(db_url)
    return db_url
