"""Animated, skinned glTF 2.0 binary (GLB) export.

Layout of the written file:
  nodes 0..J-1   the joints, in skeleton order, each with its rest offset o_j as translation
  node J         the skinned mesh (no transform, as the spec recommends for skinned meshes)
  skin 0         joints 0..J-1 with inverse bind matrices
  animation i    one per clip, named by it: per joint rotation (unit quaternions, LINEAR); the
                 root's translation (t_root + o_root + δ_root); translation of any other joint
                 whose offsets δ are non-zero (o_j + δ_j); morph-target weights of the mesh
                 node when any clip has secondary motion.
Secondary motion (per-frame residuals of dynamic vertices) is compressed by PCA to at most K
morph targets per clip; the reconstruction error is returned so callers can report it. The mesh
holds every clip's targets one block after another (``mesh.extras.clipTargets``: per clip in
order, {name, first, count}); animation i animates all the weights, zero outside its own block.

Writing is deterministic: the same inputs give the same bytes.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.errors import ExportError
from pipeline.io.files import write_atomic
from pipeline.io.png import SHIPPED_TEXTURE_LEVEL, png_of
from pipeline.kinematics import axis_angle_to_quaternion
from pipeline.types import Animation, Rig, SecondaryMotion

_FLOAT, _UINT, _USHORT, _UBYTE = 5126, 5125, 5123, 5121
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


@dataclass
class MorphCompression:
    """PCA of secondary-motion residuals: residuals (T, D, 3) ≈ Σ_k weights[t, k] · targets[k].

    targets: (K, D, 3) float32; weights: (T, K) float32; errors in metres.
    """

    targets: np.ndarray
    weights: np.ndarray
    max_error: float
    rms_error: float


@dataclass
class ClipExport:
    """One clip's morph-target block in the written mesh."""

    name: str
    first_target: int
    morph_targets: int
    morph_max_error: float
    morph_rms_error: float


@dataclass
class ExportReport:
    """Sizes and the morph error of a written GLB; ``morph_*`` sum / take the worst over clips."""

    path: Path
    bytes: int
    morph_targets: int
    morph_max_error: float
    morph_rms_error: float
    clips: list[ClipExport]


def compress_residuals(secondary: SecondaryMotion, max_targets: int) -> MorphCompression:
    """Best rank-K approximation (SVD) of the (T, D·3) residual matrix, K ≤ max_targets.

    No mean is subtracted: a morph target adds to the rest shape, so zero weights must mean zero
    residual. Each weight column is scaled to peak at ±1 and its target scaled inversely, which
    keeps the stored weights readable without changing the product.
    """
    R = secondary.residuals.astype(np.float64)                  # (T, D, 3)
    T, D = R.shape[:2]
    flat = R.reshape(T, D * 3)
    if D == 0 or not np.any(flat):
        return MorphCompression(np.zeros((0, D, 3), np.float32), np.zeros((T, 0), np.float32), 0.0, 0.0)
    U, S, Vt = np.linalg.svd(flat, full_matrices=False)         # (T, r), (r,), (r, 3D)
    keep = S > S[0] * 1e-6
    K = int(min(max_targets, keep.sum()))
    U, S, Vt = U[:, :K], S[:K], Vt[:K]
    # Fix the sign of each component so the output is deterministic across LAPACK builds.
    sign = np.sign(Vt[np.arange(K), np.abs(Vt).argmax(1)])
    U, Vt = U * sign, Vt * sign[:, None]
    peak = np.abs(U).max(0)
    peak[peak == 0] = 1.0
    weights = U / peak                                          # (T, K), |w| ≤ 1
    targets = (S * peak)[:, None] * Vt                          # (K, 3D)
    approx = weights @ targets
    err = np.linalg.norm((approx - flat).reshape(T, D, 3), axis=-1)
    return MorphCompression(targets.reshape(K, D, 3).astype(np.float32), weights.astype(np.float32),
                            float(err.max()), float(np.sqrt((err**2).mean())))


