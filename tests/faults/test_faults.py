"""Faults on a real deployment (tests/faults/cluster.py): PostgreSQL behind a proxy, a redis-server
of our own, `sketch2motion serve`, a `sketch2motion worker` killed with SIGKILL (supervisor, Celery
worker and pool at once) and restarted.

Each fault is injected five times, in separate trials: each trial submits a fresh job, waits until
it is at its position (queued, then running in init, optimize, secondary and render), injects the
fault and waits for that job, which must end ``succeeded`` with whole artifacts (every file served
matches the sha256 and size of the artifact list) within 2 minutes of the fault ending. A worker
whose consumer wedges is replaced by its own supervisor. Jobs that cannot succeed end with their
typed code: a stage that keeps killing its worker (``worker_lost``), MoSDS without a GPU worker
(``guidance_unavailable``, at submit and after a bounded wait), an over-budget request
(``job_too_costly``) and a full disk (``storage_full``). No job of the suite is left non-terminal.

The fake stages (tests/worker/fake_stages.py: each stage four steps of 0.15 s) keep the suite
short; test_real_stages.py repeats the lost-host trials on the real pipeline.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time

import pytest

from tests.api.conftest import drawing_png
from tests.faults.cluster import TERMINAL, Cluster, job_ids_in
from worker.execution import ATTEMPTS_DIR

pytestmark = [pytest.mark.services, pytest.mark.slow]
TRIALS = 5
RECOVERY_LIMIT_S = 120.0
SPACING_S = 0.6  # between the submissions of one set of jobs
# Where each of a fault's five trials finds its job: waiting in the queue, then in each stage.
TRIAL_POSITIONS = ("queued", "init", "optimize", "secondary", "render")
DATABASE_OUTAGES_S = (8.0, 11.0, 14.0, 17.0, 20.0)  # one per trial
DISK_BYTES = 48 << 20


@pytest.fixture(scope="module")
def disk(tmp_path_factory):
    """The artifact root: a 48 MiB tmpfs when the tests may mount one (root), else a directory
    (the full-disk test is then skipped)."""
    root = tmp_path_factory.mktemp("fault-artifacts")
    mounted = os.geteuid() == 0 and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={DISK_BYTES}", "tmpfs", str(root)],
        capture_output=True).returncode == 0
    yield root, mounted
    if mounted:
        subprocess.run(["umount", "-l", str(root)], check=False)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, disk):
    deployment = Cluster(tmp_path_factory.mktemp("faults"), artifact_root=disk[0],
                         extra_env={"FAKE_STAGE_STEPS": "4", "FAKE_STAGE_DELAY": "0.15"})
    try:
        yield deployment.start(workers=1, concurrency=TRIALS)
    finally:
        deployment.close()


@pytest.fixture(scope="module")
def upload() -> bytes:
    return drawing_png()


def _submit_set(cluster, upload, prompt: str = "a dog running happily", count: int = TRIALS) -> list[str]:
    ids = []
    for index in range(count):
        response = cluster.submit(upload, prompt=f"{prompt} {index}")
        assert response.status_code == 202, response.text
        ids.append(response.json()["id"])
        time.sleep(SPACING_S)
    return ids


def _assert_recovered(cluster, ids, fault_ended: float, worker_logs=True):
    jobs = cluster.wait(ids, RECOVERY_LIMIT_S + 10)
    report = []
    for job_id, job in jobs.items():
        delay = (job["finished_at"].timestamp() - fault_ended) if job["finished_at"] else None
        report.append((job_id[:8], job["status"], job["error_code"], delay, job["attempts"]))
    problems = [r for r in report if r[1] != "succeeded" or r[3] is None or r[3] > RECOVERY_LIMIT_S]
    logs = "\n".join(w.tail(3000) for w in cluster.workers) if problems and worker_logs else ""
    assert not problems, f"{problems}\n{logs}"
    for job_id in ids:
        assert cluster.whole_artifacts(job_id) == [], job_id
    return report


def _print_trials(fault: str, report) -> None:
    """One row per job: the stages whose attempts the fault cost, seconds from its end to done."""
    for job_id, status, _, delay, attempts in report:
        lost = ",".join(a[0] for a in attempts if a[2] == "lost") or "-"
        print(f"| {fault} | {job_id} | {status} | {lost} | {delay:.1f} |")


def _job_at(cluster, upload, position: str, label: str) -> str:
    """Submit a job and return its id once it is at ``position``: ``queued`` right after the
    submit, or a stage's name once that stage's attempt is running."""
    response = cluster.submit(upload, prompt=f"a dog running happily {label}")
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    deadline = time.monotonic() + 60
    while position != "queued":
        job = cluster.job(job_id)
        if any(stage == position and outcome == "running" for stage, _, outcome in job["attempts"]):
            break
        assert job["status"] not in TERMINAL and time.monotonic() < deadline, (position, job)
        time.sleep(0.05)
    return job_id


def _run_trials(cluster, upload, fault: str, inject) -> list[tuple]:
    """Five trials of one fault: each injects it afresh (``inject(trial)``) with a new job at the
    next of `TRIAL_POSITIONS`, and waits for that job, which must end ``succeeded`` with whole
    artifacts within `RECOVERY_LIMIT_S` of the fault's end. Returns one row per trial:
    (position, job id, status, seconds from the fault's end to done, stages of lost attempts)."""
    rows = []
    for trial, position in enumerate(TRIAL_POSITIONS):
        job_id = _job_at(cluster, upload, position, f"{fault} {trial}")
        inject(trial)
        fault_ended = time.time()
        job = cluster.wait([job_id], RECOVERY_LIMIT_S + 10)[job_id]
        delay = job["finished_at"].timestamp() - fault_ended if job["finished_at"] else None
        lost = [stage for stage, _, outcome in job["attempts"] if outcome == "lost"]
        rows.append((position, job_id, job["status"], delay, lost))
        ok = job["status"] == "succeeded" and delay is not None and delay <= RECOVERY_LIMIT_S
        assert ok, (rows[-1], job, "\n".join(w.tail(3000) for w in cluster.workers))
        assert cluster.whole_artifacts(job_id) == [], job_id
    for position, job_id, status, delay, lost in rows:
        print(f"| {fault} | {position} | {job_id[:8]} | {status} | {','.join(lost) or '-'} | {delay:.1f} |")
    return rows


def test_a_lost_worker_host_is_recovered_from_the_database(cluster, upload):
    def lose_the_host(_trial):
        worker = cluster.kill_worker()  # supervisor, Celery worker and pool at once: the host is gone
        time.sleep(2)
        worker.restart()

    rows = _run_trials(cluster, upload, "worker host lost", lose_the_host)
    # A job killed mid-stage lost exactly that stage's attempt, and the stage ran again.
    for position, _, _, _, lost in rows[1:]:
        assert lost == [position], rows


def test_a_database_outage_is_waited_out(cluster, upload):
    # Outages from twice to five times the lease: longer than the lease, the running attempt is
    # taken back by the sweeper once the database returns.
    _run_trials(cluster, upload, "database refusing connections",
                lambda trial: cluster.database_outage(DATABASE_OUTAGES_S[trial]))


def test_jobs_in_flight_survive_a_redis_restart(cluster, upload):
    # No persistence: every queued and unacknowledged message is gone.
    _run_trials(cluster, upload, "Redis restarted", lambda _trial: cluster.restart_redis(down_seconds=2.0))


def test_dropped_database_connections_are_reopened(cluster, upload):
    def terminate_connections(_trial):
        assert cluster.drop_database_connections() > 0  # pg_terminate_backend

    _run_trials(cluster, upload, "database connections terminated", terminate_connections)


def _celery_main_pid(worker) -> int:
    """The pid of the Celery worker the `sketch2motion worker` supervisor runs as its child."""
    import psutil

    children = psutil.Process(worker.proc.pid).children()
    assert len(children) == 1, children
    return children[0].pid


def test_a_wedged_consumer_is_replaced_by_its_supervisor(cluster, upload):
    worker = cluster.workers[0]
    supervisor, wedged_child = worker.proc.pid, _celery_main_pid(worker)
    # The first job's init stage wedges the consumer (its event loop blocks for good, as after
    # the soak's Redis restarts); two more jobs are in flight behind it.
    wedging = cluster.submit(upload, prompt="wedge-consumer")
    assert wedging.status_code == 202, wedging.text
    ids = [wedging.json()["id"], *_submit_set(cluster, upload, count=2)]
    deadline = time.monotonic() + 30
    while b"fake wedge" not in worker._log_since_start() and time.monotonic() < deadline:
        time.sleep(0.1)
    wedged_at = time.time()
    assert b"fake wedge" in worker._log_since_start(), worker.tail()
    report = _assert_recovered(cluster, ids, wedged_at)
    stall_s = float(cluster.env["S2M_WATCHDOG_STALL_S"])
    # The watchdog stopped the wedged child; the same supervisor started a fresh one by itself.
    log = worker._log_since_start()
    assert b"has not answered for" in log and b"starting a fresh one" in log, worker.tail()
    assert worker.alive and worker.proc.pid == supervisor and _celery_main_pid(worker) != wedged_child
    assert all(delay < stall_s + 60 for _, _, _, delay, _ in report), report
    for job_id in ids:  # every stage committed exactly once, however often it was attempted
        attempts = cluster.job(job_id)["attempts"]
        committed = sorted(stage for stage, _, outcome in attempts if outcome == "succeeded")
        assert committed == sorted(("init", "optimize", "secondary", "render")), attempts
    _print_trials("consumer wedged (watchdog)", report)


def test_a_stage_that_exhausts_its_attempts_fails_with_a_code(cluster, upload):
    response = cluster.submit(upload, prompt="crash-worker")
    job_id = response.json()["id"]
    job = cluster.wait([job_id], 120)[job_id]
    assert (job["status"], job["error_code"]) == ("failed", "worker_lost"), job
    optimize = [a for a in job["attempts"] if a[0] == "optimize"]
    assert len(optimize) == 3 and all(a[2] == "lost" for a in optimize), optimize


def test_mosds_without_a_gpu_worker_fails_fast(cluster, upload):
    import redis

    from worker import registry

    mosds = {"guidance": {"backend": "mosds"}}
    refused = cluster.submit(upload, options=mosds)
    assert (refused.status_code, refused.json()["code"]) == (503, "guidance_unavailable")
    # A GPU worker is seen, the job is accepted, then the worker disappears: bounded wait.
    client = redis.Redis.from_url(cluster.redis.url)
    try:
        registry.heartbeat(client, [cluster.env["S2M_QUEUE_PREFIX"] + "gpu"], "gpu-0@gone")
        accepted = cluster.submit(upload, options=mosds)
        assert accepted.status_code == 202, accepted.text
    finally:
        client.close()
    job_id = accepted.json()["id"]
    started = time.monotonic()
    job = cluster.wait([job_id], 60)[job_id]
    assert (job["status"], job["error_code"]) == ("failed", "guidance_unavailable"), job
    assert time.monotonic() - started < float(cluster.env["S2M_ROUTING_WAIT_S"]) + 15
    assert [a[0] for a in job["attempts"] if a[2] == "succeeded"] == ["init"]  # init ran on the CPU


def test_an_over_budget_request_is_refused_with_its_limit(cluster, upload):
    response = cluster.submit(upload, options={"frames": 240, "optimize": {"iterations": 5000},
                                               "render": {"size": 1080, "supersample": 4}})
    body = response.json()
    assert (response.status_code, body["code"]) == (422, "job_too_costly")
    assert "the limit is 600 s" in body["message"]


def test_a_full_disk_fails_submits_and_jobs_with_storage_full(cluster, upload, disk):
    root, mounted = disk
    if not mounted:
        pytest.skip("mounting a tmpfs needs root")
    before = {p.name for p in root.iterdir()}
    # A job whose outputs do not fit (64 MiB on a 48 MiB disk) fails with storage_full.
    job_id = cluster.submit(upload, prompt="big-output").json()["id"]
    job = cluster.wait([job_id], 60)[job_id]
    assert (job["status"], job["error_code"]) == ("failed", "storage_full"), job
    # Its partial outputs are gone by the time the failure is seen: the space is free again.
    assert not any((root / job_id / ATTEMPTS_DIR).glob("*"))
    # A disk too full for the next upload: 507, and no directory is left behind.
    filler = root / "filler"
    with open(filler, "wb") as out:
        out.write(b"\0" * max(shutil.disk_usage(root).free - (3 << 20), 0))
    try:
        response = cluster.submit(upload)
        assert (response.status_code, response.json()["code"]) == (507, "storage_full")
        with cluster.client() as client:
            storage = client.get("/readyz").json()["checks"]["storage"]
        assert storage["ok"] is False and storage["free_bytes"] < 4 << 20
        assert {p.name for p in root.iterdir()} == before | {job_id, "filler"}
    finally:
        filler.unlink()
    assert cluster.submit(upload).status_code == 202  # space again: accepted again


def test_no_job_of_the_suite_is_left_non_terminal(cluster):
    ids = [job_id for job_id, _ in job_ids_in(cluster)]
    jobs = cluster.wait(ids, 90)
    stuck = {job_id: job["status"] for job_id, job in jobs.items() if job["status"] not in TERMINAL}
    assert ids and not stuck, stuck
