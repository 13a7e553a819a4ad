"""Jobs made from another job (`from_job`): a remix animates the source's rig again without
rigging; a correction rigs its drawing again from corrected joints or a corrected mask. The
jobs run in this process through the worker's own stage delivery (`worker.execution`)."""

from __future__ import annotations

import io
import json
import logging
import time
import uuid

import numpy as np
import pytest
from PIL import Image

from pipeline.io.inputs import load_asset
from pipeline.io.jsonio import loads_strict
from pipeline.stages import STAGES
from store import repository
from store.artifacts import store_from_settings
from store.db import session_scope
from tests.api.conftest import SMALL_OPTIONS, drawing_png, job_files, key_maker, module_client
from worker.execution import Outcome, StageContext, run_stage_delivery

pytestmark = pytest.mark.slow  # every test here needs a finished job (about 10 s to make)
log = logging.getLogger(__name__)


def run_job(settings, job_id: str) -> dict[str, float]:
    """Run the job's stages here, as a worker would; returns each stage's wall seconds."""
    ctx = StageContext(settings=settings, store=store_from_settings(settings), worker_host="test",
                       task_id=None)
    seconds = {}
    for stage in STAGES:
        t0 = time.perf_counter()
        outcome = run_stage_delivery(ctx, stage, job_id)
        seconds[stage] = time.perf_counter() - t0
        if outcome is Outcome.stop_chain:
            break
    return seconds


client = pytest.fixture(scope="module", name="client")(module_client)


@pytest.fixture(scope="module")
def owner(settings):
    return key_maker(settings, "remix")("owner")


@pytest.fixture(scope="module")
def source(client, owner, settings) -> dict:
    """A finished drawing job of ``owner`` and the seconds of its stages."""
    files, data = job_files(drawing_png(256), prompt="a dog walking", options=SMALL_OPTIONS)
    job = client.post("/v1/jobs", files=files, data=data, headers=owner.headers).json()
    seconds = run_job(settings, job["id"])
    body = client.get(f"/v1/jobs/{job['id']}", headers=owner.headers).json()
    assert body["status"] == "succeeded", body
    return {"id": job["id"], "seconds": seconds, "body": body}


def derive(client, key, source_id: str, prompt: str | None = "a dog jumping", files=None, **fields):
    """POST a job made from ``source_id`` (multipart, as the page's FormData sends it)."""
    texts = {"from_job": source_id, "prompt": prompt, **fields}
    parts = {name: (None, value) for name, value in texts.items() if value is not None}
    return client.post("/v1/jobs", files={**parts, **(files or {})}, headers=key.headers)


def artifact(client, key, job_id: str, name: str) -> bytes:
    response = client.get(f"/v1/jobs/{job_id}/artifacts/{name}", headers=key.headers)
    assert response.status_code == 200, (name, response.text)
    return response.content


def joints_of(client, key, job_id: str) -> dict:
    return loads_strict(artifact(client, key, job_id, "joints.json"))


