"""Evaluation metrics: the paper's three (MLD, T2VA, MVFC) and physics metrics needing no model.

Every length is divided by the character height H (extent of the rest mesh along +Y), so the
numbers compare across characters of any size. Shapes: T frames, J joints, V vertices, F faces,
K camera views.

* **MLD** (mesh Laplacian distortion, lower is better). Normalisation: vertices are divided by H
  (mesh scaled to unit height); the Laplacian is the *uniform* one over the mesh's edges,
  ρ_i = v_i − (1/|n(i)|) Σ_{k∈n(i)} v_k with n(i) the vertices sharing an edge with i (isolated
  vertices get ρ_i = 0); per frame E_t = Σ_i ‖ρ_i(t) − ρ̄_i‖² (the paper's sum over vertices,
  ρ̄ from the rest pose); MLD = (1/T) Σ_t E_t. Laplacian coordinates are translation-invariant but
  rotate with the surface, so a rigidly turned mesh scores > 0, as in the paper.
* **T2VA** (text-to-video alignment, higher is better): (1/T) Σ_t cos(φ_text, Θ_t) with X-CLIP's
  projected text embedding and the projected embedding of each frame.
* **MVFC** (multi-view feature consistency, higher is better): for each frame the mean pairwise
  CLIP cosine similarity over K rendered views, 1/(K(K−1)) Σ_{k≠k'} cos(μ_k, μ_k'), averaged over
  the frames given.

CLIP and X-CLIP are loaded only from local directories in the transformers format (argument, or
``S2M_CLIP_MODEL_DIR`` / ``S2M_XCLIP_MODEL_DIR``) with ``local_files_only=True``: nothing is ever
downloaded; a missing model is ``InputError("model_unavailable")`` naming the path.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import torch

from pipeline.errors import InputError
from pipeline.kinematics import pose_numpy
from pipeline.types import MotionParams, Rig, SecondaryMotion

CLIP_ENV = "S2M_CLIP_MODEL_DIR"
XCLIP_ENV = "S2M_XCLIP_MODEL_DIR"
# OpenAI CLIP's pixel statistics, used when a model directory has no preprocessor_config.json.
_CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
_CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
# Morphologies whose characters stand on the ground when no contact schedule says otherwise.
_GROUNDED = ("biped", "quadruped", "non-living")


# ----------------------------------------------------------------------------- geometry


def uniform_laplacian(faces: np.ndarray, num_vertices: int) -> sp.csr_matrix:
    """(V, V) sparse L = I − D⁻¹A over the unique edges of faces (F, 3); ρ = L·v."""
    f = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = np.sort(edges, axis=1)
    n = max(int(num_vertices), int(f.max(initial=-1)) + 1)
    key = np.unique(edges[:, 0] * n + edges[:, 1])          # one int64 per edge: unique(axis=0) is slow
    edges = np.stack([key // n, key % n], 1)
    edges = edges[edges[:, 0] != edges[:, 1]]               # degenerate faces add no edge
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(num_vertices, num_vertices))
    degree = np.asarray(A.sum(1)).ravel()
    inv = np.where(degree > 0, 1.0 / np.maximum(degree, 1), 0.0)
    # Isolated vertices: zero row, so their Laplacian coordinate is 0 (not v_i).
    diag = (degree > 0).astype(np.float64)
    return (sp.diags(diag) - sp.diags(inv) @ A).tocsr()


def mesh_laplacian_distortion(rest_vertices: np.ndarray, faces: np.ndarray,
                              frames: np.ndarray) -> float:
    """MLD of deformed frames against the rest pose (normalisation in the module docstring).

    rest_vertices: (V, 3); faces: (F, 3); frames: (T, V, 3). Returns (1/T) Σ_t Σ_i ‖ρ_i(t) − ρ̄_i‖²
    with every mesh divided by the rest height.
    """
    rest = np.asarray(rest_vertices, dtype=np.float64)
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 3 or frames.shape[1:] != rest.shape:
        raise ValueError(f"frames must be (T, {len(rest)}, 3), got {frames.shape}")
    height = _height(rest)
    L = uniform_laplacian(faces, len(rest))
    rho_rest = L @ (rest / height)                                    # (V, 3)
    T, V, _ = frames.shape
    stacked = (frames / height).transpose(1, 0, 2).reshape(V, T * 3)  # one sparse product
    rho = (L @ stacked).reshape(V, T, 3).transpose(1, 0, 2)           # (T, V, 3)
    return float(((rho - rho_rest[None]) ** 2).sum(axis=(1, 2)).mean())


def _height(vertices: np.ndarray) -> float:
    h = float(vertices[:, 1].max() - vertices[:, 1].min())
    return h if h > 1e-9 else 1.0


# ----------------------------------------------------------------------------- physics


def skinned_vertices(rig: Rig, motion: MotionParams, secondary: SecondaryMotion | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Posed mesh and joints: (vertices (T, V, 3) incl. secondary residuals, joints (T, J, 3))."""
    verts, G = pose_numpy(rig, motion.rot, motion.root, motion.offsets)
    if secondary is not None and len(secondary.vertex_ids):
        verts = verts.copy()
        verts[:, secondary.vertex_ids] += secondary.residuals
    return verts.astype(np.float64), G[:, :, :3, 3].astype(np.float64)