class _GltfBuilder:
    """Accumulates buffer views and accessors into one binary buffer (4-byte aligned)."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        v = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target is not None:
            v["target"] = target
        self.blob.extend(data)
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, component: int, target: int | None = None,
                 minmax: bool = False, normalized: bool = False) -> int:
        array = np.ascontiguousarray(array)
        count = array.shape[0]
        width = int(np.prod(array.shape[1:])) if array.ndim > 1 else 1
        dtype = {_FLOAT: "<f4", _UINT: "<u4", _USHORT: "<u2", _UBYTE: "u1"}[component]
        data = array.astype(dtype).tobytes()
        acc = {"bufferView": self.view(data, target), "componentType": component, "count": count,
               "type": _TYPES[width]}
        if normalized:
            acc["normalized"] = True
        if minmax:
            flat = array.reshape(count, width).astype(np.float64 if component == _FLOAT else np.int64)
            cast = (lambda x: float(np.float32(x))) if component == _FLOAT else int
            acc["min"] = [cast(x) for x in flat.min(0)]
            acc["max"] = [cast(x) for x in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _png_bytes(image: np.ndarray) -> bytes:
    return png_of(image, SHIPPED_TEXTURE_LEVEL)


def _continuous_quaternions(rot: np.ndarray) -> np.ndarray:
    """(T, J, 3) axis-angle → (T, J, 4) unit quaternions (x, y, z, w), sign-continuous over time
    so LINEAR (slerp) interpolation takes the short arc between keys."""
    q = axis_angle_to_quaternion(torch.from_numpy(rot.astype(np.float64))).numpy()
    for t in range(1, len(q)):
        flip = (q[t] * q[t - 1]).sum(-1) < 0
        q[t][flip] *= -1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _mesh_primitive(b: _GltfBuilder, rig: Rig, morphs: list[tuple[MorphCompression, np.ndarray]]) -> dict:
    """The skinned primitive; ``morphs``: per clip, its compression and dynamic vertex ids (D,)."""
    mesh = rig.mesh
    attrs = {
        "POSITION": b.accessor(mesh.vertices, _FLOAT, _ARRAY_BUFFER, minmax=True),
        "NORMAL": b.accessor(mesh.vertex_normals(), _FLOAT, _ARRAY_BUFFER),
    }
    if mesh.uv is not None:
        attrs["TEXCOORD_0"] = b.accessor(mesh.uv, _FLOAT, _ARRAY_BUFFER)
    if mesh.colors is not None:
        attrs["COLOR_0"] = b.accessor(np.clip(mesh.colors, 0, 1), _FLOAT, _ARRAY_BUFFER)
    J = rig.skeleton.num_joints
    joints = np.where(rig.skin_weights > 0, rig.skin_indices, 0)
    attrs["JOINTS_0"] = b.accessor(joints, _UBYTE if J <= 256 else _USHORT, _ARRAY_BUFFER)
    attrs["WEIGHTS_0"] = b.accessor(rig.skin_weights, _FLOAT, _ARRAY_BUFFER)
    prim = {"attributes": attrs, "mode": 4, "material": 0,
            "indices": b.accessor(mesh.faces.reshape(-1), _UINT, _ELEMENT_ARRAY_BUFFER)}
    V = len(mesh.vertices)
    targets = []
    for morph, dynamic_ids in morphs:
        for target in morph.targets:                         # (D, 3) → dense (V, 3)
            dense = np.zeros((V, 3), np.float32)
            dense[dynamic_ids] = target
            targets.append({"POSITION": b.accessor(dense, _FLOAT, _ARRAY_BUFFER, minmax=True)})
    if targets:
        prim["targets"] = targets
    return prim


def _material(b: _GltfBuilder, rig: Rig, doc: dict) -> None:
    pbr: dict = {"metallicFactor": 0.0, "roughnessFactor": 0.9}
    tex = rig.mesh.texture
    if tex is not None and rig.mesh.uv is not None:
        doc["images"] = [{"bufferView": b.view(_png_bytes(tex)), "mimeType": "image/png"}]
        doc["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}]
        doc["textures"] = [{"sampler": 0, "source": 0}]
        pbr["baseColorTexture"] = {"index": 0}
    doc["materials"] = [{"name": "drawing", "pbrMetallicRoughness": pbr, "doubleSided": False}]


def _animation(b: _GltfBuilder, anim: Animation, weights: np.ndarray | None, mesh_node: int) -> dict:
    """One glTF animation of ``anim``; ``weights``: (T, K_all) morph weights of every target of
    the mesh, or None when the mesh has none."""
    motion, skel = anim.motion, anim.rig.skeleton
    T = motion.num_frames
    times = (np.arange(T, dtype=np.float64) / anim.fps).astype(np.float32)
    t_acc = b.accessor(times, _FLOAT, minmax=True)
    samplers, channels = [], []

    def channel(node: int, path: str, values: np.ndarray) -> None:
        samplers.append({"input": t_acc, "output": b.accessor(values, _FLOAT), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

    quats = _continuous_quaternions(motion.rot)                  # (T, J, 4)
    rest = skel.rest_offsets
    for j in range(skel.num_joints):
        channel(j, "rotation", quats[:, j])
        if j == 0:
            channel(0, "translation", rest[0] + motion.offsets[:, 0] + motion.root)
        elif np.any(motion.offsets[:, j] != 0):
            channel(j, "translation", rest[j] + motion.offsets[:, j])
    if weights is not None:
        channel(mesh_node, "weights", weights.reshape(-1))
    return {"name": anim.name, "samplers": samplers, "channels": channels}


def _compress_clips(anims: list[Animation], morph_targets: int) -> list[MorphCompression | None]:
    """Each clip's secondary motion compressed on its own (None: the clip has none)."""
    out: list[MorphCompression | None] = []
    for anim in anims:
        sec = anim.secondary
        out.append(compress_residuals(sec, morph_targets) if sec is not None and len(sec.vertex_ids)
                   else None)
    return out


