"""Real processes: `sketch2motion serve` (uvicorn) and `sketch2motion worker` (Celery) on the
session's PostgreSQL database and Redis server, driven over HTTP like a frontend would.

upload → poll → download for a drawing and for a rigged GLB (GLB through the Khronos validator,
MP4 decoded with PyAV), Range on the MP4, SSE progress then final status, idempotency with a
real enqueue, cancel of a running job, and the upload limit enforced while the body streams.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from api.cli import stop_process
from tests.api.conftest import REPO, SMALL_OPTIONS, drawing_png, free_port, rigged_glb, wait_for_port
from tests.api.test_events import parse_sse

pytestmark = [pytest.mark.slow, pytest.mark.services]
CLI = [str(REPO / ".venv" / "bin" / "python"), "-c", "from pipeline.cli import main; main()"]
JOB_TIMEOUT_S = 300


@dataclass
class Live:
    base_url: str
    token: str
    settings: object  # the session's ApiSettings
    log_dir: Path
    service_settings: object = None  # what the server and the worker read from their environment

    @property
    def headers(self) -> dict:
        return {"Authorization": f"Bearer {self.token}"}

    def client(self, **kwargs) -> httpx.Client:
        return httpx.Client(base_url=self.base_url, headers=self.headers, **{"timeout": 30, **kwargs})


@contextlib.contextmanager
def running_service(settings, log_dir: Path, token: str, **env_overrides: str):
    """`sketch2motion serve` and one `sketch2motion worker` on the session's database and Redis,
    with a queue prefix of their own and ``S2M_*`` settings from ``env_overrides``."""
    port = free_port()
    env = {**os.environ, "S2M_DATABASE_URL": settings.database_url,
           "S2M_BROKER_URL": settings.broker_url, "S2M_ARTIFACT_ROOT": str(settings.artifact_root),
           "S2M_QUEUE_PREFIX": f"live{secrets.token_hex(3)}.", "S2M_MAX_ACTIVE_JOBS": "20",
           "S2M_EVENTS_POLL_S": "0.05", "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1",
           # A stream that backed off (up to 2 s) while its job was queued behind another must
           # still see every stage of a job that now runs in a few seconds.
           "S2M_EVENTS_POLL_MAX_S": "0.2",
           **env_overrides}
    server = subprocess.Popen([*CLI, "serve", "--host", "127.0.0.1", "--port", str(port),
                               "--log-level", "warning"], cwd=REPO, env=env,
                              stdout=open(log_dir / "server.log", "wb"), stderr=subprocess.STDOUT)
    worker = subprocess.Popen([*CLI, "worker", "--concurrency", "1", "--loglevel", "WARNING"],
                              cwd=REPO, env=env, stdout=open(log_dir / "worker.log", "wb"),
                              stderr=subprocess.STDOUT)
    from api.config import ApiSettings

    service_settings = ApiSettings(**{name[4:].lower(): value for name, value in env.items()
                                      if name.startswith("S2M_")})
    try:
        wait_for_port(port, timeout=60, proc=server)
        yield Live(f"http://127.0.0.1:{port}", token, settings, log_dir, service_settings)
    finally:
        stop_process(server)
        stop_process(worker)


@pytest.fixture(scope="module")
def live(settings, tmp_path_factory, make_key_module):
    with running_service(settings, tmp_path_factory.mktemp("live-logs"), make_key_module().token,
                         S2M_MAX_UPLOAD_BYTES=str(2 << 20)) as service:
        yield service


@pytest.fixture(scope="module")
def make_key_module(settings):
    from tests.api.conftest import key_maker

    return key_maker(settings, "live")


def submit(client: httpx.Client, upload: bytes, field: str = "sketch", prompt="a dog running happily",
           options=None, headers=None) -> dict:
    response = client.post("/v1/jobs", files={field: ("upload", upload, "application/octet-stream")},
                           data={"prompt": prompt, "options": json.dumps(options or SMALL_OPTIONS)},
                           headers=headers or {})
    assert response.status_code == 202, response.text
    return response.json()


def wait_until(client: httpx.Client, job_id: str, done, timeout: float = JOB_TIMEOUT_S,
               live: Live | None = None) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if done(job):
            return job
        time.sleep(0.2)
    logs = (live.log_dir / "worker.log").read_text()[-3000:] if live else ""
    raise AssertionError(f"job {job_id} stuck at {job['status']}/{job['stage']}: {job['message']}\n{logs}")


def finished(job: dict) -> bool:
    return job["status"] in ("succeeded", "failed", "canceled")


def check_downloads(client: httpx.Client, job: dict, tmp_path: Path, gltf_validator, frames: int,
                    keep_as: Path | None = None):
    import av

    names = {a["name"] for a in job["artifacts"]}
    assert {"animation.glb", "preview.mp4", "thumbnail.png", "report.json"} <= names
    glb = client.get(job["links"]["artifacts"]["animation.glb"])
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    assert glb.content[:4] == b"glTF"
    (tmp_path / "animation.glb").write_bytes(glb.content)
    report = gltf_validator(tmp_path / "animation.glb")
    assert report["issues"]["numErrors"] == 0
    mp4 = client.get(job["links"]["artifacts"]["preview.mp4"])
    assert mp4.headers["content-type"] == "video/mp4"
    (tmp_path / "preview.mp4").write_bytes(mp4.content)
    with av.open(str(tmp_path / "preview.mp4")) as container:
        decoded = [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    assert len(decoded) == frames
    assert decoded[0].shape[2] == 3 and decoded[0].std() > 1.0  # a picture, not a blank frame
    # Seeking players ask for byte ranges.
    middle = len(mp4.content) // 2
    part = client.get(job["links"]["artifacts"]["preview.mp4"],
                      headers={"Range": f"bytes={middle}-{middle + 999}"})
    assert part.status_code == 206
    assert part.headers["content-range"] == f"bytes {middle}-{middle + 999}/{len(mp4.content)}"
    assert part.content == mp4.content[middle:middle + 1000]
    if keep_as is not None and "contact_sheet.png" in names:  # for a person to look at
        keep_as.write_bytes(client.get(job["links"]["artifacts"]["contact_sheet.png"]).content)


def test_drawing_upload_poll_download_with_sse_and_idempotency(live, tmp_path, gltf_validator,
                                                               artifacts_dir):
    with live.client() as client:
        job = submit(client, drawing_png(256), headers={"Idempotency-Key": "live-drawing"})
        again = submit(client, drawing_png(256), headers={"Idempotency-Key": "live-drawing"})
        assert again["id"] == job["id"]
        events, received = [], []
        with client.stream("GET", f"/v1/jobs/{job['id']}/events", timeout=JOB_TIMEOUT_S) as stream:
            assert stream.headers["content-type"].startswith("text/event-stream")
            buffer = ""
            for chunk in stream.iter_text():
                buffer += chunk
                while "\n\n" in buffer:
                    block, buffer = buffer.split("\n\n", 1)
                    events += parse_sse(block + "\n\n")
                    received.append(time.monotonic())
        final = client.get(f"/v1/jobs/{job['id']}").json()
        assert final["status"] == "succeeded", final
        kinds = [kind for kind, _ in events]
        assert kinds[-1] == "status" and events[-1][1]["status"] == "succeeded"
        progress = [data for kind, data in events if kind == "progress"]
        assert len(progress) >= 4 and {p["stage"] for p in progress} >= {"init", "optimize", "render"}
        assert [p["progress"] for p in progress] == sorted(p["progress"] for p in progress)
        # Every stage ran once although the job was submitted twice.
        assert [s["stage"] for s in final["stages"]] == ["init", "optimize", "secondary", "render"]
        assert set(final["timings"]) == {"init", "optimize", "secondary", "render"}
        check_downloads(client, final, tmp_path, gltf_validator, frames=8,
                        keep_as=artifacts_dir / "api_live_drawing_contact_sheet.png")


def test_rigged_glb_upload_poll_download(live, tmp_path, gltf_validator, artifacts_dir):
    with live.client() as client:
        job = submit(client, rigged_glb(tmp_path), "mesh", prompt="a dog walking")
        final = wait_until(client, job["id"], finished, live=live)
        assert final["status"] == "succeeded", final
        assert final["input_kind"] == "mesh"
        check_downloads(client, final, tmp_path, gltf_validator, frames=8,
                        keep_as=artifacts_dir / "api_live_mesh_contact_sheet.png")


def test_cancel_a_running_job(live):
    options = {**SMALL_OPTIONS, "optimize": {"iterations": 5000}}
    with live.client() as client:
        job = submit(client, drawing_png(), options=options)
        wait_until(client, job["id"], lambda j: j["stage"] == "optimize" or finished(j), live=live)
        canceled = client.delete(f"/v1/jobs/{job['id']}")
        assert canceled.status_code == 200 and canceled.json()["status"] == "canceled"
        time.sleep(3)  # a running stage notices at its next progress report and stops
        later = client.get(f"/v1/jobs/{job['id']}").json()
        assert later["status"] == "canceled"
        assert "animation.glb" not in later["links"]["artifacts"]


def test_upload_limit_is_enforced_while_the_body_streams(live):
    """Send a chunked body slowly; the server answers 413 long before the client is done."""
    host, port = live.base_url.removeprefix("http://").split(":")
    sock = socket.create_connection((host, int(port)), timeout=10)
    boundary = "livebound"
    head = (f"POST /v1/jobs HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {live.token}\r\n"
            f"Content-Type: multipart/form-data; boundary={boundary}\r\n"
            "Transfer-Encoding: chunked\r\n\r\n")
    sock.sendall(head.encode())
    part = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"sketch\"; "
            "filename=\"a.png\"\r\nContent-Type: image/png\r\n\r\n").encode() + drawing_png()
    sock.sendall(b"%x\r\n%s\r\n" % (len(part), part))
    sent, answer, chunk = len(part), b"", b"\0" * 65536
    sock.settimeout(0.05)
    while sent < 20 * (2 << 20) and b"\r\n\r\n" not in answer:
        try:
            sock.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            sent += len(chunk)
        except OSError:
            break  # the server closed the connection after answering
        try:
            answer += sock.recv(65536)
        except (socket.timeout, BlockingIOError):
            pass
    sock.settimeout(5)
    try:
        while b"}" not in answer:
            data = sock.recv(65536)
            if not data:
                break
            answer += data
    except OSError:
        pass
    sock.close()
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert b'"code":"upload_too_large"' in answer
    assert sent < 2 * (2 << 20)  # stopped within one limit's worth of the 2 MiB limit


def test_readyz_and_metrics_of_the_live_server(live):
    """Runs after the jobs above: their stage durations and statuses show in the metrics."""
    from tests.api.test_ops import metric

    with httpx.Client(base_url=live.base_url) as client:
        assert client.get("/readyz").json()["status"] == "ready"
        text = client.get("/metrics").text
    for stage in ("init", "optimize", "secondary", "render"):
        assert metric(text, "s2m_stage_duration_seconds_count", stage=stage) >= 2
        assert metric(text, "s2m_stage_duration_seconds_sum", stage=stage) > 0
    assert metric(text, "s2m_jobs", status="succeeded") >= 2
    assert metric(text, "s2m_jobs", status="canceled") >= 1
    assert metric(text, "s2m_http_requests_total", method="POST", route="/v1/jobs",
                  status="413") == 1
    assert metric(text, "s2m_queue_depth", queue="cpu") >= 0


def _phone_uploads() -> tuple[object, dict[str, bytes]]:
    """A biped drawing as a phone stores it: JPEG turned on its side with EXIF orientation 6,
    and the same picture as HEIC (an iPhone's format) with the orientation in its own header."""
    import io

    import numpy as np
    from PIL import Image

    from tests.pipeline.rigging import sketches

    sk = sketches.six_armed()
    upright = Image.fromarray(sk.image[..., :3])
    exif = Image.Exif()
    exif[0x0112] = 6                 # "turn 90° clockwise to display": stored turned the other way
    jpeg = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(np.rot90(sk.image[..., :3], 1))).save(jpeg, "JPEG", quality=90,
                                                                               exif=exif.tobytes())
    import pillow_heif  # noqa: F401  (registers the HEIF writer)

    pillow_heif.register_heif_opener()
    heic = io.BytesIO()
    upright.transpose(Image.Transpose.ROTATE_90).save(heic, "HEIF", quality=70, exif=exif.tobytes())
    return sk, {"jpeg": jpeg.getvalue(), "heic": heic.getvalue()}


