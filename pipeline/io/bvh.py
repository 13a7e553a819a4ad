"""BVH (Biovision Hierarchy) motion capture: a strict reader and a writer.

The reader takes hostile bytes and either returns a `BvhClip` or raises `InputError` with
``invalid_motion`` (truncated, non-finite values, unknown or repeated channels, duplicate joint
names, several roots, no frames) or ``motion_too_large`` (more bytes, joints or frames than
`InputLimits` allow, checked before the values are decoded). It never recurses, so a deeply
nested hierarchy cannot exhaust the stack.

Conventions of the format as read here (and written by `write_bvh`):
* A joint's translation in its parent's frame is its ``OFFSET``; position channels, when present,
  replace the offset for that frame (the root's are its absolute position).
* Rotation channels are Euler angles in degrees, applied in the order listed: ``Zrotation
  Xrotation Yrotation`` means R = Rz · Rx · Ry (intrinsic), acting on column vectors.
* ``End Site`` blocks become joints without channels (``end_site`` True), named after their
  parent with an ``_end`` suffix: they give the last bone of a chain its direction.

Shapes: F frames, J joints (end sites included), C channels.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import InputError
from pipeline.io.limits import InputLimits

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_BY_KEY = {c.lower(): c for c in CHANNEL_NAMES}
_FIELD = "motion"


def _invalid(message: str) -> InputError:
    return InputError("invalid_motion", f"the BVH file {message}", field=_FIELD)


def _too_large(message: str) -> InputError:
    return InputError("motion_too_large", f"the BVH file {message}", field=_FIELD)


@dataclass
class BvhClip:
    """A parsed BVH file.

    names: J unique joint names; parents: (J,) int64, topological (file order), root −1;
    offsets: (J, 3) float64 rest translation in the parent's frame (file units);
    channels: per joint, its channel names (`CHANNEL_NAMES` spelling), in file order;
    end_site: (J,) bool; frame_time: seconds per frame; values: (F, C) float64, C the sum of all
    joints' channel counts in hierarchy order.
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    end_site: np.ndarray
    frame_time: float
    values: np.ndarray
    _columns: list[int] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if not self._columns:
            starts, total = [], 0
            for ch in self.channels:
                starts.append(total)
                total += len(ch)
            self._columns = starts

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_frames(self) -> int:
        return self.values.shape[0]

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (self.num_frames - 1) * self.frame_time

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions with every rotation zero and the offsets as translations."""
        pos = np.zeros((self.num_joints, 3))
        for j in range(self.num_joints):
            p = int(self.parents[j])
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per frame and joint: rotations (F, J, 3, 3) and translations (F, J, 3) in the parent's
        frame (the offset, or the position channels where a joint has them)."""
        from scipy.spatial.transform import Rotation  # noqa: PLC0415

        F, J = self.num_frames, self.num_joints
        rot = np.tile(np.eye(3), (F, J, 1, 1))
        trans = np.tile(self.offsets[None], (F, 1, 1))
        for j, chans in enumerate(self.channels):
            start = self._columns[j]
            order = [c[0] for c in chans if c.endswith("rotation")]
            if order:
                cols = [start + k for k, c in enumerate(chans) if c.endswith("rotation")]
                rot[:, j] = Rotation.from_euler("".join(order).upper(), self.values[:, cols],
                                                degrees=True).as_matrix()
            for k, c in enumerate(chans):
                if c.endswith("position"):
                    trans[:, j, "XYZ".index(c[0])] = self.values[:, start + k]
        return rot, trans

    def world_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 3, 3) and positions (F, J, 3) of every joint at every frame."""
        rot, trans = self.local_transforms()
        R = np.empty_like(rot)
        P = np.empty_like(trans)
        for j in range(self.num_joints):
            p = int(self.parents[j])
            if p < 0:
                R[:, j], P[:, j] = rot[:, j], trans[:, j]
            else:
                R[:, j] = R[:, p] @ rot[:, j]
                P[:, j] = P[:, p] + (R[:, p] @ trans[:, j, :, None])[..., 0]
        return R, P


# ----------------------------------------------------------------------------- reading


class _Tokens:
    """Whitespace tokens of the hierarchy part with a cursor; running out means truncation."""

    def __init__(self, text: str):
        self.items = text.split()
        self.pos = 0

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise _invalid(f"is truncated: expected {what} at the end of the file")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> None:
        tok = self.next(repr(word))
        if tok.upper() != word.upper():
            raise _invalid(f"has {tok[:40]!r} where {word!r} was expected")

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise _invalid(f"has {tok[:40]!r} where a number ({what}) was expected") from None
        if not math.isfinite(value):
            raise _invalid(f"has a non-finite {what} ({tok[:20]})")
        return value


def read_bvh(data: bytes, limits: InputLimits | None = None) -> BvhClip:
    """Parse BVH bytes under ``limits`` (``max_motion_bytes``, ``max_motion_joints``,
    ``max_motion_frames``). Raises ``invalid_motion`` / ``motion_too_large`` (see module doc)."""
    limits = limits or InputLimits()
    if len(data) > limits.max_motion_bytes:
        raise _too_large(f"has {len(data)} bytes; the limit is {limits.max_motion_bytes}")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise _invalid("is not text (UTF-8)") from None
    split = re.search(r"(?m)^\s*MOTION\s*$", text)
    if split is None:
        raise _invalid("has no MOTION section (truncated?)")
    names, parents, offsets, channels, end_site = _read_hierarchy(_Tokens(text[:split.start()]), limits)
    num_channels = sum(len(c) for c in channels)
    frames, frame_time, values = _read_motion(text[split.end():], num_channels, limits)
    return BvhClip(names, np.asarray(parents, np.int64), np.asarray(offsets, np.float64).reshape(-1, 3),
                   channels, np.asarray(end_site, bool), frame_time, values)


def _read_hierarchy(tok: _Tokens, limits: InputLimits):
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    end_site: list[bool] = []
    stack: list[int] = []             # open joints, innermost last
    pending: tuple[str, bool] | None = (_read_name(tok, "the root's name"), False)
    while True:
        if pending is not None:
            name, is_end = pending
            pending = None
            if len(names) >= limits.max_motion_joints:
                raise _too_large(f"has more than {limits.max_motion_joints} joints (the limit)")
            parent = stack[-1] if stack else -1
            if is_end:
                name = _end_site_name(names[parent], names)
            elif name in names:
                raise _invalid(f"names two joints {name[:60]!r}")
            if is_end:
                tok.expect("{")
            tok.expect("OFFSET")
            offset = (tok.number("offset"), tok.number("offset"), tok.number("offset"))
            chans = () if is_end else _read_channels(tok, name)
            names.append(name)
            parents.append(parent)
            offsets.append(offset)
            channels.append(chans)
            end_site.append(is_end)
            stack.append(len(names) - 1)
            continue
        word = tok.next("'}' closing a joint") if stack else None
        if word is None:
            break
        if word == "}":
            stack.pop()
        elif word.upper() == "JOINT":
            if end_site[stack[-1]]:
                raise _invalid("has a JOINT inside an End Site")
            pending = (_read_name(tok, "a joint name"), False)
        elif word.upper() == "END":
            tok.expect("Site")
            if end_site[stack[-1]]:
                raise _invalid("has an End Site inside an End Site")
            pending = ("", True)
        else:
            raise _invalid(f"has {word[:40]!r} where JOINT, End Site or '}}' was expected")
    if tok.pos < len(tok.items):
        extra = tok.items[tok.pos]
        what = "a second ROOT (only one skeleton per file is read)" if extra.upper() == "ROOT" \
            else f"{extra[:40]!r} after the hierarchy"
        raise _invalid(f"has {what}")
    if not any(channels):
        raise _invalid("has no channels: nothing moves")
    return names, parents, offsets, channels, end_site


def _read_name(tok: _Tokens, what: str) -> str:
    """A joint's name up to its '{' (a few exporters put spaces in names: 'Bip01 L Thigh')."""
    words: list[str] = []
    while True:
        word = tok.next(what if not words else "'{' opening a joint")
        if word == "{":
            break
        words.append(word)
        if len(words) > 8:
            raise _invalid(f"has a joint name that does not end: {' '.join(words)[:60]!r}")
    if not words:
        raise _invalid("has a joint without a name")
    return " ".join(words)


def _end_site_name(parent_name: str, names: list[str]) -> str:
    name, k = f"{parent_name}_end", 1
    while name in names:
        k += 1
        name = f"{parent_name}_end{k}"
    return name


def _read_channels(tok: _Tokens, joint: str) -> tuple[str, ...]:
    tok.expect("CHANNELS")
    count_tok = tok.next("a channel count")
    if not count_tok.isdigit() or int(count_tok) > len(CHANNEL_NAMES):
        raise _invalid(f"joint {joint[:60]!r} has a channel count of {count_tok[:20]!r} (0 to 6)")
    chans = []
    for _ in range(int(count_tok)):
        raw = tok.next("a channel name")
        name = _CHANNEL_BY_KEY.get(raw.lower())
        if name is None:
            raise _invalid(f"joint {joint[:60]!r} has an unknown channel {raw[:40]!r} (known: "
                           f"{', '.join(CHANNEL_NAMES)})")
        if name in chans:
            raise _invalid(f"joint {joint[:60]!r} lists the channel {name} twice")
        chans.append(name)
    rotations = sum(c.endswith("rotation") for c in chans)
    positions = len(chans) - rotations
    if rotations not in (0, 3) or positions not in (0, 3):
        raise _invalid(f"joint {joint[:60]!r} has {rotations} rotation and {positions} position "
                       "channels (each must be 0 or 3)")
    return tuple(chans)


_FRAMES = re.compile(r"\s*Frames\s*:\s*(\S+)\s+Frame\s+Time\s*:\s*(\S+)", re.IGNORECASE)


def _read_motion(text: str, num_channels: int, limits: InputLimits) -> tuple[int, float, np.ndarray]:
    head = _FRAMES.match(text)
    if head is None:
        raise _invalid("has no 'Frames:' and 'Frame Time:' lines after MOTION")
    try:
        frames = int(head.group(1))
        frame_time = float(head.group(2))
    except ValueError:
        raise _invalid(f"has an unreadable frame count or frame time "
                       f"({head.group(1)[:20]!r}, {head.group(2)[:20]!r})") from None
    if frames <= 0:
        raise _invalid(f"has {frames} frames: there is no motion")
    if frames > limits.max_motion_frames:
        raise _too_large(f"has {frames} frames; the limit is {limits.max_motion_frames}")
    if not math.isfinite(frame_time) or not 1e-4 <= frame_time <= 10.0:
        raise _invalid(f"has a frame time of {head.group(2)[:20]} s (between 0.0001 and 10)")
    tokens = text[head.end():].split()
    expected = frames * num_channels
    if len(tokens) < expected:
        done = len(tokens) // max(num_channels, 1)
        raise _invalid(f"is truncated: {frames} frames of {num_channels} channels announced, "
                       f"{done} complete frames found")
    if len(tokens) > expected:
        raise _invalid(f"has {len(tokens) - expected} values after the last of its {frames} frames")
    try:
        values = np.array(tokens, dtype=np.float64).reshape(frames, num_channels)
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise _invalid(f"has {bad[:40]!r} where a channel value was expected") from None
    finite = np.isfinite(values)
    if not finite.all():
        f, c = np.argwhere(~finite)[0]
        raise _invalid(f"has a NaN or infinite value at frame {int(f)}, channel {int(c)}")
    return frames, frame_time, values


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------------- writing

_SAFE_NAME = re.compile(r"[^A-Za-z0-9_.:\-]")
_MAX_INDENT = 24   # levels; deeper joints are not indented further (readers ignore whitespace)


def bvh_joint_names(names: list[str]) -> list[str]:
    """Joint names BVH readers accept (one token, no braces), kept unique."""
    out: list[str] = []
    for name in names:
        safe = _SAFE_NAME.sub("_", name) or "joint"
        candidate, k = safe, 1
        while candidate in out:
            k += 1
            candidate = f"{safe}_{k}"
        out.append(candidate)
    return out


def write_bvh(names: list[str], parents: np.ndarray, offsets: np.ndarray, rotations: np.ndarray,
              translations: np.ndarray, fps: float, moving: np.ndarray | None = None,
              end_sites: np.ndarray | None = None) -> str:
    """A BVH text of a skeleton in motion (channels ``Z X Y`` rotation order, degrees).

    names: J; parents: (J,) topological, root −1; offsets: (J, 3) rest translations in the
    parent's frame; rotations: (T, J, 3, 3) local rotations; translations: (T, J, 3) local
    translations (row 0 of each frame is the root's position); moving: (J,) bool, joints whose
    translation changes and so get position channels (the root always does); end_sites: (J, 3)
    End Site offsets for leaf joints (default: half the joint's own offset, or 5 cm up).
    """
    from scipy.spatial.transform import Rotation  # noqa: PLC0415

    names = bvh_joint_names(list(names))
    parents = np.asarray(parents, np.int64)
    J = len(names)
    T = rotations.shape[0]
    moving = np.zeros(J, bool) if moving is None else np.asarray(moving, bool).copy()
    moving[0] = True
    children: list[list[int]] = [[] for _ in range(J)]
    for j in range(1, J):
        children[int(parents[j])].append(j)
    euler = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True)
    euler = np.unwrap(euler.reshape(T, J, 3), axis=0, period=360.0)     # (T, J, 3) Z, X, Y
    lines = ["HIERARCHY"]
    columns: list[np.ndarray] = []
    # Depth first without recursion: ("open", j, depth) writes a joint's header and schedules
    # its children and its closing brace; ("close", j, depth) writes the brace.
    todo: list[tuple[str, int, int]] = [("open", 0, 0)]
    while todo:
        step, j, depth = todo.pop()
        pad = "  " * min(depth, _MAX_INDENT)
        if step == "close":
            lines.append(f"{pad}}}")
            continue
        lines += [f"{pad}{'ROOT' if j == 0 else 'JOINT'} {names[j]}", f"{pad}{{",
                  f"{pad}  OFFSET {_fmt(offsets[j])}"]
        if moving[j]:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
            columns.append(translations[:, j])
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        columns.append(euler[:, j])
        if not children[j]:
            tip = end_sites[j] if end_sites is not None else _default_end_site(offsets[j])
            lines += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {_fmt(tip)}", f"{pad}  }}"]
        todo.append(("close", j, depth))
        todo += [("open", c, depth + 1) for c in reversed(children[j])]
    motion = np.concatenate(columns, axis=1)                               # (T, C)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / fps:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    return "\n".join(lines) + "\n"