def loop_seam_error(rot: np.ndarray) -> float:
    """max(|Φ_0 − Φ_{T−1}|, |(Φ_1 − Φ_0) − (Φ_{T−1} − Φ_{T−2})|) over all joints and axes.

    rot: (T, J, 3) axis-angle, T ≥ 3. Radians. Root translation is not part of it.
    """
    rot = np.asarray(rot, dtype=np.float64)
    if rot.shape[0] < 3:
        return math.nan
    pos = np.abs(rot[0] - rot[-1]).max()
    vel = np.abs((rot[1] - rot[0]) - (rot[-1] - rot[-2])).max()
    return float(max(pos, vel))


def foot_contacts(joints: np.ndarray, rest_joints: np.ndarray, feet: list[int], height: float,
                  threshold: float = 0.03) -> np.ndarray:
    """(T, n_feet) bool: a foot is planted when its joint is within threshold·H of its rest height.

    joints: (T, J, 3) posed joint positions; rest_joints: (J, 3). Used when no schedule is given.
    """
    if not feet:
        return np.zeros((len(joints), 0), dtype=bool)
    y = joints[:, feet, 1]
    return y <= rest_joints[feet, 1][None] + threshold * height


def foot_skating(joints: np.ndarray, feet: list[int], planted: np.ndarray, fps: float,
                 height: float) -> float:
    """Mean horizontal (xz) speed of planted feet, in heights per second.

    joints: (T, J, 3); planted: (T, n_feet) bool. A step counts when the foot is planted at both
    ends of it. NaN when no foot is ever planted over a step.
    """
    if not feet or len(joints) < 2:
        return math.nan
    xz = joints[:, feet][:, :, [0, 2]]                                # (T, n, 2)
    speed = np.linalg.norm(np.diff(xz, axis=0), axis=-1) * fps / height  # (T−1, n)
    both = planted[1:] & planted[:-1]
    return float(speed[both].mean()) if both.any() else math.nan


def physics_metrics(rig: Rig, motion: MotionParams, fps: float, contacts: Any = None,
                    cyclic: bool = False, secondary: SecondaryMotion | None = None,
                    contact_threshold: float = 0.03) -> dict[str, float]:
    """Model-free quality numbers of one animation (lengths in character heights H).

    contacts: a ContactSchedule (``foot_joints`` list, ``planted`` (T, n_feet) bool) or None to
    detect planted feet from joint heights (labels "foot"). NaN marks a metric that does not apply
    (no feet; a non-cyclic clip's seam). Keys:

    - ``mld``: mesh Laplacian distortion (module docstring).
    - ``foot_skating``: mean horizontal speed of planted feet (H/s).
    - ``penetration_max`` / ``penetration_mean``: deepest vertex below y = 0 over the clip / mean
      over frames of each frame's deepest penetration (H).
    - ``floating`` / ``floating_max``: mean / max of the lowest vertex height over the frames that
      should touch the ground (frames with a planted foot; every frame of a grounded morphology
      without a schedule) (H).
    - ``jitter``: mean ‖x_{t+1} − 2x_t + x_{t−1}‖ of joint positions (H per frame²).
    - ``rom_violation_rate`` / ``rom_violation_max``: fraction of (frame, joint) rotations beyond
      the joint's range-of-motion limit / the largest excess (rad).
    - ``bone_length_error`` / ``bone_length_error_max``: mean / max relative change of bone lengths.
    - ``loop_seam_error``: contract's seam error on joint rotations (rad), NaN unless cyclic.
    """
    verts, joints = skinned_vertices(rig, motion, secondary)
    skel = rig.skeleton
    height = _height(rig.mesh.vertices)
    T = motion.num_frames
    out: dict[str, float] = {
        "mld": mesh_laplacian_distortion(rig.mesh.vertices, rig.mesh.faces, verts)}

    if contacts is not None:
        feet = [int(j) for j in contacts.foot_joints]
        planted = np.asarray(contacts.planted, dtype=bool).reshape(T, len(feet))
        should_touch = planted.any(axis=1)
    else:
        feet = [j for j, label in enumerate(skel.labels) if label == "foot"]
        planted = foot_contacts(joints, skel.rest_positions, feet, height, contact_threshold)
        should_touch = np.full(T, rig.morphology in _GROUNDED)
    out["foot_skating"] = foot_skating(joints, feet, planted, fps, height)

    lowest = verts[:, :, 1].min(axis=1) / height                     # (T,)
    depth = np.clip(-lowest, 0.0, None)
    out["penetration_max"] = float(depth.max())
    out["penetration_mean"] = float(depth.mean())
    gap = np.clip(lowest[should_touch], 0.0, None)
    out["floating"] = float(gap.mean()) if gap.size else math.nan
    out["floating_max"] = float(gap.max()) if gap.size else math.nan

    if T >= 3:
        accel = joints[2:] - 2 * joints[1:-1] + joints[:-2]
        out["jitter"] = float(np.linalg.norm(accel, axis=-1).mean() / height)
    else:
        out["jitter"] = math.nan

    excess = np.linalg.norm(motion.rot.astype(np.float64), axis=-1) - skel.rom_limits()[None]
    out["rom_violation_rate"] = float((excess > 1e-6).mean())
    out["rom_violation_max"] = float(max(excess.max(), 0.0))

    rest_len = np.linalg.norm(skel.rest_offsets[1:].astype(np.float64), axis=-1)   # (J−1,)
    bones = np.nonzero(rest_len > 1e-6)[0] + 1
    if len(bones):
        length = np.linalg.norm(joints[:, bones] - joints[:, skel.parents[bones]], axis=-1)
        rel = np.abs(length - rest_len[bones - 1][None]) / rest_len[bones - 1][None]
        out["bone_length_error"], out["bone_length_error_max"] = float(rel.mean()), float(rel.max())
    else:
        out["bone_length_error"] = out["bone_length_error_max"] = math.nan

    out["loop_seam_error"] = loop_seam_error(motion.rot) if cyclic else math.nan
    return out


