"""The task logic of `worker.execution` in-process, against the stage contract (fake stages), and
the artifact store. The real pipeline in real worker processes is in test_processes.py."""

from __future__ import annotations

import json
import threading
import uuid
from pathlib import Path

import pytest

from store import repository as repo
from store.artifacts import ArtifactNotFound, LocalArtifactStore, check_name, sha256_file
from store.db import session_scope
from store.settings import STAGE_NAMES
from pipeline.stages import job_fraction
from tests.worker import fake_stages
from worker.execution import Outcome, StageContext, run_stage_delivery


def _queued_job(ctx: StageContext, prompt: str = "a dog running") -> uuid.UUID:
    job_id = uuid.uuid4()
    with ctx.store.workdir(job_id) as workdir:
        (workdir / "job.json").write_text(json.dumps({"prompt": prompt}))
    with session_scope(ctx.settings.database_url) as s:
        repo.create_job(s, job_id=job_id, owner_id=None, prompt=prompt, options={}, input_kind="sketch",
                        input_name="input/upload.img", input_checksum="0" * 64)
    return job_id


def _work_log(ctx, job_id) -> list[str]:
    path = ctx.store.job_dir(job_id) / "work.log"
    return path.read_text().split() if path.exists() else []


def _history(ctx, job_id):
    with session_scope(ctx.settings.database_url) as s:
        return [(r.stage, r.attempt, r.outcome) for r in repo.stage_history(s, job_id=job_id)]


def _job(ctx, job_id):
    with session_scope(ctx.settings.database_url) as s:
        return repo.get_job(s, job_id=job_id)


def test_job_fraction_fills_the_bar_stage_by_stage():
    assert job_fraction("init", 0.0) == 0.0
    assert job_fraction("init", 1.0) == pytest.approx(0.25)
    assert job_fraction("optimize", 0.5) == pytest.approx(0.25 + 0.225)
    assert job_fraction("render", 1.0) == pytest.approx(1.0)
    assert job_fraction("render", 7.0) == 1.0


def test_all_stages_succeed_with_artifacts_and_history(ctx):
    job_id = _queued_job(ctx)
    outcomes = [run_stage_delivery(ctx, stage, str(job_id)) for stage in STAGE_NAMES]
    assert outcomes == [Outcome.continue_chain] * 3 + [Outcome.stop_chain]
    job = _job(ctx, job_id)
    assert (job.status, job.progress, job.stage, job.attempts) == ("succeeded", 1.0, "render", 4)
    assert job.lease_token is None and job.finished_at >= job.started_at
    assert _history(ctx, job_id) == [(s, 1, "succeeded") for s in STAGE_NAMES]
    with session_scope(ctx.settings.database_url) as s:
        artifacts = {a.name: a for a in repo.list_artifacts(s, job_id=job_id)}
    assert sorted(artifacts) == sorted(["rig.glb", "init.json", "motion.npz", "secondary.npz",
                                        "animation.glb", "report.json"])
    glb = ctx.store.path(job_id, "animation.glb")
    assert artifacts["animation.glb"].checksum == sha256_file(glb)
    assert artifacts["animation.glb"].size == glb.stat().st_size
    assert artifacts["animation.glb"].media_type == "model/gltf-binary"
    assert (artifacts["report.json"].stage, artifacts["report.json"].media_type) == ("render", "application/json")


def test_redelivery_of_a_done_stage_does_no_work(ctx):
    job_id = _queued_job(ctx)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.continue_chain
    # Redelivered before the chain moved on (the ack was lost): skip the work, continue the chain.
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.continue_chain
    assert run_stage_delivery(ctx, "optimize", str(job_id)) is Outcome.continue_chain
    # A stale duplicate once a later stage has started: stop, so the chain is not doubled.
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    assert _work_log(ctx, job_id) == ["init", "optimize"]
    assert _history(ctx, job_id) == [("init", 1, "succeeded"), ("init", 2, "skipped"),
                                     ("optimize", 1, "succeeded")]


def test_input_error_fails_the_job_with_its_code(ctx):
    job_id = _queued_job(ctx, prompt="fail-input")
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    job = _job(ctx, job_id)
    assert (job.status, job.error_code, job.error_message) == ("failed", "no_shape_found", "the drawing is blank")
    assert _history(ctx, job_id) == [("init", 1, "failed")]
    assert run_stage_delivery(ctx, "optimize", str(job_id)) is Outcome.stop_chain  # nothing more runs
    assert _history(ctx, job_id) == [("init", 1, "failed")]


def test_cancel_stops_the_stage_at_its_next_progress_call(ctx, monkeypatch):
    job_id = _queued_job(ctx)
    seen = []

    def cancel_on_second_call(original):
        def progress_spy(self, fraction, message=""):
            seen.append(fraction)
            if len(seen) == 2:
                with session_scope(ctx.settings.database_url) as s:
                    repo.cancel_job(s, job_id=job_id)
            return original(self, fraction, message)
        return progress_spy

    from worker import execution
    monkeypatch.setattr(execution._ProgressWriter, "__call__",
                        cancel_on_second_call(execution._ProgressWriter.__call__))
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    assert seen == [0.0, 0.25]  # the stage got no further than the call that saw the cancel
    assert _job(ctx, job_id).status == "canceled" and _job(ctx, job_id).lease_token is None
    assert _history(ctx, job_id) == [("init", 1, "canceled")]
    assert not (ctx.store.job_dir(job_id) / "rig.glb").exists()


