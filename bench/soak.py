"""Soak run: jobs submitted at a steady rate while a random fault strikes every 30 s.

A real deployment (tests/faults/cluster.py: PostgreSQL behind a proxy, its own redis-server,
`sketch2motion serve`, two `sketch2motion worker` processes). First a fault-free baseline of
``--baseline`` jobs gives the typical submit-to-finish latency; then ``--jobs`` jobs are submitted
one every ``--every`` seconds while, every ``--fault-every`` seconds, one of

* ``worker kill``: SIGKILL of one worker's whole process group, restarted 2 s later;
* ``redis restart``: the broker stopped and started again without persistence (every queued and
  unacknowledged message lost);
* ``db connections dropped``: ``pg_terminate_backend`` of every connection the deployment holds;

is chosen at random (in shuffled rounds, so each kind strikes). Prints a markdown table: jobs
lost (not ``succeeded`` 2 minutes after the last fault), stages committed twice, artifacts whose
file does not match its recorded sha256, stage attempts repeated because of a fault, and p50/p99
of the added delay (a job's latency minus the baseline's median), and from the workers' logs
how often a supervisor replaced a wedged or failed worker and how often a reconnect went on past
kombu's failures on the lost connection.

    .venv/bin/python bench/soak.py                   # 100 jobs, fake stages (about 5 minutes)
    .venv/bin/python bench/soak.py --real --jobs 20  # the real pipeline with tiny options
"""

from __future__ import annotations

import argparse
import hashlib
import random
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.api.conftest import SMALL_OPTIONS, drawing_png  # noqa: E402
from tests.faults.cluster import TERMINAL, Cluster  # noqa: E402

FAULTS = ("worker kill", "redis restart", "db connections dropped")


def _inject(cluster: Cluster, fault: str, rng: random.Random) -> str:
    if fault == "worker kill":
        worker = rng.choice(cluster.workers)
        worker.kill()
        time.sleep(2)
        worker.restart()
        return f"{fault} ({worker.name})"
    if fault == "redis restart":
        cluster.restart_redis(down_seconds=1.0)
        return fault
    return f"{fault} ({cluster.drop_database_connections()})"


def _submit(cluster: Cluster, upload: bytes, options: dict | None, index: int,
            attempts: int = 60) -> tuple[str, float]:
    """Submit like a client would: retry 503 (Redis or the database briefly away) after a pause."""
    submitted = time.time()
    for _ in range(attempts):
        try:
            response = cluster.submit(upload, prompt=f"a dog running happily {index}", options=options)
        except Exception:  # the API's connection reset under a fault: retry
            time.sleep(0.5)
            continue
        if response.status_code == 202:
            return response.json()["id"], submitted
        time.sleep(0.5)
    raise RuntimeError(f"job {index} could not be submitted")


def _run_jobs(cluster, upload, options, count: int, every: float) -> list[tuple[str, float]]:
    jobs = []
    for index in range(count):
        jobs.append(_submit(cluster, upload, options, index))
        time.sleep(every)
    return jobs


def _latencies(cluster, jobs) -> dict[str, float | None]:
    out = {}
    for job_id, submitted in jobs:
        job = cluster.job(job_id)
        out[job_id] = (job["finished_at"].timestamp() - submitted
                       if job["status"] == "succeeded" and job["finished_at"] else None)
    return out


def _integrity(cluster, job_ids) -> tuple[int, int, int]:
    """(stages committed twice, artifacts not matching their record, attempts repeated)."""
    twice = mismatched = repeated = 0
    for job_id in job_ids:
        job = cluster.job(job_id)
        committed: dict[str, int] = {}
        for stage, _, outcome in job["attempts"]:
            committed[stage] = committed.get(stage, 0) + (outcome == "succeeded")
            repeated += outcome == "lost"
        twice += sum(n > 1 for n in committed.values())
        for name, (size, checksum) in job["artifacts"].items():
            path = cluster.artifact_root / job_id / name
            data = path.read_bytes() if path.exists() else b""
            mismatched += len(data) != size or hashlib.sha256(data).hexdigest() != checksum
    return twice, mismatched, repeated