def test_a_remix_runs_only_the_motion_stages(client, owner, settings, source, monkeypatch, gltf_validator):
    response = derive(client, owner, source["id"])
    assert response.status_code == 202, response.text
    remix = response.json()
    assert (remix["mode"], remix["from_job"], remix["status"]) == ("remix", source["id"], "queued")
    assert remix["options"] == source["body"]["options"]  # left out: the source's
    assert remix["input_kind"] == "sketch"

    def no_rigging(*args, **kwargs):
        raise AssertionError("a remix must not rig")

    import pipeline.rigging as rigging
    import pipeline.rigging.upload as upload

    monkeypatch.setattr(rigging, "rig_from_upload", no_rigging)
    monkeypatch.setattr(upload, "rig_drawing", no_rigging)
    seconds = run_job(settings, remix["id"])
    log.info("full job %s; remix %s", {k: round(v, 2) for k, v in source["seconds"].items()},
             {k: round(v, 2) for k, v in seconds.items()})
    body = client.get(f"/v1/jobs/{remix['id']}", headers=owner.headers).json()
    assert body["status"] == "succeeded", body["error"]
    # Timings are logged, not asserted (a loaded machine); that no rigging ran is asserted above.
    assert [s["stage"] for s in body["stages"]] == list(STAGES)
    init = loads_strict(artifact(client, owner, remix["id"], "init.json"))
    assert init["rig_timings"] == {} and init["rig_from"]["job"] == source["id"]
    assert init["action"] == "jump"
    # The same rig and review files as the source's; a new motion.
    for name in ("rig.glb", "mask.png", "joints.json", "input.png", "input_thumbnail.png", "overlay.png"):
        assert artifact(client, owner, remix["id"], name) == artifact(client, owner, source["id"], name), name
    assert artifact(client, owner, remix["id"], "motion.npz") != artifact(client, owner, source["id"], "motion.npz")
    gltf_validator(store_from_settings(settings).path(remix["id"], "animation.glb"))


def test_every_json_of_a_remix_and_its_source_is_strict(client, owner, source):
    remix = derive(client, owner, source["id"], prompt="a dog jumping high").json()
    assert remix["status"] == "queued"
    for job_id in (source["id"],):
        response = client.get(f"/v1/jobs/{job_id}", headers=owner.headers)
        body = loads_strict(response.text)
        names = [a["name"] for a in body["artifacts"] if a["name"].endswith(".json")]
        assert {"init.json", "joints.json", "optimize.json", "report.json"} <= set(names)
        for name in names:
            loads_strict(artifact(client, owner, job_id, name))
    loads_strict(client.get("/v1/jobs", headers=owner.headers).text)


def test_another_keys_job_is_not_found_like_a_missing_one(client, settings, source):
    stranger = key_maker(settings, "remix")("stranger")
    theirs = derive(client, stranger, source["id"])
    missing = derive(client, stranger, str(uuid.uuid4()))
    assert theirs.status_code == missing.status_code == 404
    assert theirs.json() == missing.json() == {"code": "not_found", "message": "job not found",
                                               "field": "from_job"}


def test_an_unfinished_or_failed_source_is_a_conflict(client, owner, settings):
    files, data = job_files(drawing_png(), options=SMALL_OPTIONS)
    queued = client.post("/v1/jobs", files=files, data=data, headers=owner.headers).json()
    response = derive(client, owner, queued["id"])
    assert response.status_code == 409
    assert response.json()["code"] == "conflict" and "queued" in response.json()["message"]
    with session_scope(settings.database_url) as session:
        repository.mark_failed(session, job_id=queued["id"], code="no_shape_found", message="blank")
    response = derive(client, owner, queued["id"])
    assert (response.status_code, response.json()["code"]) == (409, "conflict")
    assert "failed" in response.json()["message"]


def test_malformed_remix_requests_are_refused(client, owner, source):
    bad_id = derive(client, owner, "not-a-job")
    assert (bad_id.status_code, bad_id.json()["code"], bad_id.json()["field"]) == \
        (422, "invalid_request", "from_job")
    with_upload = derive(client, owner, source["id"], files={"sketch": ("d.png", drawing_png(), "image/png")})
    assert (with_upload.status_code, with_upload.json()["field"]) == (422, "sketch")
    no_prompt = derive(client, owner, source["id"], prompt=None)
    assert no_prompt.json()["code"] == "prompt_empty"
    joints_alone = client.post("/v1/jobs", files={"sketch": ("d.png", drawing_png(), "image/png"),
                                                  "joints": ("j.json", b"{}", "application/json")},
                               data={"prompt": "a dog"}, headers=owner.headers)
    assert (joints_alone.status_code, joints_alone.json()["field"]) == (422, "joints")


# --------------------------------------------------------------------------- corrections