def test_live_lease_held_elsewhere_means_retry_later(ctx):
    job_id = _queued_job(ctx)
    with session_scope(ctx.settings.database_url) as s:
        assert repo.acquire_lease(s, job_id=job_id, token="other-worker", seconds=60)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.retry_later
    assert _work_log(ctx, job_id) == []
    with session_scope(ctx.settings.database_url) as s:
        repo.acquire_lease(s, job_id=job_id, token="other-worker", seconds=-1)  # it died: lease lapsed
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.continue_chain


def test_a_stage_that_keeps_killing_its_worker_fails_the_job(ctx):
    job_id = _queued_job(ctx)
    with session_scope(ctx.settings.database_url) as s:
        for _ in range(ctx.settings.max_stage_attempts):  # attempts that never finished
            repo.acquire_lease(s, job_id=job_id, token="dead", seconds=-1)
            repo.start_stage(s, job_id=job_id, stage="init", worker_host="dead", task_id=None,
                             progress=0.0, token="dead")
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    job = _job(ctx, job_id)
    assert (job.status, job.error_code) == ("failed", "worker_lost")
    assert [o for _, _, o in _history(ctx, job_id)] == ["lost"] * 3


def test_heartbeat_keeps_the_lease_alive_during_a_long_stage(ctx, monkeypatch):
    monkeypatch.setenv("FAKE_STAGE_STEPS", "1")
    monkeypatch.setenv("FAKE_STAGE_DELAY", "1.2")
    ctx.settings = ctx.settings.model_copy(update={"lease_seconds": 0.6, "progress_interval_s": 10.0})
    job_id = _queued_job(ctx)
    stolen = []

    def try_to_steal():  # mid-stage, after the first lease would have lapsed without renewal
        threading.Event().wait(0.9)
        with session_scope(ctx.settings.database_url) as s:
            stolen.append(repo.acquire_lease(s, job_id=job_id, token="thief", seconds=60))

    thief = threading.Thread(target=try_to_steal)
    thief.start()
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.continue_chain
    thief.join()
    assert stolen == [False]


# --- artifact store -----------------------------------------------------------------------------

def test_store_put_is_atomic_and_round_trips(tmp_path):
    store = LocalArtifactStore(tmp_path)
    job_id = uuid.uuid4()
    info = store.put(job_id, "report.json", b'{"a": 1}')
    assert (info.size, info.media_type) == (8, "application/json")
    assert store.open(job_id, "report.json").read() == b'{"a": 1}'

    class Exploding:
        def __init__(self):
            self.calls = 0

        def read(self, n=-1):
            self.calls += 1
            if self.calls > 1:
                raise OSError("disk gone")
            return b"partial"

    with pytest.raises(OSError):
        store.put(job_id, "report.json", Exploding())
    assert store.open(job_id, "report.json").read() == b'{"a": 1}'  # old content intact
    assert [p.name for p in store.job_dir(job_id).iterdir()] == ["report.json"]  # no temp left
    source = tmp_path / "src.bin"
    source.write_bytes(b"x" * 3_000_000)
    assert store.put(job_id, "preview.mp4", source).checksum == sha256_file(source)
    assert [i.name for i in store.list(job_id)] == ["preview.mp4", "report.json"]
    store.delete(job_id, "report.json")
    with pytest.raises(ArtifactNotFound):
        store.stat(job_id, "report.json")
    assert store.job_ids() == [str(job_id)]
    store.delete(job_id)
    assert store.list(job_id) == [] and store.job_ids() == []


@pytest.mark.parametrize("name", ["../etc/passwd", "a/b.png", ".hidden", "", "x" * 80, "a b.png", "ü.png"])
def test_store_rejects_names_that_could_escape(tmp_path, name):
    with pytest.raises(ValueError):
        check_name(name)
    with pytest.raises(ValueError):
        LocalArtifactStore(tmp_path).put(uuid.uuid4(), name, b"x")


def test_store_rejects_job_ids_that_are_not_uuids(tmp_path):
    store = LocalArtifactStore(tmp_path)
    for bad in ["..", "../x", "/tmp", "abc"]:
        with pytest.raises(ValueError):
            store.job_dir(bad)
    assert store.job_dir(str(uuid.UUID(int=5)).upper()) == Path(tmp_path).resolve() / str(uuid.UUID(int=5))


def test_transient_errors_propagate_for_celery_to_retry(ctx, monkeypatch):
    import sqlalchemy.exc


    def database_blip(stage, workdir, progress=None):
        raise sqlalchemy.exc.OperationalError("SELECT 1", {}, Exception("connection reset"))

    job_id = _queued_job(ctx)
    monkeypatch.setattr(fake_stages, "run_stage", database_blip)
    with pytest.raises(sqlalchemy.exc.OperationalError):
        run_stage_delivery(ctx, "init", str(job_id))
    job = _job(ctx, job_id)
    assert job.status == "running" and job.error_code is None and job.lease_token is None
    assert _history(ctx, job_id) == [("init", 1, "failed")]
    monkeypatch.undo()
    monkeypatch.setenv("FAKE_STAGE_DELAY", "0")
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.continue_chain  # the retry


def test_unexpected_errors_fail_the_job_without_a_traceback(ctx, monkeypatch):
    from pipeline.errors import SimulationDivergedError

    def diverge(stage, workdir, progress=None):
        raise SimulationDivergedError("NaN in /secret/path at step 3")

    job_id = _queued_job(ctx)
    monkeypatch.setattr(fake_stages, "run_stage", diverge)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    job = _job(ctx, job_id)
    assert (job.status, job.error_code) == ("failed", "simulation_diverged")
    assert job.error_message == "the init stage failed (SimulationDivergedError)"


def test_a_job_whose_files_vanished_fails_instead_of_hanging(ctx):
    job_id = _queued_job(ctx)
    ctx.store.delete(job_id)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    job = _job(ctx, job_id)
    assert (job.status, job.error_code) == ("failed", "internal_error")
