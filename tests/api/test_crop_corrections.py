"""Corrections of a cropped phone photo, end to end through the API.

A photo of a drawing on a sheet (stored sideways with EXIF orientation 6, displayed 1200 × 900:
larger than a preview) is sent with a crop round the character. Its review files (input.png,
mask.png, joints.json) share one frame, the whole upload's displayed pixels; a joint moved by a
known offset over input.png, a region painted out of mask.png and a new crop are then sent back
and the new rig is read to see that each was honoured. The jobs run in this process through the
worker's own stage delivery, as in test_remix.py.
"""

from __future__ import annotations

import io
import json

import cv2
import numpy as np
import pytest
from PIL import Image, ImageOps

from pipeline.io.inputs import load_asset
from store.artifacts import store_from_settings
from tests.api.conftest import SMALL_OPTIONS, job_files, key_maker, module_client
from tests.api.test_remix import artifact, derive, joints_of, run_job
from tests.pipeline.shape import photos

pytestmark = pytest.mark.slow  # every test here needs a finished job

DISPLAYED = (900, 1200)        # (H, W) of the photo as shown
MARGIN = 24                    # crop margin round the character, displayed px
# Working pixels (the rig's resolution) are about 2.5 displayed px here; the inflated mesh's
# outline follows the mask within about a working pixel.
OUTLINE_TOLERANCE_PX = 8


@pytest.fixture(scope="module")
def photo() -> photos.Photo:
    dog = photos.example_drawing("dog")
    return photos.photograph(dog, photos._seed("dog-cropped"), DISPLAYED, orientation=6)


@pytest.fixture(scope="module")
def crop(photo) -> list[int]:
    ys, xs = np.nonzero(photo.mask)
    return [int(xs.min()) - MARGIN, int(ys.min()) - MARGIN,
            int(np.ptp(xs)) + 2 * MARGIN, int(np.ptp(ys)) + 2 * MARGIN]


client = pytest.fixture(scope="module", name="client")(module_client)


@pytest.fixture(scope="module")
def owner(settings):
    return key_maker(settings, "crop")("owner")


@pytest.fixture(scope="module")
def source(client, owner, settings, photo, crop) -> dict:
    """The finished job of the cropped photo: its id and its review files, decoded."""
    files, data = job_files(photo.jpeg_bytes(), prompt="a dog walking", filename="photo.jpg",
                            content_type="image/jpeg", options={**SMALL_OPTIONS, "crop": crop})
    response = client.post("/v1/jobs", files=files, data=data, headers=owner.headers)
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    run_job(settings, job_id)
    body = client.get(f"/v1/jobs/{job_id}", headers=owner.headers).json()
    assert body["status"] == "succeeded", body["error"]
    return {"id": job_id, "joints": joints_of(client, owner, job_id),
            "input": _png(artifact(client, owner, job_id, "input.png")),
            "mask": _png(artifact(client, owner, job_id, "mask.png")) > 127}