# ----------------------------------------------------------------------------- models


@dataclass
class EncoderBundle:
    """A loaded CLIP-family model with its tokenizer and pixel preprocessing."""

    model: Any
    tokenizer: Any
    image_size: int
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    path: Path
    device: torch.device


def _model_dir(model_dir: str | Path | None, env: str, what: str) -> Path:
    raw = model_dir if model_dir is not None else os.environ.get(env)
    if not raw:
        raise InputError("model_unavailable",
                         f"{what} needs a local model directory: set {env} or pass its path "
                         "(nothing is downloaded)", field=env)
    path = Path(raw).expanduser()
    if not (path / "config.json").is_file():
        raise InputError("model_unavailable",
                         f"{what} model not found at {path} (no config.json there; {env})", field=env)
    return path


def _pixel_stats(path: Path, image_size: int) -> tuple[int, tuple, tuple]:
    """Crop size, mean and std from preprocessor_config.json when the directory has one."""
    cfg_file = path / "preprocessor_config.json"
    if not cfg_file.is_file():
        return image_size, _CLIP_MEAN, _CLIP_STD
    cfg = json.loads(cfg_file.read_text())
    crop = cfg.get("crop_size", image_size)
    if isinstance(crop, dict):
        crop = crop.get("height", image_size)
    return int(crop), tuple(cfg.get("image_mean", _CLIP_MEAN)), tuple(cfg.get("image_std", _CLIP_STD))


def _load(model_cls_name: str, model_dir, env: str, what: str, device) -> EncoderBundle:
    import transformers  # noqa: PLC0415 (heavy; only metrics that need a model pay for it)

    path = _model_dir(model_dir, env, what)
    try:
        model = getattr(transformers, model_cls_name).from_pretrained(path, local_files_only=True)
        tokenizer = transformers.AutoTokenizer.from_pretrained(path, local_files_only=True)
    except (OSError, ValueError) as exc:
        raise InputError("model_unavailable", f"cannot load {what} from {path}: {exc}",
                         field=env) from None
    device = torch.device(device)
    model = model.to(device).eval()
    size, mean, std = _pixel_stats(path, int(model.config.vision_config.image_size))
    return EncoderBundle(model, tokenizer, size, mean, std, path, device)


def load_clip(model_dir: str | Path | None = None, device: str = "cpu") -> EncoderBundle:
    """CLIP (for MVFC) from ``model_dir`` or ``$S2M_CLIP_MODEL_DIR``; local files only."""
    return _load("CLIPModel", model_dir, CLIP_ENV, "CLIP", device)


def load_xclip(model_dir: str | Path | None = None, device: str = "cpu") -> EncoderBundle:
    """X-CLIP (for T2VA) from ``model_dir`` or ``$S2M_XCLIP_MODEL_DIR``; local files only."""
    return _load("XCLIPModel", model_dir, XCLIP_ENV, "X-CLIP", device)