def _worker_log_counts(cluster) -> tuple[int, int]:
    """(workers stopped by their watchdog or by an unrecoverable Celery error, and restarted by
    their supervisor; broker reconnects that went on past kombu's failures on the lost
    connection: an acknowledgement left on its channel, a close that could not hand messages
    back), from the workers' logs."""
    logs = b"".join(w.log_path.read_bytes() for w in cluster.workers if w.log_path.exists())
    return (logs.count(b"has not answered for") + logs.count(b"Unrecoverable error"),
            logs.count(b"broker connection was lost; not")
            + logs.count(b"could not hand its unacknowledged messages back"))


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=100)
    parser.add_argument("--baseline", type=int, default=20)
    parser.add_argument("--every", type=float, default=1.5, help="seconds between submissions")
    parser.add_argument("--fault-every", type=float, default=30.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--concurrency", type=int, default=3)
    parser.add_argument("--real", action="store_true", help="the real pipeline (tiny options)")
    parser.add_argument("--seed", type=int, default=17)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    root = Path(tempfile.mkdtemp(prefix="s2m-soak-"))
    cluster = Cluster(root, fake_stages=not args.real,
                      extra_env={"FAKE_STAGE_STEPS": "4", "FAKE_STAGE_DELAY": "0.25"})
    options = SMALL_OPTIONS if args.real else None
    upload = drawing_png()
    try:
        cluster.start(workers=args.workers, concurrency=args.concurrency)
        print(f"deployment up ({root}); baseline of {args.baseline} jobs", flush=True)
        baseline_jobs = _run_jobs(cluster, upload, options, args.baseline, args.every)
        cluster.wait([j for j, _ in baseline_jobs], 300)
        baseline = [v for v in _latencies(cluster, baseline_jobs).values() if v is not None]
        typical = statistics.median(baseline)
        print(f"baseline median latency {typical:.2f} s; soak of {args.jobs} jobs", flush=True)

        faults: list[tuple[float, str]] = []
        stop = threading.Event()

        def strike():
            # Shuffled rounds of the three faults: random order, but each kind strikes.
            order: list[str] = []
            while not stop.wait(args.fault_every):
                order = order or rng.sample(FAULTS, len(FAULTS))
                fault = order.pop()
                faults.append((time.time(), _inject(cluster, fault, rng)))
                print(f"  fault: {faults[-1][1]}", flush=True)

        striker = threading.Thread(target=strike, daemon=True)
        striker.start()
        soak_jobs = _run_jobs(cluster, upload, options, args.jobs, args.every)
        stop.set()
        striker.join()
        last_fault = faults[-1][0] if faults else time.time()
        ids = [j for j, _ in soak_jobs]
        deadline = max(0.0, last_fault + 120 - time.time())
        final = cluster.wait(ids, deadline + 60)
        latency = _latencies(cluster, soak_jobs)
        lost = [j for j, job in final.items() if job["status"] != "succeeded"]
        late = [j for j, job in final.items() if job["status"] == "succeeded"
                and job["finished_at"].timestamp() > last_fault + 120]
        twice, mismatched, repeated = _integrity(cluster, ids)
        restarts, unacked = _worker_log_counts(cluster)
        added = [v - typical for v in latency.values() if v is not None]
        counts = {f: sum(name.startswith(f) for _, name in faults) for f in FAULTS}
        print()
        print(f"{args.jobs} jobs, one every {args.every:g} s, {args.workers} workers × {args.concurrency}, "
              f"{'real pipeline (tiny options)' if args.real else 'fake stages (4 × 0.25 s)'}; faults: "
              + ", ".join(f"{n} {f}" for f, n in counts.items()))
        print()
        print("| jobs | succeeded | lost | finished > 2 min after the last fault | stages committed twice "
              "| artifacts not matching their sha256 | attempts repeated | baseline p50 latency s "
              "| added delay p50 s | added delay p99 s | worker restarts (watchdog, error) "
              "| lost-connection failures let go |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        print(f"| {len(ids)} | {len(ids) - len(lost)} | {len(lost)} | {len(late)} | {twice} | {mismatched} "
              f"| {repeated} | {typical:.2f} | {_percentile(added, 0.5):.2f} | {_percentile(added, 0.99):.2f} "
              f"| {restarts} | {unacked} |")
        stuck = [j for j, job in final.items() if job["status"] not in TERMINAL]
        if lost:
            print(f"\nlost: {[(j[:8], final[j]['status'], final[j]['error_code']) for j in lost]}; "
                  f"non-terminal: {len(stuck)}; logs in {root}")
    finally:
        cluster.close()


if __name__ == "__main__":
    main()