def _png(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as image:
        return np.asarray(image)


def _png_bytes(mask: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(mask.astype(np.uint8) * 255).save(buffer, "PNG")
    return buffer.getvalue()


def _outside(shape: tuple[int, int], crop: list[int]) -> np.ndarray:
    """(H, W) bool: True outside the crop box."""
    x, y, w, h = crop
    outside = np.ones(shape, bool)
    outside[y:y + h, x:x + w] = False
    return outside


def _finished(client, owner, settings, response) -> str:
    assert response.status_code == 202, response.text
    job = response.json()
    assert job["mode"] == "correction", job
    run_job(settings, job["id"])
    body = client.get(f"/v1/jobs/{job['id']}", headers=owner.headers).json()
    assert body["status"] == "succeeded", body["error"]
    return job["id"]


def _pixels_to_world(pixels: np.ndarray, world: np.ndarray) -> np.ndarray:
    """(3, 3) affine map [x, y, 1] → world (x, y, z), least squares. Without a sheet to rectify
    the crop is scaled, so the drawing's pixels map to its mid-plane (z = 0 before a profile is
    turned) by a similarity: exact up to rounding."""
    A = np.column_stack([pixels, np.ones(len(pixels))])
    return np.linalg.lstsq(A, world, rcond=None)[0]


def _world_to_pixels(fit: np.ndarray, world: np.ndarray) -> np.ndarray:
    """(N, 3) world points → (N, 2) pixels: the inverse of `_pixels_to_world` on the drawing's
    plane; the mesh's depth (across that plane) drops out."""
    return (world - fit[2]) @ np.linalg.pinv(fit[:2])


def _mesh_silhouette(client, owner, settings, job_id: str) -> np.ndarray:
    """(H, W) bool: the job's rig.glb mesh projected into input.png's pixels (every triangle
    filled), by the map its joints.json pixels and rest positions define."""
    doc = joints_of(client, owner, job_id)
    fit = _pixels_to_world(np.array([j["pixel"] for j in doc["joints"]]),
                           np.array([j["position"] for j in doc["joints"]]))
    mesh = load_asset(store_from_settings(settings).path(job_id, "rig.glb")).rig.mesh
    pixels = _world_to_pixels(fit, np.asarray(mesh.vertices, float))
    canvas = np.zeros(DISPLAYED, np.uint8)
    for face in np.asarray(mesh.faces):
        cv2.fillConvexPoly(canvas, np.round(pixels[face]).astype(np.int32), 1)
    return canvas.astype(bool)


def test_the_review_files_of_a_cropped_photo_share_its_displayed_frame(client, owner, source, photo, crop):
    doc = source["joints"]
    height, width = DISPLAYED
    upload = ImageOps.exif_transpose(Image.open(io.BytesIO(photo.jpeg_bytes()))).convert("RGB")
    # input.png is the upload, upright, pixel for pixel: neither shrunk nor cut to the crop.
    np.testing.assert_array_equal(source["input"], np.asarray(upload))
    assert doc["image"] == {"width": width, "height": height}
    assert source["mask"].shape == source["input"].shape[:2] == DISPLAYED
    assert doc["photo"]["crop"] == crop
    # The paper fills the crop: no sheet is rectified, so input.png → rig is a similarity.
    assert doc["photo"]["sheet"] is None
    assert not source["mask"][_outside(DISPLAYED, crop)].any()
    pixels = np.array([j["pixel"] for j in doc["joints"]])
    x, y, w, h = crop
    assert ((pixels >= [x, y]) & (pixels < [x + w, y + h])).all()
    assert (source["mask"] & photo.mask).sum() / (source["mask"] | photo.mask).sum() > 0.85


def test_a_joint_moved_on_input_png_is_there_in_the_new_rig(client, owner, settings, source):
    doc = json.loads(json.dumps(source["joints"]))
    parents = {j["parent_index"] for j in doc["joints"]}
    leaf = next(j for j in reversed(doc["joints"]) if j["index"] not in parents and j["index"] > 0)
    start, toward = np.array(leaf["pixel"]), np.array(doc["joints"][leaf["parent_index"]]["pixel"])
    offset = np.round(0.4 * (toward - start))   # along its bone: still on the silhouette
    target = start + offset
    assert np.linalg.norm(offset) >= 8 and source["mask"][int(round(target[1])), int(round(target[0]))]
    leaf["pixel"] = [float(v) for v in target]
    files = {"joints": ("joints.json", json.dumps(doc).encode(), "application/json")}
    job_id = _finished(client, owner, settings, derive(client, owner, source["id"], files=files))
    # The rig itself (rig.glb's rest positions) projected back into input.png's pixels by the
    # map the other joints define: the moved joint lands where it was put, within 0.5 px.
    skeleton = load_asset(store_from_settings(settings).path(job_id, "rig.glb")).rig.skeleton
    given = np.array([j["pixel"] for j in doc["joints"]])
    world = np.asarray(skeleton.rest_positions, float)
    others = np.arange(len(given)) != leaf["index"]
    fit = _pixels_to_world(given[others], world[others])
    landed = _world_to_pixels(fit, world)
    assert np.abs(landed[leaf["index"]] - target).max() < 0.5, (landed[leaf["index"]], target)
    assert np.abs(landed[others] - given[others]).max() < 0.5
    new_doc = joints_of(client, owner, job_id)
    assert new_doc["photo"]["crop"] == source["joints"]["photo"]["crop"]   # the source's options
    assert np.abs(np.array(new_doc["joints"][leaf["index"]]["pixel"]) - target).max() < 0.05


def test_a_region_painted_out_of_the_mask_is_not_in_the_new_mesh(client, owner, settings, source, crop):
    mask = source["mask"]
    rows = np.nonzero(mask.any(axis=1))[0]
    cut_row = rows[0] + (rows[-1] - rows[0]) // 3
    removed = mask.copy()
    removed[cut_row:] = False                    # the top third of the silhouette
    corrected = mask & ~removed
    # Paint outside the crop too: the rig uses only the crop, and mask.png says so.
    painted = corrected.copy()
    x, y, _, _ = crop
    painted[y + 10: y + 60, max(0, x - 80): x - 10] = True
    files = {"mask": ("mask.png", _png_bytes(painted), "image/png")}
    job_id = _finished(client, owner, settings, derive(client, owner, source["id"], files=files))
    np.testing.assert_array_equal(_png(artifact(client, owner, job_id, "mask.png")) > 127, corrected)
    pixels = np.array([j["pixel"] for j in joints_of(client, owner, job_id)["joints"]])
    assert pixels[:, 1].min() >= cut_row - 3     # no joint where the paint was removed
    # The new mesh's silhouette: nothing in the removed region (past the outline's tolerance),
    # where the source's mesh covered nearly all of it; the rest is the corrected mask.
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * OUTLINE_TOLERANCE_PX + 1,) * 2)
    deep_removed = removed & ~cv2.dilate(corrected.astype(np.uint8), disc).astype(bool)
    new = _mesh_silhouette(client, owner, settings, job_id)
    old = _mesh_silhouette(client, owner, settings, source["id"])
    assert (old & deep_removed).sum() / deep_removed.sum() > 0.8
    assert not (new & deep_removed).any(), int((new & deep_removed).sum())
    assert (new & corrected).sum() / (new | corrected).sum() > 0.85


