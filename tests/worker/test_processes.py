"""Real `sketch2motion worker` processes on real Redis and PostgreSQL, running the real pipeline
with small options: whole jobs, progress on the row, duplicate delivery, cancel, InputError,
the sweeper, and SIGKILL of the worker in every stage."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import av
import numpy as np
import pytest
from PIL import Image, ImageDraw

from pipeline.config import AnimateOptions
from pipeline.stages import STAGE_OUTPUTS, STAGES
from store import repository as repo
from store.artifacts import sha256_file
from store.db import session_scope
from store.models import StageOutcome
from tests.worker.conftest import make_services
from worker.jobs import cancel, submit_job
from worker.sweeper import sweep_once
from worker.tasks import enqueue_job

pytestmark = [pytest.mark.services, pytest.mark.slow]

SMALL = {"frames": 12, "optimize": {"iterations": 5}, "render": {"size": 96, "supersample": 1},
         "rig": {"working_size": 256, "face_budget": 1500}}
SHARED_DRAWING = Path(__file__).resolve().parents[3] / "shared" / "data" / "drawings" / "char1" / "texture.png"


def _options(**changes) -> AnimateOptions:
    merged = json.loads(json.dumps(SMALL))
    for group, value in changes.items():
        merged[group] = {**merged.get(group, {}), **value} if isinstance(value, dict) else value
    return AnimateOptions.parse(merged)


@pytest.fixture(scope="module")
def services(tmp_path_factory, pg_database):
    env, settings = make_services(tmp_path_factory, pg_database, S2M_BROKER_VISIBILITY_TIMEOUT_S="10")
    env.start_worker()
    yield env, settings
    env.stop_all()


@pytest.fixture(scope="module")
def drawing(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("inputs") / "drawing.png"
    if SHARED_DRAWING.exists():
        shutil.copy(SHARED_DRAWING, path)
        return path
    # A chunky figure in dark ink on white: head, body, two arms, two legs.
    image = Image.new("RGB", (256, 320), "white")
    pen = ImageDraw.Draw(image)
    pen.ellipse((98, 20, 158, 80), fill=(40, 40, 60))
    pen.rounded_rectangle((93, 78, 163, 190), 20, fill=(40, 40, 60))
    pen.line((98, 100, 40, 170), fill=(40, 40, 60), width=22)
    pen.line((158, 100, 216, 170), fill=(40, 40, 60), width=22)
    pen.line((110, 185, 95, 300), fill=(40, 40, 60), width=26)
    pen.line((146, 185, 161, 300), fill=(40, 40, 60), width=26)
    image.save(path)
    return path


@pytest.fixture(scope="module")
def rigged_glb(tmp_path_factory) -> Path:
    from pipeline.io.gltf_export import export_glb
    from tools.synthetic import make_rig

    path = tmp_path_factory.mktemp("inputs") / "dog.glb"
    export_glb(make_rig("quadruped"), path)
    return path


def _wait(predicate, timeout: float, interval: float = 0.05, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def _row(settings, job_id):
    with session_scope(settings.database_url) as s:
        job = repo.get_job(s, job_id=job_id)
        history = [(r.stage, r.outcome, r.worker_host) for r in repo.stage_history(s, job_id=job_id)]
        artifacts = {a.name: (a.size, a.checksum, a.media_type) for a in repo.list_artifacts(s, job_id=job_id)}
    return job, history, artifacts


def _wait_done(settings, job_id, timeout=180.0, env=None):
    def finished():
        job = _row(settings, job_id)[0]
        return job if job.is_terminal else None
    try:
        return _wait(finished, timeout, 0.1, f"job {job_id} to finish")
    except AssertionError:
        logs = "\n".join(w.tail(3000) for w in (env.workers if env else []))
        raise AssertionError(f"job {job_id} did not finish: {_row(settings, job_id)[1]}\n{logs}") from None


def _assert_whole_artifacts(settings, job_id, artifacts, kind="sketch"):
    workdir = Path(settings.artifact_root) / str(job_id)
    expected = {name for stage in STAGES for name in STAGE_OUTPUTS[stage]}
    if kind == "mesh":
        # a drawing's silhouette, joints and pictures
        expected -= {"mask.png", "joints.json", "input.png", "input_thumbnail.png"}
    options = AnimateOptions.parse(json.loads((workdir / "job.json").read_text())["options"])
    if not options.render.webm:
        expected -= {"preview.webm"}                          # written on request only
    assert set(artifacts) == expected
    for name, (size, checksum, _) in artifacts.items():
        assert (workdir / name).stat().st_size == size and sha256_file(workdir / name) == checksum, name
    assert not [p.name for p in workdir.iterdir() if "tmp" in p.name or p.name.endswith(".part")]
    with open(workdir / "animation.glb", "rb") as f:
        magic, version, length = np.frombuffer(f.read(12), dtype="<u4")
    assert (magic, version, length) == (0x46546C67, 2, artifacts["animation.glb"][0])
    from tools.gltf_validator import error_messages, validate_glb, validator_available
    if validator_available():
        assert error_messages(validate_glb(workdir / "animation.glb")) == []
    with av.open(str(workdir / "preview.mp4")) as video:
        frames = [frame.to_ndarray(format="rgb24") for frame in video.decode(video=0)]
    assert len(frames) == options.frames and frames[0].shape[:2] == (options.render.size,) * 2
    report = json.loads((workdir / "report.json").read_text())
    assert isinstance(report, dict) and report
    assert artifacts["animation.glb"][2] == "model/gltf-binary" and artifacts["preview.mp4"][2] == "video/mp4"


def test_drawing_job_runs_all_stages_with_progress_visible_on_the_row(services, drawing):
    env, settings = services
    job, created = submit_job(upload=drawing, kind="sketch", prompt="a person waving hello",
                              options=_options(), owner_id=None, settings=settings)
    assert created
    seen = []

    def observe():
        row = _row(settings, job.id)[0]
        seen.append((row.status, row.stage, round(row.progress, 4), row.message))
        return row.is_terminal

    _wait(observe, 180.0, 0.02, "the drawing job")
    final, history, artifacts = _row(settings, job.id)
    assert (final.status, final.progress, final.error_code) == ("succeeded", 1.0, None), history
    assert [(s, o) for s, o, _ in history] == [(s, "succeeded") for s in STAGES]
    running = [(stage, p) for status, stage, p, _ in seen if status == "running"]
    assert {stage for stage, _ in running} >= {"init", "optimize"}  # the short ones may slip by
    assert any(0.0 < p < 1.0 for _, p in running)
    progress = [p for _, p in running]
    assert progress == sorted(progress)  # never goes backwards
    assert any(message.startswith(("init:", "optimize:")) for status, _, _, message in seen if status == "running")
    _assert_whole_artifacts(settings, job.id, artifacts)


def test_rigged_glb_job_delivered_twice_does_the_work_once(services, rigged_glb):
    env, settings = services
    job, _ = submit_job(upload=rigged_glb, kind="mesh", prompt="a dog running happily",
                        options=_options(), owner_id=None, settings=settings)
    enqueue_job(job.id, settings=settings)  # every stage's task is now delivered twice
    final = _wait_done(settings, job.id, env=env)
    _, history, artifacts = _row(settings, job.id)
    assert final.status == "succeeded", history
    for stage in STAGES:
        outcomes = [o for s, o, _ in history if s == stage]
        assert outcomes.count("succeeded") == 1, history
        assert set(outcomes) <= {"succeeded", "skipped"}
    _assert_whole_artifacts(settings, job.id, artifacts, kind="mesh")
    markers = {s: json.loads((Path(settings.artifact_root) / str(job.id) / ".stages" / f"{s}.json").read_text())
               for s in STAGES}
    # A late duplicate of a finished job changes nothing.
    enqueue_job(job.id, settings=settings)
    time.sleep(1.5)
    _, history_after, artifacts_after = _row(settings, job.id)
    assert (history_after, artifacts_after) == (history, artifacts)
    assert markers == {s: json.loads((Path(settings.artifact_root) / str(job.id) / ".stages" / f"{s}.json")
                                     .read_text()) for s in STAGES}


def test_input_error_fails_the_job_with_its_code(services, tmp_path):
    env, settings = services
    blank = tmp_path / "blank.png"
    Image.new("RGB", (200, 200), "white").save(blank)
    job, _ = submit_job(upload=blank, kind="sketch", prompt="a dog running", options=_options(),
                        owner_id=None, settings=settings)
    final = _wait_done(settings, job.id, timeout=60, env=env)
    _, history, artifacts = _row(settings, job.id)
    assert (final.status, final.error_code) == ("failed", "no_shape_found")
    assert final.error_message and "Traceback" not in final.error_message
    assert [(s, o) for s, o, _ in history] == [("init", "failed")] and artifacts == {}


def test_cancel_mid_optimize_ends_canceled_and_frees_the_worker(services, rigged_glb):
    env, settings = services
    job, _ = submit_job(upload=rigged_glb, kind="mesh", prompt="a dog running happily",
                        options=_options(optimize={"iterations": 5000}), owner_id=None, settings=settings)

    def optimizing():
        row = _row(settings, job.id)[0]
        return row.stage == "optimize" and row.progress > 0.25 and row.message != "optimize: starting"
    _wait(optimizing, 120, 0.05, "optimize to make progress")
    canceled_at = time.monotonic()
    row, changed = cancel(job_id=job.id, settings=settings)
    assert changed and row.status == "canceled"

    def attempt_closed():
        return [o for s, o, _ in _row(settings, job.id)[1] if s == "optimize"] == ["canceled"]
    _wait(attempt_closed, 30, 0.05, "the optimize attempt to stop")
    stop_seconds = time.monotonic() - canceled_at
    # The attempt is closed first, then the work folder is let go and the lease released (its
    # own transaction, in the delivery's `finally`): wait for that last step, do not race it.
    _wait(lambda: _row(settings, job.id)[0].lease_token is None, 10, 0.05, "the lease to be released")
    final, history, artifacts = _row(settings, job.id)
    assert final.status == "canceled" and final.lease_token is None
    assert "motion.npz" not in artifacts and not (Path(settings.artifact_root) / str(job.id) / "motion.npz").exists()
    assert stop_seconds < 10
    from worker.celery_app import app
    name = env.workers[0].name
    active = _wait(lambda: app.control.inspect([name], timeout=2).active(), 20, 0.5, "inspect reply")
    assert active == {name: []}


def test_sweeper_requeues_a_job_whose_enqueue_was_lost(services, rigged_glb):
    env, settings = services
    job, _ = submit_job(upload=rigged_glb, kind="mesh", prompt="a cat jumping", options=_options(),
                        owner_id=None, settings=settings, enqueue=False)  # the row, no message
    time.sleep(0.5)
    quick = settings.model_copy(update={"queued_timeout_s": 0.2})
    assert sweep_once(settings).requeued == []  # not stale yet under the default timeout
    report = sweep_once(quick)
    assert report.requeued == [str(job.id)]
    # The message is in the broker now (or the job is already running): no second enqueue.
    assert str(job.id) not in sweep_once(quick).requeued
    final = _wait_done(settings, job.id, env=env)
    assert final.status == "succeeded"
    assert [o for _, o, _ in _row(settings, job.id)[1]] == ["succeeded"] * 4


def test_sweeper_resumes_a_job_whose_next_stage_message_was_lost(services, rigged_glb):
    env, settings = services
    job, _ = submit_job(upload=rigged_glb, kind="mesh", prompt="a dog walking", options=_options(),
                        owner_id=None, settings=settings, enqueue=False)
    enqueue_job(job.id, settings=settings, stages=("init",))  # the chain's continuation "lost"

    def init_done():
        history = _row(settings, job.id)[1]
        return history == [("init", "succeeded", env.workers[0].name)]
    _wait(init_done, 60, 0.05, "init to finish")
    time.sleep(0.5)
    assert _row(settings, job.id)[0].status == "running"  # stuck between stages
    quick = settings.model_copy(update={"queued_timeout_s": 0.3})
    report = sweep_once(quick)
    assert report.resumed == [str(job.id)] and report.requeued == []
    assert sweep_once(quick).resumed == []  # its messages are in the broker (or it is running)
    final = _wait_done(settings, job.id, env=env)
    assert final.status == "succeeded"
    assert [(s, o) for s, o, _ in _row(settings, job.id)[1]] == [(s, "succeeded") for s in STAGES]


def test_sigkill_of_the_worker_in_every_stage_still_finishes_whole(services, rigged_glb):
    env, settings = services
    for worker in env.workers:
        worker.stop()
    slow = _options(frames=24, optimize={"iterations": 60}, render={"size": 128},
                    secondary={"substeps": 64})
    job, _ = submit_job(upload=rigged_glb, kind="mesh", prompt="a dog wagging its tail",
                        options=slow, owner_id=None, settings=settings)
    killed_in = []
    worker = env.start_worker()
    for stage in STAGES:
        def running_stage():
            history = _row(settings, job.id)[1]
            return history and history[-1][0] == stage and history[-1][1] == "running"
        _wait(running_stage, 120, 0.01, f"{stage} to start")
        worker.kill()
        killed_in.append(stage)
        worker = env.start_worker()
    final = _wait_done(settings, job.id, timeout=240, env=env)
    _, history, artifacts = _row(settings, job.id)
    assert final.status == "succeeded", history
    assert killed_in == list(STAGES)
    for stage in STAGES:
        outcomes = [o for s, o, _ in history if s == stage]
        assert outcomes[0] == StageOutcome.lost.value and outcomes[-1] in ("succeeded", "skipped"), history
    _assert_whole_artifacts(settings, job.id, artifacts, kind="mesh")
