"""A job is shown `running` only while a worker holds it: before its first stage and between
stages (its next stage waiting in the broker behind other jobs) it is `queued`, with its place
in line. The row's own status (what the worker and the sweeper read) is unchanged."""

from __future__ import annotations

import datetime as dt
import uuid

from sqlalchemy import update

from pipeline.stages import job_fraction
from store import repository
from store.db import session_scope
from store.models import Job, StageOutcome
from tests.api.conftest import SMALL_OPTIONS
from tests.api.test_jobs import post_job

LEASE_S = 30.0


def _take(settings, job_id, stage: str) -> tuple[str, int]:
    """What a worker's delivery does first: take the lease, record a running attempt."""
    token = uuid.uuid4().hex
    with session_scope(settings.database_url) as session:
        assert repository.acquire_lease(session, job_id=job_id, token=token, seconds=LEASE_S)
        run = repository.start_stage(session, job_id=job_id, stage=stage, worker_host="test",
                                     task_id=None, progress=0.0, token=token)
        return token, run.id


def _finish(settings, job_id, token: str, run_id: int, stage: str) -> None:
    """A stage's last progress report, its commit and the delivery's end: the attempt
    succeeds, the lease is released."""
    with session_scope(settings.database_url) as session:
        repository.write_progress(session, job_id=job_id, token=token, message=f"{stage}: done",
                                  progress=job_fraction(stage, 1.0), lease_seconds=LEASE_S)
        repository.finish_stage(session, run_id=run_id, outcome=StageOutcome.succeeded)
        repository.release_lease(session, job_id=job_id, token=token)


def _get(client, key, job_id) -> dict:
    response = client.get(f"/v1/jobs/{job_id}", headers=key.headers)
    assert response.status_code == 200, response.text
    return response.json()


def _listed(client, key, status: str) -> set[str]:
    response = client.get("/v1/jobs", params={"status": status, "limit": 100}, headers=key.headers)
    assert response.status_code == 200, response.text
    return {job["id"] for job in response.json()["data"]}


def test_a_job_between_stages_is_shown_queued_in_line(client, make_key, settings):
    key = make_key("between-stages")
    first = post_job(client, key, options=SMALL_OPTIONS).json()["id"]
    second = post_job(client, key, options=SMALL_OPTIONS).json()["id"]
    # The only worker runs the first job's init.
    token, run_id = _take(settings, first, "init")
    body = _get(client, key, first)
    assert (body["status"], body["stage"], body["queue_position"]) == ("running", "init", None)
    assert [s["state"] for s in body["stage_progress"]] == ["running", "pending", "pending", "pending"]
    assert _get(client, key, second)["status"] == "queued"
    # Its init is done; its optimize now waits behind the second job's init.
    _finish(settings, first, token, run_id, "init")
    with session_scope(settings.database_url) as session:
        assert repository.get_job(session, job_id=first).status == "running"  # the row's own view
    token2, run2 = _take(settings, second, "init")
    body = _get(client, key, first)
    assert body["status"] == "queued" and body["stage"] == "init"
    assert body["message"].startswith("waiting for a worker")
    assert [s["state"] for s in body["stage_progress"]] == ["done", "pending", "pending", "pending"]
    assert body["queue_position"] >= 1 and body["started_at"] is not None
    assert _get(client, key, second)["status"] == "running"
    assert first in _listed(client, key, "queued") and first not in _listed(client, key, "running")
    assert second in _listed(client, key, "running") and second not in _listed(client, key, "queued")
    # The second job's init is done too: both wait, the first one (waiting longer) ahead.
    _finish(settings, second, token2, run2, "init")
    one, two = _get(client, key, first), _get(client, key, second)
    assert (one["status"], two["status"]) == ("queued", "queued")
    assert two["queue_position"] == one["queue_position"] + 1
    # A worker takes the first job's optimize: running again.
    token3, run3 = _take(settings, first, "optimize")
    body = _get(client, key, first)
    assert (body["status"], body["stage"], body["queue_position"]) == ("running", "optimize", None)
    assert [s["state"] for s in body["stage_progress"]] == ["done", "running", "pending", "pending"]
    _finish(settings, first, token3, run3, "optimize")


def test_a_lapsed_lease_shows_queued_until_the_stage_is_taken_again(client, make_key, settings):
    key = make_key("lapsed")
    job_id = post_job(client, key, options=SMALL_OPTIONS).json()["id"]
    _take(settings, job_id, "init")
    assert _get(client, key, job_id)["status"] == "running"
    # The worker's host is lost: nobody renews the lease, which lapses.
    past = dt.datetime.now(dt.timezone.utc) - dt.timedelta(seconds=5)
    with session_scope(settings.database_url) as session:
        session.execute(update(Job).where(Job.id == uuid.UUID(job_id)).values(lease_expires_at=past))
    body = _get(client, key, job_id)
    assert body["status"] == "queued" and body["queue_position"] >= 1


def test_the_event_stream_shows_the_same_status(client, make_key, settings):
    key = make_key("events")
    job_id = post_job(client, key, options=SMALL_OPTIONS).json()["id"]
    token, run_id = _take(settings, job_id, "init")
    _finish(settings, job_id, token, run_id, "init")
    from api.serialize import job_snapshot

    with session_scope(settings.database_url) as session:
        snapshot = job_snapshot(session, repository.get_job(session, job_id=job_id))
    assert snapshot["status"] == "queued" and snapshot["queue_position"] >= 1
    assert [s["state"] for s in snapshot["stage_progress"]][:2] == ["done", "pending"]