def test_a_joint_outside_the_crop_is_refused_naming_it(client, owner, settings, source, crop):
    doc = json.loads(json.dumps(source["joints"]))
    leaf = doc["joints"][-1]
    x, y, w, h = crop
    leaf["pixel"] = [float(x - 20), float(y + h // 2)]     # on the photo, left of the crop
    files = {"joints": ("joints.json", json.dumps(doc).encode(), "application/json")}
    # Also with a mask painted there: the crop, not the silhouette, is what refuses it.
    painted = source["mask"].copy()
    painted[y + h // 2 - 10: y + h // 2 + 10, x - 30: x - 10] = True
    with_mask = {**files, "mask": ("mask.png", _png_bytes(painted), "image/png")}
    before = set(p.name for p in settings.artifact_root.iterdir())
    for sent in (files, with_mask):
        response = derive(client, owner, source["id"], files=sent)
        assert response.status_code == 422, response.text
        error = response.json()
        assert (error["code"], error["field"]) == ("invalid_joints", "joints")
        assert f'joint {leaf["index"]} "{leaf["name"]}"' in error["message"]
        assert f"outside the crop {crop}" in error["message"], error["message"]
    # A crop off the drawing is refused the same way as on a new upload.
    options = json.dumps({**SMALL_OPTIONS, "crop": [5000, 0, 50, 50]})
    response = derive(client, owner, source["id"], options=options)
    assert (response.status_code, response.json()["code"], response.json()["field"]) == \
        (422, "invalid_crop", "options.crop")
    assert set(p.name for p in settings.artifact_root.iterdir()) == before  # nothing stored


def test_a_new_crop_rigs_the_drawing_again(client, owner, settings, source, crop):
    x, y, w, h = crop
    narrower = [x + w // 3, y, w - w // 3, h]    # the left third of the old crop left out
    options = json.dumps({**SMALL_OPTIONS, "crop": narrower})
    job_id = _finished(client, owner, settings, derive(client, owner, source["id"], options=options))
    init = json.loads(artifact(client, owner, job_id, "init.json"))
    assert init["rig_timings"] and "rig_from" not in init      # rigged, not a remix
    doc = joints_of(client, owner, job_id)
    assert doc["photo"]["crop"] == narrower
    mask = _png(artifact(client, owner, job_id, "mask.png")) > 127
    assert source["mask"][:, x: x + w // 3].any() and not mask[_outside(DISPLAYED, narrower)].any()
    assert (np.array([j["pixel"] for j in doc["joints"]])[:, 0] >= narrower[0]).all()
