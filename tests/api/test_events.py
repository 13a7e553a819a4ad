"""Server-sent events: progress while the row changes, then exactly one final status."""

from __future__ import annotations

import json
import threading
import time

from api.sse import format_event
from store import repository
from store.db import session_scope
from store.models import StageOutcome
from tests.api.test_jobs import post_job


def parse_sse(text: str) -> list[tuple[str, dict]]:
    events = []
    for block in text.split("\n\n"):
        fields = dict(line.split(": ", 1) for line in block.splitlines()
                      if ": " in line and not line.startswith(":"))
        if "event" in fields:
            events.append((fields["event"], json.loads(fields["data"])))
    return events


def test_format_event_is_one_frame():
    frame = format_event("progress", {"progress": 0.5, "message": "a\nb"}, 3)
    assert frame == 'event: progress\nid: 3\ndata: {"progress":0.5,"message":"a\\nb"}\n\n'
    assert parse_sse(frame) == [("progress", {"progress": 0.5, "message": "a\nb"})]


def drive_job(settings, job_id, steps, pause=0.15):
    """Play a worker: run one stage with the given progress values, then succeed."""
    url = settings.database_url
    time.sleep(pause)
    with session_scope(url) as session:
        assert repository.acquire_lease(session, job_id=job_id, token="t", seconds=30)
        run = repository.start_stage(session, job_id=job_id, stage="optimize", worker_host="test",
                                     task_id=None, progress=0.0, token="t")
    for fraction in steps:
        time.sleep(pause)
        with session_scope(url) as session:
            repository.write_progress(session, job_id=job_id, token="t", progress=fraction,
                                      message=f"optimize {fraction:.2f}", lease_seconds=30)
    time.sleep(pause)
    with session_scope(url) as session:
        repository.finish_stage(session, run_id=run.id, outcome=StageOutcome.succeeded)
        repository.mark_succeeded(session, job_id=job_id)


def test_events_deliver_progress_then_the_final_status(client, key, settings):
    job = post_job(client, key).json()
    worker = threading.Thread(target=drive_job, args=(settings, job["id"], [0.25, 0.5, 0.75]))
    worker.start()
    response = client.get(f"/v1/jobs/{job['id']}/events", headers=key.headers)
    worker.join()
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/event-stream")
    assert response.headers["cache-control"] == "no-cache"
    events = parse_sse(response.text)
    kinds = [kind for kind, _ in events]
    assert kinds[-1] == "status" and kinds.count("status") == 1
    assert set(kinds[:-1]) == {"progress"}
    progress = [data["progress"] for kind, data in events if kind == "progress"]
    assert progress == sorted(progress)  # never goes backwards
    assert {0.25, 0.5, 0.75} <= set(progress)
    assert events[0][1]["status"] == "queued"
    assert events[-1][1]["status"] == "succeeded" and events[-1][1]["progress"] == 1.0
    timings = client.get(f"/v1/jobs/{job['id']}", headers=key.headers).json()
    assert timings["timings"]["optimize"] > 0.3
    assert timings["stages"][0]["outcome"] == "succeeded"


def test_events_of_a_finished_job_are_one_status_event(client, key):
    job = post_job(client, key).json()
    client.delete(f"/v1/jobs/{job['id']}", headers=key.headers)
    response = client.get(f"/v1/jobs/{job['id']}/events", headers=key.headers)
    assert [(kind, data["status"]) for kind, data in parse_sse(response.text)] == [("status", "canceled")]
