"""Metrics against hand-computed values; CLIP/X-CLIP on tiny random models saved locally."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from pipeline import metrics
from pipeline.errors import InputError
from tools.synthetic import make_rig
from pipeline.types import MotionParams, SecondaryMotion

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float64)
TRI_FACES = np.array([[0, 1, 2]])


# ----------------------------------------------------------------------------- MLD


def test_uniform_laplacian_of_a_triangle():
    L = metrics.uniform_laplacian(TRI_FACES, 3)
    rho = L @ TRIANGLE
    np.testing.assert_allclose(rho, [[-0.5, -0.5, 0], [1, -0.5, 0], [-0.5, 1, 0]])


def test_laplacian_counts_each_shared_edge_once_and_ignores_isolated_vertices():
    # Two triangles sharing edge 1-2; vertex 4 is in no face.
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    L = metrics.uniform_laplacian(faces, 5).toarray()
    np.testing.assert_allclose(L[1], [-1 / 3, 1, -1 / 3, -1 / 3, 0])
    np.testing.assert_allclose(L[4], 0)


def test_mld_hand_computed():
    # Lift vertex 0 by 1 out of plane: Δρ0 = (0,0,1), Δρ1 = Δρ2 = (0,0,−½) → E = 1.5.
    lifted = TRIANGLE.copy()
    lifted[0, 2] = 1.0
    frames = np.stack([TRIANGLE, lifted])
    assert metrics.mesh_laplacian_distortion(TRIANGLE, TRI_FACES, frames) == pytest.approx(0.75)
    # Scaling the whole scene changes nothing: the mesh is normalised to unit height first.
    assert metrics.mesh_laplacian_distortion(3 * TRIANGLE, TRI_FACES, 3 * frames) == pytest.approx(0.75)


def test_mld_is_translation_invariant_but_sees_rotation():
    shifted = TRIANGLE + np.array([5.0, -2.0, 1.0])
    assert metrics.mesh_laplacian_distortion(TRIANGLE, TRI_FACES, shifted[None]) == pytest.approx(0)
    # Rotating 180° about z flips every ρ: E = Σ‖2ρ̄‖² = 4·3 = 12.
    turned = TRIANGLE * np.array([-1.0, -1.0, 1.0])
    assert metrics.mesh_laplacian_distortion(TRIANGLE, TRI_FACES, turned[None]) == pytest.approx(12)


# ----------------------------------------------------------------------------- physics


@dataclass
class Schedule:
    foot_joints: list[int]
    planted: np.ndarray


@pytest.fixture(scope="module")
def biped():
    return make_rig("biped", rings=4, segs=6)


def rest_motion(rig, T=10):
    return MotionParams.rest(T, rig.skeleton.num_joints)


def test_rest_pose_is_perfect(biped):
    m = metrics.physics_metrics(biped, rest_motion(biped), fps=24, cyclic=True)
    for key in ("mld", "foot_skating", "penetration_max", "penetration_mean", "floating", "jitter",
                "rom_violation_rate", "rom_violation_max", "bone_length_error", "loop_seam_error"):
        assert m[key] == pytest.approx(0, abs=1e-6), key


def test_sinking_and_floating(biped):
    H = biped.mesh.height
    sunk = rest_motion(biped)
    sunk.root[:, 1] = -0.1 * H
    m = metrics.physics_metrics(biped, sunk, fps=24)
    assert m["penetration_max"] == pytest.approx(0.1, rel=1e-4)
    assert m["penetration_mean"] == pytest.approx(0.1, rel=1e-4)
    assert m["floating"] == pytest.approx(0, abs=1e-7)

    lifted = rest_motion(biped)
    lifted.root[5:, 1] = 0.05 * H  # half the clip in the air
    m = metrics.physics_metrics(biped, lifted, fps=24)
    assert m["penetration_max"] == pytest.approx(0, abs=1e-7)
    assert m["floating"] == pytest.approx(0.025, rel=1e-4)
    assert m["floating_max"] == pytest.approx(0.05, rel=1e-4)
    # A schedule that says the feet are off the ground while lifted: nothing floats.
    feet = [j for j, l in enumerate(biped.skeleton.labels) if l == "foot"]
    planted = np.zeros((10, len(feet)), bool)
    planted[:5] = True
    m = metrics.physics_metrics(biped, lifted, fps=24, contacts=Schedule(feet, planted))
    assert m["floating"] == pytest.approx(0, abs=1e-7)


def test_foot_skating_is_planted_horizontal_speed(biped):
    H = biped.mesh.height
    slide = rest_motion(biped)
    slide.root[:, 0] = 0.01 * np.arange(10)          # 0.01 m per frame
    m = metrics.physics_metrics(biped, slide, fps=30)
    assert m["foot_skating"] == pytest.approx(0.01 * 30 / H, rel=1e-4)
    assert m["jitter"] == pytest.approx(0, abs=1e-6)  # constant velocity: no acceleration
    # Only the steps inside the planted window count; it moves only outside it.
    feet = [j for j, l in enumerate(biped.skeleton.labels) if l == "foot"]
    moves_late = rest_motion(biped)
    moves_late.root[6:, 0] = 0.02 * np.arange(1, 5)
    planted = np.zeros((10, len(feet)), bool)
    planted[:6] = True
    m = metrics.physics_metrics(biped, moves_late, fps=30, contacts=Schedule(feet, planted))
    assert m["foot_skating"] == pytest.approx(0, abs=1e-6)
    planted[:] = True  # planted throughout: 3 of 9 steps move 0.02 m
    m = metrics.physics_metrics(biped, moves_late, fps=30, contacts=Schedule(feet, planted))
    assert m["foot_skating"] == pytest.approx(4 / 9 * 0.02 * 30 / H, rel=1e-4)


def test_jitter_of_constant_acceleration(biped):
    H = biped.mesh.height
    m_ = rest_motion(biped)
    m_.root[:, 2] = 0.003 * np.arange(10) ** 2       # Δ² = 0.006 for every joint
    assert metrics.physics_metrics(biped, m_, fps=24)["jitter"] == pytest.approx(0.006 / H, rel=1e-3)


def test_rom_violations(biped):
    J = biped.skeleton.num_joints
    j = biped.skeleton.labels.index("spine")
    limit = biped.skeleton.rom_limits()[j]
    m_ = rest_motion(biped)
    m_.rot[[2, 3], j, 0] = limit + 0.2
    m = metrics.physics_metrics(biped, m_, fps=24)
    assert m["rom_violation_rate"] == pytest.approx(2 / (10 * J))
    assert m["rom_violation_max"] == pytest.approx(0.2, rel=1e-5)


def test_bone_length_error_from_offsets_not_rotations(biped):
    skel = biped.skeleton
    j = skel.names.index("left_knee")
    m_ = rest_motion(biped)
    m_.rot[:, :, 1] = 0.3                            # rotations keep every bone length
    m_.offsets[:, j] = 0.1 * skel.rest_offsets[j]    # the thigh grows 10%
    m = metrics.physics_metrics(biped, m_, fps=24)
    assert m["bone_length_error_max"] == pytest.approx(0.1, rel=1e-4)
    assert m["bone_length_error"] == pytest.approx(0.1 / (skel.num_joints - 1), rel=1e-3)


def test_loop_seam_error():
    T = 25
    s = np.linspace(0, 1, T)
    whole = 0.7 * np.sin(2 * np.pi * 2 * s)[:, None, None] * np.ones((1, 3, 3))
    assert metrics.loop_seam_error(whole) == pytest.approx(0, abs=1e-9)
    ramp = 0.4 * s[:, None, None] * np.ones((1, 2, 3))   # ends 0.4 apart, same velocity
    assert metrics.loop_seam_error(ramp) == pytest.approx(0.4)
    kink = np.zeros((T, 1, 3))
    kink[-2, 0, 1] = 0.05                               # same end values, velocity differs 0.05
    assert metrics.loop_seam_error(kink) == pytest.approx(0.05)


def test_seam_is_nan_for_non_cyclic_and_feet_nan_for_fish():
    fish = make_rig("aquatic", rings=4, segs=6)
    m = metrics.physics_metrics(fish, rest_motion(fish), fps=24, cyclic=False)
    assert math.isnan(m["loop_seam_error"])
    assert math.isnan(m["foot_skating"])
    assert math.isnan(m["floating"])                   # a fish need not touch the ground


def test_secondary_residuals_count(biped):
    sec = SecondaryMotion(np.array([0]), np.zeros((10, 1, 3)))
    sec.residuals[4, 0, 1] = -biped.mesh.vertices[0, 1] - 0.2 * biped.mesh.height
    m = metrics.physics_metrics(biped, rest_motion(biped), fps=24, secondary=sec)
    assert m["penetration_max"] == pytest.approx(0.2, rel=1e-4)
    assert m["penetration_mean"] == pytest.approx(0.02, rel=1e-4)
    assert m["mld"] > 0


# ----------------------------------------------------------------------------- models

WORDS = ["a", "dog", "cat", "running", "jumping", "happily", "bird", "flying"]


def write_tokenizer_files(d):
    """A CLIP BPE vocabulary of single letters plus the merges that spell WORDS."""
    tokens, merges = [], []
    for ch in "abcdefghijklmnopqrstuvwxyz":
        tokens += [ch, ch + "</w>"]
    for w in WORDS:
        cur = w[0]
        for i, c in enumerate(w[1:]):
            right = c + "</w>" if i == len(w) - 2 else c
            merges.append(f"{cur} {right}")
            cur += right
            tokens.append(cur)
    tokens += ["<|startoftext|>", "<|endoftext|>"]
    vocab = {t: i for i, t in enumerate(dict.fromkeys(tokens))}
    (d / "vocab.json").write_text(json.dumps(vocab))
    (d / "merges.txt").write_text("#version: 0.2\n" + "\n".join(dict.fromkeys(merges)) + "\n")
    return vocab


def tiny_text_config(vocab):
    return dict(vocab_size=len(vocab), hidden_size=16, intermediate_size=32, num_hidden_layers=1,
                num_attention_heads=2, max_position_embeddings=32,
                bos_token_id=vocab["<|startoftext|>"], eos_token_id=vocab["<|endoftext|>"],
                pad_token_id=vocab["<|endoftext|>"])


@pytest.fixture(scope="module")
def model_dirs(tmp_path_factory):
    from transformers import (CLIPConfig, CLIPModel, CLIPTokenizer, XCLIPConfig, XCLIPModel)

    root = tmp_path_factory.mktemp("models")
    vocab = write_tokenizer_files(root)
    tok = CLIPTokenizer(str(root / "vocab.json"), str(root / "merges.txt"))
    vision = dict(hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2,
                  image_size=32, patch_size=8)
    torch.manual_seed(0)
    clip = CLIPModel(CLIPConfig(text_config=tiny_text_config(vocab), vision_config=vision,
                                projection_dim=8))
    xclip = XCLIPModel(XCLIPConfig(
        text_config=tiny_text_config(vocab), projection_dim=8, prompt_layers=1,
        prompt_num_attention_heads=2,
        vision_config={**vision, "num_frames": 4, "mit_hidden_size": 8, "mit_intermediate_size": 16,
                       "mit_num_hidden_layers": 1, "mit_num_attention_heads": 2}))
    dirs = {"clip": root / "clip", "xclip": root / "xclip", "vocab": vocab}
    for name, model in (("clip", clip), ("xclip", xclip)):
        model.save_pretrained(dirs[name])
        tok.save_pretrained(dirs[name])
    return dirs


def random_images(n, seed, size=32):
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def normalise_reference(images):
    """Independent preprocessing for images already at the model's size: scale and standardise."""
    x = images.astype(np.float64) / 255.0
    x = (x - np.array(metrics._CLIP_MEAN)) / np.array(metrics._CLIP_STD)
    return torch.from_numpy(x.transpose(0, 3, 1, 2)).float()