def _clip_weights(anims: list[Animation], morphs: list[MorphCompression | None]) -> list[np.ndarray | None]:
    """Per clip (T_i, K_all) weights: the clip's own block filled, every other target at 0."""
    sizes = [0 if m is None else len(m.targets) for m in morphs]
    total = sum(sizes)
    if total == 0:
        return [None] * len(anims)
    out: list[np.ndarray | None] = []
    first = 0
    for anim, morph, k in zip(anims, morphs, sizes):
        w = np.zeros((anim.num_frames, total), np.float32)
        if morph is not None:
            w[:, first:first + k] = morph.weights
        out.append(w)
        first += k
    return out


def build_glb(obj: Animation | list[Animation] | Rig, morph_targets: int = 8
              ) -> tuple[bytes, list[MorphCompression | None]]:
    """Serialise a rig (rest pose), an animation or several clips of one rig into GLB bytes.

    Returns the bytes and, per clip, its morph compression (None without secondary motion).
    """
    anims = [obj] if isinstance(obj, Animation) else list(obj) if isinstance(obj, (list, tuple)) else []
    rig = anims[0].rig if anims else obj
    assert isinstance(rig, Rig)
    if any(a.rig is not rig for a in anims):
        raise ValueError("every clip of one GLB must share the rig object")
    if len({a.name for a in anims}) != len(anims):
        raise ValueError("clip names must differ")
    skel = rig.skeleton
    J = skel.num_joints
    b = _GltfBuilder()
    doc: dict = {"asset": {"version": "2.0", "generator": "sketch2motion"}, "scene": 0}
    morphs = _compress_clips(anims, morph_targets)
    blocks = [(m, a.secondary.vertex_ids) for a, m in zip(anims, morphs)
              if m is not None and a.secondary is not None and len(m.targets)]
    prim = _mesh_primitive(b, rig, blocks)
    _material(b, rig, doc)
    nodes: list[dict[str, object]] = []
    rest = skel.rest_offsets
    for j in range(J):
        node: dict[str, object] = {"name": skel.names[j], "translation": [float(x) for x in rest[j]]}
        kids = skel.children(j)
        if kids:
            node["children"] = kids
        node["extras"] = {"label": skel.labels[j], "side": skel.sides[j]}
        nodes.append(node)
    mesh_node = J
    nodes.append({"name": "character", "mesh": 0, "skin": 0})
    mesh_doc: dict = {"name": "character", "primitives": [prim]}
    if "targets" in prim:
        mesh_doc["weights"] = [0.0] * len(prim["targets"])
        mesh_doc["extras"] = _target_extras(anims, morphs)
    doc["nodes"] = nodes
    doc["meshes"] = [mesh_doc]
    assert rig.inverse_bind is not None  # filled in by Rig.__post_init__
    ibm = np.transpose(rig.inverse_bind, (0, 2, 1)).reshape(J, 16)   # glTF matrices are column-major
    doc["skins"] = [{"joints": list(range(J)), "skeleton": 0, "inverseBindMatrices": b.accessor(ibm, _FLOAT)}]
    doc["scenes"] = [{"nodes": [0, mesh_node]}]
    if anims:
        weights = _clip_weights(anims, morphs)
        doc["animations"] = [_animation(b, a, w, mesh_node) for a, w in zip(anims, weights)]
    doc["extras"] = {"morphology": rig.morphology,
                     "morphology_confidence": float(rig.morphology_confidence)}
    doc["bufferViews"], doc["accessors"] = b.views, b.accessors
    while len(b.blob) % 4:
        b.blob.append(0)
    doc["buffers"] = [{"byteLength": len(b.blob)}]
    js = json.dumps(doc, separators=(",", ":"), sort_keys=True, allow_nan=False).encode()  # strict JSON
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(b.blob)
    out = struct.pack("<4sII", b"glTF", 2, total)
    out += struct.pack("<I4s", len(js), b"JSON") + js
    out += struct.pack("<I4s", len(b.blob), b"BIN\x00") + bytes(b.blob)
    return out, morphs