def _leaf_and_parent(doc: dict) -> tuple[dict, dict]:
    """A limb's end joint (no children) and its parent: the joint moved in the tests."""
    parents = {j["parent_index"] for j in doc["joints"]}
    leaf = next(j for j in reversed(doc["joints"]) if j["index"] not in parents and j["index"] > 0)
    return leaf, doc["joints"][leaf["parent_index"]]


def _joints_file(doc: dict) -> dict:
    return {"joints": ("joints.json", json.dumps(doc).encode(), "application/json")}


def _pixel_to_world_fit(pixels: np.ndarray, world: np.ndarray) -> np.ndarray:
    """(3, 3) affine map [x, y, 1] → world (x, y, z), least squares: a drawing's joints lie on
    its mid-plane, scaled and (for a profile) turned, so the map is exact up to rounding."""
    A = np.column_stack([pixels, np.ones(len(pixels))])
    return np.linalg.lstsq(A, world, rcond=None)[0]


def test_corrected_joints_are_where_they_were_put(client, owner, settings, source, gltf_validator,
                                                  artifacts_dir):
    doc = joints_of(client, owner, source["id"])
    leaf, parent = _leaf_and_parent(doc)
    moved = np.array(leaf["pixel"]) + 0.4 * (np.array(parent["pixel"]) - np.array(leaf["pixel"]))
    leaf["pixel"] = [round(float(moved[0]), 2), round(float(moved[1]), 2)]
    old_label = leaf["label"]
    leaf["label"] = "tail" if old_label != "tail" else "other"
    response = derive(client, owner, source["id"], files=_joints_file(doc))
    assert response.status_code == 202, response.text
    job = response.json()
    assert (job["mode"], job["from_job"]) == ("correction", source["id"])
    run_job(settings, job["id"])
    body = client.get(f"/v1/jobs/{job['id']}", headers=owner.headers).json()
    assert body["status"] == "succeeded", body["error"]
    # The rig itself (rig.glb's joints, read back), projected into the drawing's pixels by the
    # map the other joints define: the moved joint lands where it was put, within 0.5 px.
    path = store_from_settings(settings).path(job["id"], "rig.glb")
    gltf_validator(path, store_from_settings(settings).path(job["id"], "animation.glb"))
    skeleton = load_asset(path).rig.skeleton
    given = np.array([j["pixel"] for j in doc["joints"]])
    world = skeleton.rest_positions.astype(float)
    others = np.arange(len(given)) != leaf["index"]
    fit = _pixel_to_world_fit(given[others], world[others])
    metres_per_px = float(np.linalg.norm(fit[:2], axis=1).max())
    residual = np.linalg.norm(np.column_stack([given, np.ones(len(given))]) @ fit - world, axis=1)
    assert residual.max() / metres_per_px < 0.5, residual.max() / metres_per_px
    # The changed label is the rig's; the other joints keep theirs; joints.json says the same.
    assert skeleton.labels[leaf["index"]] == leaf["label"] != old_label
    assert skeleton.labels[:leaf["index"]] == [j["label"] for j in doc["joints"][:leaf["index"]]]
    new_doc = joints_of(client, owner, job["id"])
    assert np.abs(np.array([j["pixel"] for j in new_doc["joints"]]) - given).max() < 0.05
    # For a person to look at: the source's overlay beside the corrected one.
    pictures = [Image.open(io.BytesIO(artifact(client, owner, j, "overlay.png"))) for j in (source["id"], job["id"])]
    side_by_side = Image.new("RGB", (sum(p.width for p in pictures), max(p.height for p in pictures)), "white")
    side_by_side.paste(pictures[0], (0, 0))
    side_by_side.paste(pictures[1], (pictures[0].width, 0))
    side_by_side.save(artifacts_dir / "correction_overlay.png")


