"""The lost-host fault on the real pipeline: five small jobs (tiny frames, iterations and render)
in flight when the worker's whole process group is killed, the worker restarted; every job ends
``succeeded`` within 2 minutes of the restart, every artifact served matches its sha256, and every
animation.glb passes the Khronos glTF-Validator."""

from __future__ import annotations

import time

import pytest

from tests.api.conftest import SMALL_OPTIONS, drawing_png
from tests.faults.cluster import Cluster
from tests.faults.test_faults import RECOVERY_LIMIT_S, TRIALS

pytestmark = [pytest.mark.services, pytest.mark.slow]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    # Real stages on a busy 2-core machine: a lease long enough that a slow heartbeat is not
    # taken for a lost host.
    deployment = Cluster(tmp_path_factory.mktemp("faults-real"), fake_stages=False,
                         extra_env={"S2M_LEASE_SECONDS": "10", "S2M_LEASE_GRACE_S": "5"})
    try:
        yield deployment.start(workers=1, concurrency=TRIALS)
    finally:
        deployment.close()


# Small jobs, but with enough optimisation that the batch is still running when the worker is
# killed: with SMALL_OPTIONS' 3 iterations every job could finish before the kill landed.
LOST_HOST_OPTIONS = {**SMALL_OPTIONS, "frames": 16, "optimize": {"iterations": 400}}


def test_a_lost_host_mid_pipeline_is_recovered_with_valid_outputs(cluster, gltf_validator):
    ids = []
    for index in range(TRIALS):
        response = cluster.submit(drawing_png(160 + 8 * index), options=LOST_HOST_OPTIONS)
        assert response.status_code == 202, response.text
        ids.append(response.json()["id"])
    # Kill once every job has started and the first has reached a later stage.
    cluster.wait(ids, 240, until=lambda job: job["status"] != "queued")
    cluster.wait(ids[:1], 240, until=lambda job: job["stage"] in ("optimize", "secondary", "render")
                 or job["status"] != "running")
    running = [i for i in ids if cluster.job(i)["status"] == "running"]
    assert running, "every job had finished before the kill: nothing was lost, nothing is tested"
    worker = cluster.kill_worker()
    time.sleep(1)
    worker.restart()
    fault_ended = time.time()
    jobs = cluster.wait(ids, RECOVERY_LIMIT_S + 60)
    summary = {i[:8]: (j["status"], j["error_code"], j["attempts"]) for i, j in jobs.items()}
    assert all(j["status"] == "succeeded" for j in jobs.values()), f"{summary}\n{worker.tail()}"
    for job in jobs.values():
        assert job["finished_at"].timestamp() - fault_ended < RECOVERY_LIMIT_S, summary
    assert sum(any(a[2] == "lost" for a in jobs[i]["attempts"]) for i in running) >= 1, summary
    for job_id in ids:
        assert cluster.whole_artifacts(job_id) == []
        assert set(jobs[job_id]["artifacts"]) >= {"animation.glb", "preview.mp4", "rig.glb"}
        gltf_validator(cluster.artifact_root / job_id / "animation.glb")
    print("\nreal stages, lost host:", summary)