def preprocess_images(images: np.ndarray, bundle: EncoderBundle) -> torch.Tensor:
    """(N, H, W, 3) uint8 → (N, 3, S, S) normalised: shorter side resized to S, centre crop."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
    S = bundle.image_size
    h, w = x.shape[-2:]
    scale = S / min(h, w)
    nh, nw = max(S, round(h * scale)), max(S, round(w * scale))
    x = torch.nn.functional.interpolate(x, size=(nh, nw), mode="bicubic", align_corners=False,
                                        antialias=True).clamp(0, 1)
    top, left = (nh - S) // 2, (nw - S) // 2
    x = x[:, :, top:top + S, left:left + S]
    mean = torch.tensor(bundle.mean).view(1, 3, 1, 1)
    std = torch.tensor(bundle.std).view(1, 3, 1, 1)
    return ((x - mean) / std).to(bundle.device)


def _features(out) -> torch.Tensor:
    # transformers ≥ 5 returns an output object whose pooler_output holds the projected features.
    return out if isinstance(out, torch.Tensor) else out.pooler_output


def _unit(x: torch.Tensor) -> torch.Tensor:
    return x / x.norm(dim=-1, keepdim=True).clamp_min(1e-12)


@torch.no_grad()
def text_video_alignment(prompt: str, frames: np.ndarray, xclip: EncoderBundle,
                         max_frames: int = 32) -> float:
    """T2VA: mean over frames of cos(X-CLIP text embedding, X-CLIP frame embedding).

    frames: (T, H, W, 3) uint8. X-CLIP's vision encoder exchanges messages between the frames of
    one clip, so frames are encoded in clips of the model's ``num_frames`` (n): C = ⌈min(T,
    max_frames)/n⌉ clips of evenly spaced frames (C·n indices over the whole video; a short video
    repeats frames). Each frame's projected CLS embedding is compared with the text's.
    """
    n = int(xclip.model.config.vision_config.num_frames)
    clips = max(1, math.ceil(min(len(frames), max_frames) / n))
    index = np.linspace(0, len(frames) - 1, clips * n).round().astype(int)
    tokens = xclip.tokenizer([prompt], return_tensors="pt", padding=True, truncation=True)
    tokens = {k: v.to(xclip.device) for k, v in tokens.items() if k in ("input_ids", "attention_mask")}
    text = _unit(_features(xclip.model.get_text_features(**tokens)))[0]          # (D,)
    pixels = preprocess_images(frames[index], xclip)                            # (C·n, 3, S, S)
    pooled = xclip.model.vision_model(pixel_values=pixels).pooler_output
    frame_emb = _unit(xclip.model.visual_projection(pooled))                    # (C·n, D)
    return float((frame_emb @ text).mean())


@torch.no_grad()
def multiview_consistency(views: np.ndarray, clip: EncoderBundle) -> float:
    """MVFC: views (T, K, H, W, 3) uint8, K ≥ 2 → mean over frames of the mean pairwise cosine."""
    T, K = views.shape[:2]
    if K < 2:
        raise ValueError("MVFC needs at least two views per frame")
    pixels = preprocess_images(views.reshape(T * K, *views.shape[2:]), clip)
    emb = _unit(_features(clip.model.get_image_features(pixel_values=pixels))).view(T, K, -1)
    sim = emb @ emb.transpose(1, 2)                                             # (T, K, K)
    off_diagonal = sim.sum(dim=(1, 2)) - sim.diagonal(dim1=1, dim2=2).sum(-1)
    return float((off_diagonal / (K * (K - 1))).mean())


def model_metrics(prompt: str, frames: np.ndarray | None = None, views: np.ndarray | None = None,
                  *, xclip: EncoderBundle | None = None, clip: EncoderBundle | None = None,
                  xclip_dir: str | Path | None = None, clip_dir: str | Path | None = None,
                  device: str = "cpu") -> dict[str, float]:
    """The paper's model-based metrics: ``t2va`` from frames (T, H, W, 3) uint8 and ``mvfc`` from
    views (T, K, H, W, 3) uint8. Pass loaded bundles (reuse across many cases) or directories;
    a missing model raises ``InputError("model_unavailable")``. Metrics whose input is None are
    left out.
    """
    out: dict[str, float] = {}
    if frames is not None:
        xclip = xclip or load_xclip(xclip_dir, device)
        out["t2va"] = text_video_alignment(prompt, frames, xclip)
    if views is not None:
        clip = clip or load_clip(clip_dir, device)
        out["mvfc"] = multiview_consistency(views, clip)
    return out