def _default_end_site(offset: np.ndarray) -> np.ndarray:
    length = float(np.linalg.norm(offset))
    return np.asarray(offset) * 0.5 if length > 1e-6 else np.array([0.0, 0.05, 0.0])


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6f}" for x in v)


def animation_bvh(animation) -> str:
    """An `Animation`'s skeleton and motion as BVH text: the rig's joints (names made BVH-safe),
    rest offsets in metres, +Y up, the character facing +Z; the root's position channels carry
    t_root + o_root + δ_root, and any other joint whose offsets δ move gets position channels
    (o_j + δ_j), as the GLB's translation channels do. Secondary (vertex) motion has no place in
    a BVH and is left out."""
    from pipeline.kinematics import axis_angle_to_matrix  # noqa: PLC0415 (torch, lazily)

    import torch  # noqa: PLC0415

    sk = animation.rig.skeleton
    motion = animation.motion
    rest = sk.rest_offsets.astype(np.float64)
    with torch.no_grad():
        rotations = axis_angle_to_matrix(torch.as_tensor(motion.rot, dtype=torch.float64)).numpy()
    translations = rest[None] + motion.offsets.astype(np.float64)
    translations[:, 0] += motion.root
    moving = np.abs(motion.offsets).max(axis=0).max(axis=-1) > 0
    return write_bvh(sk.names, sk.parents, rest, rotations, translations, animation.fps, moving=moving)
