"""Migrations and repository functions, on SQLite and on the real PostgreSQL server."""

from __future__ import annotations

import datetime as dt
import uuid

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from store import repository as repo
from store.db import downgrade_database, get_engine, session_scope, upgrade_database
from store.models import Base, JobStatus, StageOutcome, utcnow

TABLES = {"api_keys", "jobs", "artifacts", "stage_runs"}


def _tables(url: str) -> set[str]:
    return set(inspect(get_engine(url)).get_table_names()) - {"alembic_version"}


def test_migrations_match_models_and_downgrade_cleanly(db_url):
    upgrade_database(db_url)
    assert _tables(db_url) == TABLES
    with get_engine(db_url).connect() as connection:
        diff = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    assert diff == []
    downgrade_database(db_url, "base")
    assert _tables(db_url) == set()
    upgrade_database(db_url)  # and up again: the revisions are repeatable
    assert _tables(db_url) == TABLES


def _job(session, owner, **kw):
    fields = dict(owner_id=owner, prompt="a dog running", options={"frames": 12}, input_kind="sketch",
                  input_name="input/upload.img", input_checksum="0" * 64)
    row_fields = {k: kw.pop(k) for k in ("created_at", "enqueued_at", "status") if k in kw}
    fields.update(kw)
    job, created = repo.create_job(session, **fields)
    assert created
    for name, value in row_fields.items():  # what time and workers would have done to the row
        setattr(job, name, value)
    session.flush()
    return job


def test_api_keys_are_stored_hashed_and_revocable(migrated_url):
    with session_scope(migrated_url) as s:
        key, token = repo.create_api_key(s, name="frontend")
        key_id = key.id
    with session_scope(migrated_url) as s:
        stored = repo.get_api_key(s, key_id=key_id)
        assert token.startswith("s2m_") and len(token) > 40
        assert stored.key_hash == repo.hash_token(token) != token
        assert token not in {stored.name, stored.prefix, stored.key_hash}
        assert stored.prefix == token[:12]
        assert repo.authenticate_api_key(s, token=token).id == key_id
        assert repo.authenticate_api_key(s, token=token + "x") is None
        assert repo.authenticate_api_key(s, token="") is None
    with session_scope(migrated_url) as s:
        assert repo.revoke_api_key(s, key=stored.prefix).id == key_id
        assert repo.revoke_api_key(s, key="nope") is None
    with session_scope(migrated_url) as s:
        assert repo.authenticate_api_key(s, token=token) is None
        assert [k.revoked_at is not None for k in repo.list_api_keys(s)] == [True]


def test_idempotency_key_is_per_owner_and_checks_the_request(migrated_url):
    with session_scope(migrated_url) as s:
        a, _ = repo.create_api_key(s, name="a")
        b, _ = repo.create_api_key(s, name="b")
        first = _job(s, a.id, idempotency_key="k1", request_checksum="c1")
        other_owner = _job(s, b.id, idempotency_key="k1", request_checksum="c2")
        assert other_owner.id != first.id
    with session_scope(migrated_url) as s:
        again, created = repo.create_job(s, owner_id=a.id, prompt="x", options={}, input_kind="sketch",
                                         input_name="input/upload.img", input_checksum="1" * 64,
                                         idempotency_key="k1", request_checksum="c1")
        assert (again.id, created) == (first.id, False)
        with pytest.raises(repo.IdempotencyConflict) as info:
            repo.create_job(s, owner_id=a.id, prompt="x", options={}, input_kind="sketch",
                            input_name="input/upload.img", input_checksum="1" * 64,
                            idempotency_key="k1", request_checksum="other")
        assert info.value.job.id == first.id