def test_missing_model_is_a_clear_input_error(tmp_path, monkeypatch):
    monkeypatch.delenv(metrics.CLIP_ENV, raising=False)
    with pytest.raises(InputError) as err:
        metrics.load_clip()
    assert err.value.code == "model_unavailable" and metrics.CLIP_ENV in err.value.message
    missing = tmp_path / "nowhere"
    monkeypatch.setenv(metrics.XCLIP_ENV, str(missing))
    with pytest.raises(InputError) as err:
        metrics.model_metrics("a dog", frames=random_images(2, 0))
    assert err.value.code == "model_unavailable" and str(missing) in err.value.message


def test_preprocess_resizes_crops_and_standardises(model_dirs):
    bundle = metrics.load_clip(model_dirs["clip"])
    img = np.zeros((1, 48, 64, 3), np.uint8)
    img[..., 0] = 255
    img[..., 1] = 51
    x = metrics.preprocess_images(img, bundle)
    assert x.shape == (1, 3, 32, 32)
    expect = (np.array([1.0, 0.2, 0.0]) - np.array(metrics._CLIP_MEAN)) / np.array(metrics._CLIP_STD)
    np.testing.assert_allclose(x[0].mean(dim=(1, 2)).numpy(), expect, atol=1e-4)


def test_mvfc_matches_pairwise_cosine_reference(model_dirs, monkeypatch):
    monkeypatch.setenv(metrics.CLIP_ENV, str(model_dirs["clip"]))
    bundle = metrics.load_clip()  # through the environment variable
    views = random_images(6, 1).reshape(2, 3, 32, 32, 3)
    got = metrics.multiview_consistency(views, bundle)
    with torch.no_grad():
        emb = bundle.model.get_image_features(
            pixel_values=normalise_reference(views.reshape(6, 32, 32, 3))).pooler_output.numpy()
    emb = emb / np.linalg.norm(emb, axis=1, keepdims=True)
    per_frame = []
    for t in range(2):
        e = emb[3 * t:3 * t + 3]
        per_frame.append(np.mean([e[a] @ e[b] for a in range(3) for b in range(3) if a != b]))
    assert got == pytest.approx(float(np.mean(per_frame)), abs=1e-5)
    same = np.repeat(views[:, :1], 3, axis=1)        # identical views are perfectly consistent
    assert metrics.multiview_consistency(same, bundle) == pytest.approx(1.0, abs=1e-5)


