"""Worker benchmark: jobs per minute with 1 and 2 worker processes, the share of a job's wall time
spent outside `pipeline`, and the time from enqueue to the first task starting.

Real Redis and PostgreSQL (a scratch database, dropped afterwards), real `sketch2motion worker`
processes, the real pipeline. Prints markdown tables.

    .venv/bin/python bench/worker.py                       # default CPU pipeline options
    .venv/bin/python bench/worker.py --small --jobs 4      # quick look with tiny options
    S2M_BENCH_CODE=../baseline ../baseline/.venv/bin/python bench/worker.py   # other code's workers
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# The checkout whose workers are measured (run with that checkout's interpreter).
sys.path.insert(0, os.environ.get("S2M_BENCH_CODE", str(REPO)))

SMALL = {"frames": 12, "optimize": {"iterations": 5}, "render": {"size": 96, "supersample": 1}}


def _input(tmp: Path) -> tuple[Path, str]:
    for candidate in [REPO / "examples" / "drawings" / "dog.png",
                      REPO.parent / "shared" / "data" / "drawings" / "char1" / "texture.png"]:
        if candidate.exists():
            return candidate, "sketch"
    from pipeline.io.gltf_export import export_glb
    from tools.synthetic import make_rig

    path = tmp / "dog.glb"
    export_glb(make_rig("quadruped"), path)
    return path, "mesh"


def _job_times(settings, job_id, sent_at_wall: float) -> dict:
    from store import repository as repo
    from store.db import session_scope

    with session_scope(settings.database_url) as s:
        job = repo.get_job(s, job_id=job_id)
        runs = repo.stage_history(s, job_id=job_id)
        first_start = min(r.started_at for r in runs).timestamp()
        finished = job.finished_at.timestamp()
        status = job.status
    workdir = Path(settings.artifact_root) / str(job_id)
    inside = sum(json.loads((workdir / ".stages" / f"{stage}.json").read_text())["seconds"]
                 for stage in ("init", "optimize", "secondary", "render"))
    wall = finished - sent_at_wall
    return {"status": status, "latency_ms": (first_start - sent_at_wall) * 1000, "wall": wall,
            "pipeline": inside, "outside_share": (wall - inside) / wall, "finished": finished}


def _wait_all(settings, job_ids, timeout: float) -> None:
    from store import repository as repo
    from store.db import session_scope

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with session_scope(settings.database_url) as s:
            if all(repo.get_job(s, job_id=j).is_terminal for j in job_ids):
                return
        time.sleep(0.05)
    raise SystemExit("jobs did not finish in time")


def _submit(settings, upload, kind, options):
    from worker.jobs import submit_job

    job, _ = submit_job(upload=upload, kind=kind, prompt="a dog running happily", options=options,
                        owner_id=None, settings=settings, enqueue=False)
    from worker.tasks import enqueue_job

    sent = time.time()  # the row is committed; this is the moment the chain goes to the broker
    enqueue_job(job.id, settings=settings)
    return job.id, sent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=4, help="jobs per throughput run")
    parser.add_argument("--sequential", type=int, default=3, help="one-at-a-time jobs for latency/overhead")
    parser.add_argument("--small", action="store_true", help="tiny options instead of the defaults")
    parser.add_argument("--timeout", type=float, default=3600.0)
    args = parser.parse_args()

    import psycopg

    from pipeline.config import AnimateOptions
    from store.db import dispose_engines, upgrade_database
    from tests.store.database import PG_ADMIN_URL
    from tests.store.database import sqlalchemy_url as _sqlalchemy_url
    from tests.worker.conftest import ServiceEnv
    from worker.celery_app import reconfigure, warm_up_producer

    options = AnimateOptions.parse(SMALL if args.small else None)
    tmp = Path(tempfile.mkdtemp(prefix="s2m-bench-"))
    database = f"s2m_bench_{uuid.uuid4().hex[:10]}"
    admin = psycopg.connect(PG_ADMIN_URL, autocommit=True)
    admin.execute(f'CREATE DATABASE "{database}"')
    env = ServiceEnv(tmp, _sqlalchemy_url(PG_ADMIN_URL, database=database), redis_db=14,
                     S2M_LEASE_SECONDS="30", S2M_PROGRESS_INTERVAL_S="0.25",
                     S2M_BROKER_VISIBILITY_TIMEOUT_S="7200")
    settings = env.settings()
    upgrade_database(settings.database_url)
    reconfigure(settings)
    warm_up_producer()  # as a long-running sender (the API) would be
    upload, kind = _input(tmp)
    rows = []
    try:
        # Latency and overhead: one idle worker, one job at a time.
        env.start_worker()
        sequential = []
        for _ in range(args.sequential):
            job_id, sent = _submit(settings, upload, kind, options)
            _wait_all(settings, [job_id], args.timeout)
            sequential.append(_job_times(settings, job_id, sent))
        # Throughput with 1 and 2 worker processes (separate `sketch2motion worker` processes).
        for workers in (1, 2):
            while len([w for w in env.workers if w.process.poll() is None]) < workers:
                env.start_worker()
            t0 = time.time()
            batch = [_submit(settings, upload, kind, options) for _ in range(args.jobs)]
            _wait_all(settings, [j for j, _ in batch], args.timeout)
            times = [_job_times(settings, j, sent) for j, sent in batch]
            span = max(t["finished"] for t in times) - t0
            rows.append((workers, args.jobs, span, args.jobs / span * 60.0,
                         all(t["status"] == "succeeded" for t in times)))
    finally:
        env.stop_all()
        dispose_engines()
        admin.execute(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)')
        admin.close()
        shutil.rmtree(tmp, ignore_errors=True)

    label = "small options " + json.dumps(SMALL) if args.small else "default options"
    print(f"\nmachine: {os.cpu_count()}-core CPU; input: {kind} {upload.name}; {label}\n")
    print("| worker processes | jobs | wall (s) | jobs / minute | all succeeded |")
    print("| --- | --- | --- | --- | --- |")
    for workers, jobs, span, per_minute, ok in rows:
        print(f"| {workers} | {jobs} | {span:.1f} | {per_minute:.2f} | {ok} |")
    print("\n| sequential job | wall (s) | inside pipeline (s) | outside share | enqueue → first task (ms) |")
    print("| --- | --- | --- | --- | --- |")
    for i, t in enumerate(sequential, 1):
        print(f"| {i} | {t['wall']:.2f} | {t['pipeline']:.2f} | {t['outside_share'] * 100:.2f} % | "
              f"{t['latency_ms']:.0f} |")
    print(f"\nmedian outside share {statistics.median(t['outside_share'] for t in sequential) * 100:.2f} % "
          f"(target < 5 %); median enqueue → first task "
          f"{statistics.median(t['latency_ms'] for t in sequential):.0f} ms (target < 200 ms)")


if __name__ == "__main__":
    main()