def test_owner_scoping_listing_pagination_and_status_filter(migrated_url):
    with session_scope(migrated_url) as s:
        a, _ = repo.create_api_key(s)
        b, _ = repo.create_api_key(s)
        t0 = utcnow()
        jobs = [_job(s, a.id, created_at=t0 + dt.timedelta(seconds=i // 2)) for i in range(7)]  # ties too
        foreign = _job(s, b.id)
        jobs[1].status = JobStatus.failed.value
        jobs[4].status = JobStatus.failed.value
    newest_first = [j.id for j in sorted(jobs, key=lambda j: (j.created_at, j.id), reverse=True)]
    with session_scope(migrated_url) as s:
        assert repo.get_job(s, job_id=foreign.id, owner_id=a.id) is None
        assert repo.get_job(s, job_id=foreign.id, owner_id=b.id).id == foreign.id
        assert repo.get_job(s, job_id="not-a-uuid") is None
        seen, cursor = [], None
        while True:
            page = repo.list_jobs(s, owner_id=a.id, limit=3, cursor=cursor)
            seen += [j.id for j in page.jobs]
            if page.next_cursor is None:
                break
            cursor = page.next_cursor
        assert seen == newest_first
        failed = repo.list_jobs(s, owner_id=a.id, status="failed")
        assert {j.id for j in failed.jobs} == {jobs[1].id, jobs[4].id} and failed.next_cursor is None
        assert repo.count_active_jobs(s, owner_id=a.id) == 5
        assert repo.count_jobs_by_status(s)["queued"] == 6
        with pytest.raises(ValueError):
            repo.list_jobs(s, owner_id=a.id, cursor="garbage!")


def test_queue_position_counts_queued_jobs_ahead(migrated_url):
    with session_scope(migrated_url) as s:
        t0 = utcnow() - dt.timedelta(minutes=1)
        jobs = [_job(s, None, created_at=t0 + dt.timedelta(seconds=i)) for i in range(4)]
        jobs[0].status = JobStatus.running.value  # a worker holds it: a live lease
        jobs[0].lease_token, jobs[0].lease_expires_at = "t", utcnow() + dt.timedelta(seconds=30)
    with session_scope(migrated_url) as s:
        positions = [repo.queue_position(s, job=repo.get_job(s, job_id=j.id)) for j in jobs]
    assert positions == [None, 1, 2, 3]


def test_a_job_between_stages_waits_in_line_by_when_it_began_waiting(migrated_url):
    with session_scope(migrated_url) as s:
        t0 = utcnow() - dt.timedelta(minutes=1)
        jobs = [_job(s, None, created_at=t0 + dt.timedelta(seconds=i)) for i in range(3)]
        # The oldest job's first stage finished after the others were queued: no worker holds
        # it, and it waits behind them (its next stage was sent to the broker last).
        jobs[0].status, jobs[0].updated_at = JobStatus.running.value, t0 + dt.timedelta(seconds=10)
    with session_scope(migrated_url) as s:
        positions = [repo.queue_position(s, job=repo.get_job(s, job_id=j.id)) for j in jobs]
        shown = {j.id for j in repo.list_jobs(s, owner_id=None, status="queued").jobs}
        running = repo.list_jobs(s, owner_id=None, status="running").jobs
    assert positions == [3, 1, 2]
    assert shown == {j.id for j in jobs} and running == []


def test_cancel_only_changes_active_jobs(migrated_url):
    with session_scope(migrated_url) as s:
        owner, _ = repo.create_api_key(s)
        queued = _job(s, owner.id)
        done = _job(s, owner.id, status=JobStatus.succeeded.value)
    with session_scope(migrated_url) as s:
        assert repo.cancel_job(s, job_id=queued.id, owner_id=uuid.uuid4()) == (None, False)
        job, changed = repo.cancel_job(s, job_id=queued.id, owner_id=owner.id)
        assert changed and job.status == "canceled" and job.finished_at is not None
        job, changed = repo.cancel_job(s, job_id=done.id)
        assert not changed and job.status == "succeeded"


def test_lease_is_exclusive_until_it_expires(migrated_url):
    with session_scope(migrated_url) as s:
        job = _job(s, None)
    with session_scope(migrated_url) as s:
        assert repo.acquire_lease(s, job_id=job.id, token="a", seconds=60)
        assert not repo.acquire_lease(s, job_id=job.id, token="b", seconds=60)
        assert repo.acquire_lease(s, job_id=job.id, token="a", seconds=60)  # re-entrant
    with session_scope(migrated_url) as s:
        assert repo.acquire_lease(s, job_id=job.id, token="a", seconds=-1)  # lapsed at once
        assert repo.acquire_lease(s, job_id=job.id, token="b", seconds=60)
        assert not repo.renew_lease(s, job_id=job.id, token="a", seconds=60)
        repo.release_lease(s, job_id=job.id, token="a")  # not a's to release
        assert not repo.acquire_lease(s, job_id=job.id, token="c", seconds=60)
        repo.release_lease(s, job_id=job.id, token="b")
        assert repo.acquire_lease(s, job_id=job.id, token="c", seconds=60)


def test_stage_history_progress_and_cancel_seen_by_the_writer(migrated_url):
    with session_scope(migrated_url) as s:
        job = _job(s, None)
        assert repo.acquire_lease(s, job_id=job.id, token="t", seconds=60)
        run = repo.start_stage(s, job_id=job.id, stage="init", worker_host="w1", task_id="x",
                               progress=0.0, token="t")
        assert run.attempt == 1
    with session_scope(migrated_url) as s:
        assert repo.write_progress(s, job_id=job.id, token="t", progress=0.4, message="m",
                                   lease_seconds=60) == "running"
        assert repo.write_progress(s, job_id=job.id, token="other", progress=0.9, message="m",
                                   lease_seconds=60) == "lease_lost"
        row = repo.get_job(s, job_id=job.id)
        assert (row.status, row.stage, row.progress, row.attempts) == ("running", "init", 0.4, 1)
        # A second attempt of init marks the unfinished first one lost.
        second = repo.start_stage(s, job_id=job.id, stage="init", worker_host="w2", task_id="x",
                                  progress=0.0, token="t")
        assert second.attempt == 2
        assert repo.unfinished_attempts(s, job_id=job.id, stage="init") == 2
        repo.finish_stage(s, run_id=second.id, outcome=StageOutcome.succeeded)
    with session_scope(migrated_url) as s:
        history = repo.stage_history(s, job_id=job.id)
        assert [(h.stage, h.attempt, h.outcome, h.worker_host) for h in history] == [
            ("init", 1, "lost", "w1"), ("init", 2, "succeeded", "w2")]
        assert history[1].seconds >= 0
        repo.cancel_job(s, job_id=job.id)
    with session_scope(migrated_url) as s:
        assert repo.write_progress(s, job_id=job.id, token="t", progress=0.5, message="m",
                                   lease_seconds=60) == "canceled"
        assert repo.get_job(s, job_id=job.id).progress == 0.0  # as the second start left it


def test_stale_queued_jobs_and_single_claim(migrated_url):
    now = utcnow()
    old = now - dt.timedelta(minutes=10)
    with session_scope(migrated_url) as s:
        never_enqueued = _job(s, None, created_at=old)
        fresh = _job(s, None)  # committed a moment ago, its enqueue may still be on the way
        enqueued_long_ago = _job(s, None, created_at=old, enqueued_at=old)
        running = _job(s, None, created_at=old, status="running")
    cutoff = now - dt.timedelta(minutes=1)
    with session_scope(migrated_url) as s:
        stale = {j.id for j in repo.stale_queued_jobs(s, enqueued_before=cutoff)}
        assert stale == {never_enqueued.id, enqueued_long_ago.id}
        assert fresh.id not in stale and running.id not in stale
        assert repo.claim_stale_queued(s, job_id=never_enqueued.id, enqueued_before=cutoff)
        assert not repo.claim_stale_queued(s, job_id=never_enqueued.id, enqueued_before=cutoff)


def test_artifacts_are_upserted_and_jobs_deleted_with_their_rows(migrated_url):
    from store.artifacts import ArtifactInfo

    with session_scope(migrated_url) as s:
        job = _job(s, None)
        repo.record_artifacts(s, job_id=job.id, stage="init", infos=[
            ArtifactInfo("rig.glb", 10, "model/gltf-binary", "a" * 64, 0.0),
            ArtifactInfo("init.json", 3, "application/json", "b" * 64, 0.0)])
        repo.record_artifacts(s, job_id=job.id, stage="init", infos=[
            ArtifactInfo("rig.glb", 12, "model/gltf-binary", "c" * 64, 0.0)])
    with session_scope(migrated_url) as s:
        rows = repo.list_artifacts(s, job_id=job.id)
        assert [(a.name, a.size, a.checksum[0]) for a in rows] == [("init.json", 3, "b"), ("rig.glb", 12, "c")]
        assert repo.get_artifact(s, job_id=job.id, name="rig.glb").media_type == "model/gltf-binary"
        repo.delete_job(s, job_id=job.id)
    with session_scope(migrated_url) as s:
        assert repo.get_job(s, job_id=job.id) is None and repo.list_artifacts(s, job_id=job.id) == []


def test_stalled_running_jobs_are_those_between_stages_with_no_live_lease(migrated_url):
    now = utcnow()
    old = now - dt.timedelta(minutes=5)
    with session_scope(migrated_url) as s:
        between = _job(s, None, status="running")
        mid_stage = _job(s, None, status="running")
        leased = _job(s, None, status="running")
        for job, lease in [(between, -1), (mid_stage, -1), (leased, 600)]:
            assert repo.acquire_lease(s, job_id=job.id, token="t", seconds=lease)
            run = repo.start_stage(s, job_id=job.id, stage="init", worker_host="w", task_id=None,
                                   progress=0.0, token="t")
            if job is not mid_stage:
                repo.finish_stage(s, run_id=run.id, outcome=StageOutcome.succeeded)
        s.flush()
        for job in (between, mid_stage, leased):
            s.refresh(job)
            job.updated_at = old
    cutoff = now - dt.timedelta(minutes=1)
    with session_scope(migrated_url) as s:
        assert [j.id for j in repo.stalled_running_jobs(s, updated_before=cutoff)] == [between.id]
        assert repo.finished_stages(s, job_id=between.id) == {"init"}
        assert repo.claim_stalled_running(s, job_id=between.id, updated_before=cutoff)
        assert not repo.claim_stalled_running(s, job_id=between.id, updated_before=cutoff)


def test_read_owned_job_matches_the_orm_rows_and_checks_the_key(migrated_url):
    """The API's Core read path gives what the ORM gives, with auth and ownership in one read."""
    from store.artifacts import ArtifactInfo
    from store.db import read_only_engine

    t0 = utcnow() - dt.timedelta(minutes=5)
    with session_scope(migrated_url) as s:
        alice, alice_token = repo.create_api_key(s, name="alice")
        bob, bob_token = repo.create_api_key(s, name="bob")
        revoked, revoked_token = repo.create_api_key(s, name="gone")
        older = _job(s, bob.id, created_at=t0)
        queued = _job(s, alice.id, created_at=t0 + dt.timedelta(seconds=1))
        running = _job(s, alice.id, created_at=t0 + dt.timedelta(seconds=2))
        ids = {"older": older.id, "queued": queued.id, "running": running.id}
        repo.acquire_lease(s, job_id=running.id, token="w", seconds=60)
        first = repo.start_stage(s, job_id=running.id, stage="init", worker_host="h",
                                 task_id=None, progress=0.0, token="w")
        repo.finish_stage(s, run_id=first.id, outcome=StageOutcome.succeeded)
        repo.start_stage(s, job_id=running.id, stage="optimize", worker_host="h", task_id=None,
                         progress=0.3, token="w")
        repo.record_artifacts(s, job_id=running.id, stage="init", infos=[
            ArtifactInfo("rig.glb", 10, "model/gltf-binary", "a" * 64, 0.0),
            ArtifactInfo("init.json", 3, "application/json", "b" * 64, 0.0)])
        repo.revoke_api_key(s, key=str(revoked.id))
    alice_hash = repo.hash_token(alice_token)
    with read_only_engine(migrated_url).connect() as c:
        owner, record = repo.read_owned_job(c, job_id=ids["running"], key_hash=alice_hash)
        _, waiting = repo.read_owned_job(c, job_id=ids["queued"], key_hash=alice_hash)
        foreign = repo.read_owned_job(c, job_id=ids["older"], key_hash=alice_hash)
        missing = repo.read_owned_job(c, job_id=uuid.uuid4(), key_hash=alice_hash)
        bad_key = repo.read_owned_job(c, job_id=ids["running"], key_hash=repo.hash_token("s2m_x"))
        gone = repo.read_owned_job(c, job_id=ids["running"], key_hash=repo.hash_token(revoked_token))
        _, bobs = repo.read_owned_job(c, job_id=ids["older"], key_hash=repo.hash_token(bob_token))
    with session_scope(migrated_url) as s:
        row = repo.get_job_details(s, job_id=ids["running"])
        expected = repo.JobRecord.from_job(row, None)
    assert owner == alice.id and record == expected
    assert [a.name for a in record.artifacts] == ["init.json", "rig.glb"]
    assert [(r.stage, r.outcome) for r in record.stage_runs] == [("init", "succeeded"),
                                                                  ("optimize", "running")]
    assert record.stage_runs[0].seconds >= 0 and record.stage_runs[1].seconds is None
    assert record.created_at.tzinfo is not None and record.status == "running"
    assert record.queue_position is None
    assert waiting.queue_position == 2 and bobs.queue_position == 1  # bob's job is older
    assert waiting.artifacts == () and waiting.stage_runs == ()
    assert foreign == (alice.id, None) and missing == (alice.id, None)  # a 404, not a 401
    assert bad_key == (None, None) and gone == (None, None)              # 401