def xclip_reference(bundle, ids, clips):
    """Mean text/frame cosine, encoding each clip (num_frames images) on its own."""
    with torch.no_grad():
        m = bundle.model
        text = m.get_text_features(input_ids=torch.tensor([ids])).pooler_output[0].numpy()
        cos = []
        for clip in clips:
            pooled = m.vision_model(pixel_values=normalise_reference(clip)).pooler_output
            emb = m.visual_projection(pooled).numpy()
            cos += list(emb @ text / (np.linalg.norm(emb, axis=1) * np.linalg.norm(text)))
    return float(np.mean(cos))


def test_t2va_matches_per_frame_cosine_reference(model_dirs):
    bundle = metrics.load_xclip(model_dirs["xclip"])
    vocab = model_dirs["vocab"]
    ids = [vocab[t] for t in ("<|startoftext|>", "a</w>", "dog</w>", "running</w>", "<|endoftext|>")]
    assert bundle.tokenizer("a dog running").input_ids == ids
    frames = random_images(8, 2)  # the tiny model's clips hold 4 frames: two clips
    got = metrics.text_video_alignment("a dog running", frames, bundle)
    assert got == pytest.approx(xclip_reference(bundle, ids, [frames[:4], frames[4:]]), abs=1e-5)
    # Three frames fill one 4-frame clip by repeating the middle one (indices 0, 1, 1, 2).
    short = metrics.text_video_alignment("a dog running", frames[:3], bundle)
    assert short == pytest.approx(xclip_reference(bundle, ids, [frames[[0, 1, 1, 2]]]), abs=1e-5)


def test_model_metrics_reuses_loaded_bundles(model_dirs):
    clip = metrics.load_clip(model_dirs["clip"])
    out = metrics.model_metrics("a cat jumping", frames=random_images(3, 3),
                                views=random_images(4, 4).reshape(2, 2, 32, 32, 3),
                                clip=clip, xclip_dir=model_dirs["xclip"])
    assert set(out) == {"t2va", "mvfc"}
    assert -1 <= out["t2va"] <= 1 and -1 <= out["mvfc"] <= 1
