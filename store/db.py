"""Engines, sessions and schema migrations.

Alembic owns the schema: `upgrade_database(url)` runs ``alembic upgrade head`` (the API and the
worker call it at start); `create_all` is used nowhere outside tests.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from pathlib import Path

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS_DIR = Path(__file__).resolve().parent.parent / "migrations"
_upgrade_lock = threading.Lock()
# Connections kept open per process, and extra ones opened (then closed) under bursts. The API's
# request sessions stay within POOL_SIZE (`db_sessions`), so a busy API never pays for new
# PostgreSQL backends; the overflow serves the API's background reads (metrics, SSE).
POOL_SIZE = 10
POOL_OVERFLOW = 5
_engines_lock = threading.Lock()
_engines: dict[str, Engine] = {}
_factories: dict[str, sessionmaker] = {}
_readers: dict[str, Engine] = {}


def _prepare_sqlite_file(url: str) -> None:
    database = make_url(url).database
    if database and database != ":memory:":
        Path(database).parent.mkdir(parents=True, exist_ok=True)


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    # WAL lets the API read while a worker writes; busy_timeout waits for the writer instead of
    # failing at once; foreign keys are off by default in SQLite.
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA busy_timeout=10000")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()


def _new_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        _prepare_sqlite_file(url)
        engine = create_engine(url, connect_args={"timeout": 10, "check_same_thread": False})
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=POOL_SIZE, max_overflow=POOL_OVERFLOW,
                         connect_args={"connect_timeout": 5})


def get_engine(url: str) -> Engine:
    """One pooled engine per database URL and process."""
    with _engines_lock:
        if url not in _engines:
            _engines[url] = _new_engine(url)
        return _engines[url]


def read_only_engine(url: str) -> Engine:
    """An autocommit engine for reads that are one snapshot each: no BEGIN/ROLLBACK round trips
    around them, and (PostgreSQL) no liveness ping before each checkout. Its own pool; callers
    retry a read once when the connection turns out dead (`DBAPIError.connection_invalidated`,
    after which the pool has dropped every connection older than the failure)."""
    with _engines_lock:
        reader = _readers.get(url)
    if reader is not None:
        return reader
    if url.startswith("sqlite"):  # one engine per file: SQLite's locking is per connection
        reader = get_engine(url).execution_options(isolation_level="AUTOCOMMIT")
    else:
        reader = create_engine(url, isolation_level="AUTOCOMMIT", pool_size=POOL_SIZE,
                               max_overflow=POOL_OVERFLOW, connect_args={"connect_timeout": 5})
    with _engines_lock:
        return _readers.setdefault(url, reader)  # a racing loser was never connected


def get_session_factory(url: str) -> sessionmaker[Session]:
    with _engines_lock:
        factory = _factories.get(url)
    if factory is None:
        factory = sessionmaker(bind=get_engine(url), expire_on_commit=False)
        with _engines_lock:
            factory = _factories.setdefault(url, factory)
    return factory


@contextlib.contextmanager
def session_scope(url: str) -> Iterator[Session]:
    """A session that commits when the block ends normally and rolls back on an exception."""
    session = get_session_factory(url)()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def alembic_config(url: str):
    from alembic.config import Config

    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    # ConfigParser interpolation would choke on '%' in passwords.
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def upgrade_database(url: str, revision: str = "head") -> None:
    """Bring the schema at ``url`` to ``revision`` (``alembic upgrade``)."""
    from alembic import command

    if url.startswith("sqlite"):
        _prepare_sqlite_file(url)
    with _upgrade_lock:
        command.upgrade(alembic_config(url), revision)


def downgrade_database(url: str, revision: str) -> None:
    from alembic import command

    with _upgrade_lock:
        command.downgrade(alembic_config(url), revision)


def _forget_engines() -> list[Engine]:
    """Empty the per-URL caches; returns the engines they held (session and read-only ones)."""
    with _engines_lock:
        engines = list(_engines.values()) + list(_readers.values())
        _engines.clear()
        _factories.clear()
        _readers.clear()
    return engines


def dispose_engines() -> None:
    """Close pooled connections and forget the engines (after a fork, or between tests)."""
    for engine in _forget_engines():
        engine.dispose()


def forget_engines_after_fork() -> None:
    """In a forked child: drop inherited pools without closing the parent's connections."""
    for engine in _forget_engines():
        engine.dispose(close=False)