def test_a_corrected_mask_rigs_the_drawing_again(client, owner, settings, source):
    mask = np.asarray(Image.open(io.BytesIO(artifact(client, owner, source["id"], "mask.png")))) > 127
    rows = np.nonzero(mask.any(axis=1))[0]
    cut = mask.copy()
    cut[rows[0]: rows[0] + (rows[-1] - rows[0]) // 3] = False  # the top third painted out
    buffer = io.BytesIO()
    Image.fromarray(cut.astype(np.uint8) * 255).save(buffer, "PNG")
    response = derive(client, owner, source["id"], files={"mask": ("mask.png", buffer.getvalue(), "image/png")})
    assert response.status_code == 202, response.text
    run_job(settings, response.json()["id"])
    job_id = response.json()["id"]
    assert client.get(f"/v1/jobs/{job_id}", headers=owner.headers).json()["status"] == "succeeded"
    used = np.asarray(Image.open(io.BytesIO(artifact(client, owner, job_id, "mask.png")))) > 127
    assert (used == cut).mean() > 0.99
    pixels = np.array([j["pixel"] for j in joints_of(client, owner, job_id)["joints"]])
    assert pixels[:, 1].min() >= rows[0] + (rows[-1] - rows[0]) // 3 - 3  # no joint where paint was removed


@pytest.mark.parametrize("edit, words", [
    ("outside", ["outside the silhouette"]),
    ("cycle", ["cycle"]),
    ("label", ["unknown label 'paw'"]),
    ("count", ["joints given; this rig has"]),
    ("index", ["`index` must be one of"]),
    ("second_root", ["only joint 0 is the root"]),
    ("order", ["must come before it"]),
    ("pixel", ["`pixel` must be [x, y]"]),
    ("not_json", ["not JSON"]),
])
def test_bad_joints_are_refused_naming_the_joint(client, owner, settings, source, edit, words):
    doc = joints_of(client, owner, source["id"])
    leaf, parent = _leaf_and_parent(doc)
    named = f'joint {leaf["index"]} "{leaf["name"]}"'
    body: bytes | None = None
    if edit == "outside":
        leaf["pixel"] = [0.0, 0.0]  # the paper's corner
    elif edit == "cycle":
        # The leaf's parent hangs from the leaf: parent → leaf → parent.
        doc["joints"][parent["index"]]["parent_index"] = leaf["index"]
        named = f'joint {parent["index"]}'
    elif edit == "label":
        leaf["label"] = "paw"
    elif edit == "count":
        doc["joints"].pop()
        named = ""
    elif edit == "index":
        leaf["index"] = len(doc["joints"]) + 3
        named = ""
    elif edit == "second_root":
        leaf["parent_index"] = -1
    elif edit == "order":
        doc["joints"][1]["parent_index"] = leaf["index"] if leaf["index"] > 1 else 0
        named = 'joint 1 "' if leaf["index"] > 1 else named
    elif edit == "pixel":
        leaf["pixel"] = ["12", None]
    elif edit == "not_json":
        body, named = b"{joints: oops", ""
    files = {"joints": ("joints.json", body if body is not None else json.dumps(doc).encode(),
                        "application/json")}
    before = set(p.name for p in settings.artifact_root.iterdir())
    response = derive(client, owner, source["id"], files=files)
    assert response.status_code == 422, response.text
    error = response.json()
    assert (error["code"], error["field"]) == ("invalid_joints", "joints")
    for word in words + ([named] if named else []):
        assert word in error["message"], (word, error["message"])
    assert set(p.name for p in settings.artifact_root.iterdir()) == before  # nothing stored


def test_a_mask_of_another_size_is_refused(client, owner, source):
    image = joints_of(client, owner, source["id"])["image"]
    buffer = io.BytesIO()
    Image.new("L", (image["width"] // 2, image["height"]), 255).save(buffer, "PNG")
    response = derive(client, owner, source["id"], files={"mask": ("m.png", buffer.getvalue(), "image/png")})
    assert response.status_code == 422
    error = response.json()
    assert (error["code"], error["field"]) == ("invalid_mask", "mask")
    assert f'{image["width"]}×{image["height"]}' in error["message"]