def test_phone_photos_exif_jpeg_and_heic_rig_upright(live, tmp_path):
    import io

    import cv2
    import numpy as np
    from PIL import Image

    from pipeline.io.inputs import load_asset
    from pipeline.shape.silhouette import mask_iou

    sk, uploads = _phone_uploads()
    truth = cv2.dilate(sk.mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    with live.client() as client:
        # At the small jobs' 256 px the pen's gaps in this sketch's outline stay open: rig at 1024.
        options = {**SMALL_OPTIONS, "rig": {"working_size": 1024, "face_budget": 1500}}
        jobs = {name: submit(client, data, prompt="a monster waving", options=options)
                for name, data in uploads.items()}
        for name, job in jobs.items():
            final = wait_until(client, job["id"], finished, live=live)
            assert final["status"] == "succeeded", (name, final)
            links = final["links"]["artifacts"]
            # The silhouette used comes back at the displayed size (landscape, as drawn), upright.
            mask = np.asarray(Image.open(io.BytesIO(client.get(links["mask.png"]).content))) > 127
            assert mask.shape == sk.mask.shape, name
            assert mask_iou(mask, truth) > 0.9, name
            (tmp_path / f"{name}.glb").write_bytes(client.get(links["rig.glb"]).content)
            skel = load_asset(tmp_path / f"{name}.glb").rig.skeleton
            y = skel.rest_positions[:, 1]
            heads = [j for j, label in enumerate(skel.labels) if label == "head"]
            feet = [j for j, label in enumerate(skel.labels) if label == "foot"]
            assert heads and feet, (name, skel.labels)
            # Upright: the head is the highest joint and the feet stand at the bottom.
            assert y[heads].max() >= y.max() - 1e-6 and y[feet].max() < 0.2 * y.max(), name
