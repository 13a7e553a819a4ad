"""``S2M_MAX_VERTICES`` / ``S2M_MAX_FACES`` end to end: a real `sketch2motion serve` and a real
`sketch2motion worker`, both configured from the environment like a deployment.

Raised to 300,000 / 600,000, a 256k-vertex rigged mesh passes the API and the worker runs it to
the end; lowered to 100, the API refuses a 1,728-vertex mesh, and a job holding that mesh under
those limits (made past the API) fails in the worker with the same code.
"""

from __future__ import annotations

import json
import shutil
import time

import pytest

from pipeline.config import AnimateOptions
from pipeline.io.inputs import load_asset
from pipeline.io.limits import InputLimits
from tests.api.conftest import SMALL_OPTIONS, rigged_glb
from tests.api.test_limits import SMALL_MESH
from tests.api.test_live import finished, running_service, submit, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.services]
BIG_MESH = {"rings": 160, "segs": 100}  # 16 tubes × (160 × 100 + 2) = 256,032 vertices, 512,000 faces


@pytest.fixture(scope="module")
def token(settings):
    from tests.api.conftest import key_maker

    return key_maker(settings, "limits")().token


def _wait_terminal(settings, job_id: str, timeout: float = 300.0):
    from store import repository
    from store.db import session_scope

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with session_scope(settings.database_url) as session:
            job = repository.get_job(session, job_id=job_id)
            if job.is_terminal:
                return job.status, job.error_code, job.error_message
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} did not finish in {timeout} s")


def test_raised_limits_let_a_256k_vertex_mesh_through_the_api_and_the_worker(
        settings, tmp_path, tmp_path_factory, token, artifacts_dir):
    upload = rigged_glb(tmp_path, "biped", **BIG_MESH)
    with running_service(settings, tmp_path_factory.mktemp("limits-raised"), token,
                         S2M_MAX_VERTICES="300000", S2M_MAX_FACES="600000") as live:
        with live.client(timeout=120) as client:
            job = submit(client, upload, "mesh", prompt="a man walking", options=SMALL_OPTIONS)
            final = wait_until(client, job["id"], finished, timeout=600, live=live)
        assert final["status"] == "succeeded", final
    workdir = settings.artifact_root / job["id"]
    carried = json.loads((workdir / "job.json").read_text())["limits"]
    assert (carried["max_vertices"], carried["max_faces"]) == (300_000, 600_000)
    animation = load_asset(workdir / "animation.glb", InputLimits(max_vertices=300_000,
                                                                  max_faces=600_000))
    assert (len(animation.mesh.vertices), len(animation.mesh.faces)) == (256_032, 512_000)
    assert animation.motion is not None and animation.motion.num_frames == SMALL_OPTIONS["frames"]
    shutil.copy(workdir / "contact_sheet.png", artifacts_dir / "api_live_256k_mesh_contact_sheet.png")


def test_lowered_limits_refuse_a_1728_vertex_mesh_in_the_api_and_the_worker(
        settings, tmp_path, tmp_path_factory, token):
    from worker.celery_app import reconfigure
    from worker.jobs import submit_job
    from worker.tasks import enqueue_job

    upload = rigged_glb(tmp_path, "biped", **SMALL_MESH)
    with running_service(settings, tmp_path_factory.mktemp("limits-lowered"), token,
                         S2M_MAX_VERTICES="100", S2M_MAX_FACES="100") as live:
        with live.client() as client:
            response = client.post("/v1/jobs", files={"mesh": ("m.glb", upload, "model/gltf-binary")},
                                   data={"prompt": "a man walking", "options": json.dumps(SMALL_OPTIONS)})
        assert response.status_code == 422, response.text
        body = response.json()
        assert (body["code"], body["field"]) == ("mesh_too_large", "mesh")
        assert "1728 vertices" in body["message"] and "the limit is 100 vertices" in body["message"]
        # The worker holds a job to its limits too: one that reached it (here past the API, as a
        # job accepted before the limits were lowered would) fails with the same typed code.
        path = tmp_path / "m.glb"
        path.write_bytes(upload)
        service = live.service_settings
        job, _ = submit_job(upload=path, kind="mesh", prompt="a man walking",
                            options=AnimateOptions.parse(SMALL_OPTIONS),
                            owner_id=None, settings=service, enqueue=False)
        reconfigure(service)
        enqueue_job(job.id, settings=service)
        status, code, message = _wait_terminal(service, str(job.id))
    assert (status, code) == ("failed", "mesh_too_large"), message
    assert "the limit is 100 vertices" in message
