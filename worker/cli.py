"""`sketch2motion worker`, `sketch2motion keys create|list|revoke` and `sketch2motion gc`."""

from __future__ import annotations

import functools
import os
import socket
import sys
import threading

import click


def _settings():
    from store.settings import get_settings

    return get_settings()


@click.command("worker")
@click.option("--queues", default="cpu", show_default=True,
              help="comma-separated logical queues to consume: cpu, gpu or both")
@click.option("--concurrency", "-c", type=click.IntRange(1, 64), default=1, show_default=True,
              help="worker processes (each runs one stage at a time)")
@click.option("--hostname", "-n", default=None, help="Celery node name (default worker-<pid>@<host>)")
@click.option("--loglevel", "-l", default="INFO", show_default=True)
@click.option("--sweep/--no-sweep", default=True, show_default=True,
              help="run the sweeper in this process (every S2M_SWEEP_INTERVAL_S seconds)")
@click.option("--supervise/--no-supervise", default=True, show_default=True,
              help="run the Celery worker in a child process and start a fresh one whenever it fails, "
                   "wedged consumers included (without: the process exits, for its orchestrator to restart)")
def worker_command(queues: str, concurrency: int, hostname: str | None, loglevel: str, sweep: bool,
                   supervise: bool) -> None:
    """Run a Celery worker for the pipeline stages (migrates the database first)."""
    from store.db import dispose_engines, upgrade_database
    from worker.supervisor import supervise as run_supervised

    settings = _settings()
    try:
        names = [settings.queue(q.strip()) for q in queues.split(",") if q.strip()]
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--queues") from None
    if not names:
        raise click.BadParameter("no queue given", param_hint="--queues")
    upgrade_database(settings.database_url)
    settings.artifact_root.mkdir(parents=True, exist_ok=True)
    # One node name for every child, so a restarted worker is the same node to the registry.
    node = hostname or f"worker-{os.getpid()}@{socket.gethostname()}"
    run = functools.partial(_run_node, settings, names, node, concurrency, loglevel, sweep)
    if not supervise:
        sys.exit(run())
    dispose_engines()  # no pooled connection may cross the fork
    sys.exit(run_supervised(run))


def _run_node(settings, names: list[str], node: str, concurrency: int, loglevel: str, sweep: bool) -> int:
    """One Celery worker with its sweeper, registry heartbeat and watchdog threads; returns its
    exit code."""
    from worker.celery_app import app
    from worker.registry import run_heartbeats
    from worker.supervisor import exit_code
    from worker.sweeper import run_forever
    from worker.watchdog import run_watchdog

    stop = threading.Event()
    if sweep and settings.sweep_interval_s > 0:
        threading.Thread(target=run_forever, args=(settings, stop), name="sweeper", daemon=True).start()
    # Announce the queues this worker consumes (the API refuses GPU jobs nobody would run).
    threading.Thread(target=run_heartbeats, args=(settings, names, node, stop), name="registry",
                     daemon=True).start()
    if settings.watchdog_interval_s > 0:
        threading.Thread(target=run_watchdog, name="watchdog", daemon=True,
                         args=(app, node, settings.watchdog_interval_s, settings.watchdog_stall_s, stop)).start()
    try:
        app.worker_main(argv=["worker", "--queues", ",".join(names), "--concurrency", str(concurrency),
                              "--hostname", node, "--loglevel", loglevel, "--pool", "prefork",
                              "--without-gossip", "--without-mingle"])
    except SystemExit as exc:
        return exit_code(exc)
    finally:
        stop.set()
    return 0


@click.group("keys")
def keys_group() -> None:
    """Create, list and revoke API keys (only their sha256 is stored)."""


@keys_group.command("create")
@click.argument("label", required=False, default="")
@click.option("--name", default="", help="a label to recognise the key by (or give it as LABEL)")
def keys_create(label: str, name: str) -> None:
    """Create a key (optionally labelled LABEL) and print its token once."""
    name = name or label
    from store import repository as repo
    from store.db import session_scope, upgrade_database

    settings = _settings()
    upgrade_database(settings.database_url)
    with session_scope(settings.database_url) as session:
        key, token = repo.create_api_key(session, name=name)
        key_id = key.id
    click.echo(f"id:    {key_id}")
    click.echo(f"token: {token}")
    click.echo("Store the token now; it cannot be shown again.", err=True)


@keys_group.command("list")
def keys_list() -> None:
    """List keys: id, prefix, name, created, revoked."""
    from store import repository as repo
    from store.db import session_scope, upgrade_database

    settings = _settings()
    upgrade_database(settings.database_url)
    with session_scope(settings.database_url) as session:
        rows = [(str(k.id), k.prefix, k.name, k.created_at.isoformat(timespec="seconds"),
                 k.revoked_at.isoformat(timespec="seconds") if k.revoked_at else "-")
                for k in repo.list_api_keys(session)]
    click.echo("\t".join(("id", "prefix", "name", "created", "revoked")))
    for row in rows:
        click.echo("\t".join(row))


@keys_group.command("revoke")
@click.argument("key")
def keys_revoke(key: str) -> None:
    """Revoke KEY (its id, or its prefix as shown by `keys list`)."""
    from store import repository as repo
    from store.db import session_scope, upgrade_database

    settings = _settings()
    upgrade_database(settings.database_url)
    with session_scope(settings.database_url) as session:
        revoked = repo.revoke_api_key(session, key=key)
        key_id = revoked.id if revoked else None
    if key_id is None:
        raise click.ClickException(f"no single key matches {key!r}")
    click.echo(f"revoked {key_id}")


@click.command("gc")
@click.option("--older-than-days", type=click.FloatRange(min=0.0), default=None,
              help="age limit (default S2M_RETENTION_DAYS)")
def gc_command(older_than_days: float | None) -> None:
    """Delete finished jobs older than the retention age, with their artifacts."""
    from store.db import upgrade_database
    from worker.sweeper import gc

    settings = _settings()
    upgrade_database(settings.database_url)
    days = settings.retention_days if older_than_days is None else older_than_days
    report = gc(settings, older_than_days=days)
    click.echo(f"deleted {report.jobs_deleted} jobs and {report.orphan_dirs_deleted} orphan directories "
               f"older than {days:g} days")