def _target_extras(anims: list[Animation], morphs: list[MorphCompression | None]) -> dict:
    """Names of the morph targets and each clip's block. A one-clip file keeps the names it
    always had (``secondary_k``); with several clips they are ``<clip>/secondary_k``."""
    names, blocks, first = [], [], 0
    for anim, morph in zip(anims, morphs):
        k = 0 if morph is None else len(morph.targets)
        prefix = "" if len(anims) == 1 else f"{anim.name}/"
        names += [f"{prefix}secondary_{i}" for i in range(k)]
        blocks.append({"name": anim.name, "first": first, "count": k})
        first += k
    extras: dict = {"targetNames": names}
    if len(anims) > 1:
        extras["clipTargets"] = blocks
    return extras


def export_glb(obj: Animation | list[Animation] | Rig, path: str | Path, morph_targets: int = 8
               ) -> ExportReport:
    """Write ``obj`` as a GLB at ``path`` atomically; returns sizes and morph errors per clip."""
    try:
        data, morphs = build_glb(obj, morph_targets)
        write_atomic(Path(path), data)
    except OSError as exc:
        raise ExportError(f"cannot write {path}: {exc}") from exc
    anims = [obj] if isinstance(obj, Animation) else list(obj) if isinstance(obj, (list, tuple)) else []
    clips, first = [], 0
    for anim, morph in zip(anims, morphs):
        k = 0 if morph is None else len(morph.targets)
        clips.append(ClipExport(anim.name, first, k, 0.0 if morph is None else morph.max_error,
                                0.0 if morph is None else morph.rms_error))
        first += k
    return ExportReport(Path(path), len(data), first,
                        max((c.morph_max_error for c in clips), default=0.0),
                        max((c.morph_rms_error for c in clips), default=0.0), clips)
