"""Joint motion read back from an exported GLB, independently of the exporter: the node tree,
each node's rest TRS, the animation's channels sampled at their key times (LINEAR
interpolation; the exporter keys every frame), world transforms composed down the tree, and
the joints' ``label`` / ``side`` extras. Used by the semantic suite to check what a prompt's
animation does, the way a viewer would show it."""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_COMPONENTS = {5126: ("<f4", 4), 5125: ("<u4", 4), 5123: ("<u2", 2), 5121: ("u1", 1)}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (x, y, z, w) → (..., 3, 3)."""
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


@dataclass
class GlbMotion:
    """world: (T, J, 4, 4) joint world transforms per key frame; times: (T,) seconds; labels,
    sides: per joint (from the node extras); parents: (J,) joint index of each joint's parent
    joint (−1 at the top); height: the mesh's bind-pose extent along +Y (metres)."""

    times: np.ndarray
    world: np.ndarray
    labels: list[str]
    sides: list[str]
    parents: np.ndarray
    height: float
    min_y: float

    @property
    def positions(self) -> np.ndarray:
        """(T, J, 3) joint world positions."""
        return self.world[:, :, :3, 3]

    def joints(self, label: str, side: str | None = None) -> list[int]:
        return [j for j, (l, s) in enumerate(zip(self.labels, self.sides))
                if l == label and (side is None or s == side)]


def read_glb(path: str | Path, animation: int | str = 0) -> GlbMotion:
    """The joint motion of one of the file's animations (by index or by name)."""
    data = Path(path).read_bytes()
    magic, _, length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ValueError(f"{path}: not a GLB")
    chunks, off = {}, 12
    while off < length:
        size, kind = struct.unpack_from("<I4s", data, off)
        chunks[kind] = data[off + 8: off + 8 + size]
        off += 8 + size
    doc = json.loads(chunks[b"JSON"])
    binary = chunks.get(b"BIN\x00", b"")

    def accessor(i: int) -> np.ndarray:
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype, size = _COMPONENTS[acc["componentType"]]
        width = _WIDTH[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride", size * width)
        rows = [np.frombuffer(binary, dtype, width, start + k * stride) for k in range(acc["count"])] \
            if stride != size * width else [np.frombuffer(binary, dtype, acc["count"] * width, start)]
        return np.concatenate(rows).reshape(acc["count"], width).astype(np.float64)

    nodes = doc["nodes"]
    N = len(nodes)
    parent = np.full(N, -1)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            parent[c] = i
    anims = doc["animations"]
    anim = anims[animation] if isinstance(animation, int) else \
        next(a for a in anims if a.get("name") == animation)
    times = None
    keyed: dict[tuple[int, str], np.ndarray] = {}
    for ch in anim["channels"]:
        sampler = anim["samplers"][ch["sampler"]]
        t = accessor(sampler["input"])[:, 0]
        times = t if times is None or len(t) > len(times) else times
        if ch["target"]["path"] in ("rotation", "translation", "scale"):
            keyed[(ch["target"]["node"], ch["target"]["path"])] = (t, accessor(sampler["output"]))
    T = len(times)

    def track(i: int, path: str, rest: list[float]) -> np.ndarray:
        if (i, path) not in keyed:
            return np.tile(np.asarray(rest, float), (T, 1))
        t, v = keyed[(i, path)]
        return np.stack([np.interp(times, t, v[:, k]) for k in range(v.shape[1])], -1)

    local = np.tile(np.eye(4), (T, N, 1, 1))
    for i, n in enumerate(nodes):
        if "matrix" in n:
            local[:, i] = np.asarray(n["matrix"], float).reshape(4, 4).T
            continue
        tr = track(i, "translation", n.get("translation", [0, 0, 0]))
        q = track(i, "rotation", n.get("rotation", [0, 0, 0, 1]))
        sc = track(i, "scale", n.get("scale", [1, 1, 1]))
        local[:, i, :3, :3] = _quat_matrix(q) * sc[:, None, :]
        local[:, i, :3, 3] = tr
    world = np.empty_like(local)
    done = np.zeros(N, bool)

    def resolve(i: int) -> None:
        if done[i]:
            return
        if parent[i] >= 0:
            resolve(parent[i])
            world[:, i] = world[:, parent[i]] @ local[:, i]
        else:
            world[:, i] = local[:, i]
        done[i] = True

    for i in range(N):
        resolve(i)
    joints = doc["skins"][0]["joints"]
    index = {n: k for k, n in enumerate(joints)}
    jparent = []
    for n in joints:
        p = parent[n]
        while p >= 0 and p not in index:
            p = parent[p]
        jparent.append(index.get(p, -1))
    extras = [nodes[n].get("extras", {}) for n in joints]
    pos_acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    return GlbMotion(times, world[:, joints], [e.get("label", "other") for e in extras],
                     [e.get("side", "center") for e in extras], np.asarray(jparent),
                     float(pos_acc["max"][1] - pos_acc["min"][1]), float(pos_acc["min"][1]))
