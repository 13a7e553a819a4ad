"""What a prompt's animation must show, measured on the joints read back from the GLB
(`glb_motion.GlbMotion`). Each check is a function of the motion returning (passed, detail);
heights and distances are in fractions of the character's height h, turns in degrees. Parts
are found by the joints' ``label`` / ``side`` extras only, as a viewer of the file would."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tests.semantic.glb_motion import GlbMotion

Result = tuple[bool, str]


@dataclass
class Check:
    name: str
    fn: Callable[[GlbMotion], Result]
    window: tuple[float, float] = (0.0, 1.0)

    def __call__(self, m: GlbMotion) -> Result:
        a, b = self.window
        T = len(m.times)
        lo, hi = int(round(a * (T - 1))), int(round(b * (T - 1))) + 1
        ok, detail = self.fn(_slice(m, lo, hi))
        where = "" if self.window == (0.0, 1.0) else f" [{a:.2f}–{b:.2f}]"
        return ok, f"{self.name}{where}: {detail}"

    def during(self, a: float, b: float) -> "Check":
        return Check(self.name, self.fn, (a, b))


def _slice(m: GlbMotion, lo: int, hi: int) -> GlbMotion:
    return GlbMotion(m.times[lo:hi], m.world[lo:hi], m.labels, m.sides, m.parents, m.height, m.min_y)


# ----------------------------------------------------------------------------- body parts

def _tips(m: GlbMotion, label: str) -> list[int]:
    """Joints of ``label`` with no child of the same label (the end of each such chain)."""
    js = m.joints(label)
    return [j for j in js if not any(m.parents[c] == j and m.labels[c] == label for c in range(len(m.labels)))]


def hand(m: GlbMotion, side: str) -> int | None:
    for label in ("hand", "arm_lower", "arm_upper"):
        js = [j for j in _tips(m, label) if m.sides[j] == side]
        if js:
            return max(js, key=lambda j: m.positions[0, j, 1])
    return None


def shoulder(m: GlbMotion, side: str) -> int | None:
    js = [j for j in m.joints("arm_upper", side) if m.labels[m.parents[j]] != "arm_upper"]
    return max(js, key=lambda j: m.positions[0, j, 1]) if js else None


def feet(m: GlbMotion) -> list[int]:
    """The end of every leg chain."""
    out = []
    for j in m.joints("leg_upper"):
        if m.labels[m.parents[j]] in ("leg_upper", "leg_lower", "foot"):
            continue
        k = j
        while True:
            kids = [c for c in range(len(m.labels)) if m.parents[c] == k and m.labels[c] in ("leg_lower", "foot")]
            if not kids:
                break
            k = kids[0]
        out.append(k)
    return out


def front_feet(m: GlbMotion) -> list[int]:
    fs = feet(m)
    if len(fs) < 4:
        return []
    z = m.positions[0, fs, 2]
    return [f for f, zz in zip(fs, z) if zz > np.median(z)]


def hind_feet(m: GlbMotion) -> list[int]:
    fr = front_feet(m)
    return [f for f in feet(m) if f not in fr]


def head(m: GlbMotion) -> int:
    for label in ("head", "neck", "spine"):
        js = m.joints(label)
        if js:
            return max(js, key=lambda j: (m.positions[0, j, 1] + m.positions[0, j, 2], j))
    return int(np.argmax(m.positions[0, :, 1]))


def top(m: GlbMotion) -> int:
    return int(np.argmax(m.positions[0, :, 1]))


def yaw(m: GlbMotion, j: int = 0) -> np.ndarray:
    """(T,) unwrapped facing (radians, +left) of joint j's +Z axis."""
    fwd = m.world[:, j, :3, 2]
    return np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2]))


def in_body_frame(m: GlbMotion, j: int) -> np.ndarray:
    """(T, 3) position of joint j relative to the root, in the root's yawed frame (+Z forward)."""
    rel = m.positions[:, j] - m.positions[:, 0]
    th = yaw(m)
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * rel[:, 0] - s * rel[:, 2], rel[:, 1], s * rel[:, 0] + c * rel[:, 2]], -1)


def runs(mask: np.ndarray) -> int:
    """Number of separate runs of True."""
    mask = np.asarray(mask, bool)
    return int(mask[0]) + int(np.sum(mask[1:] & ~mask[:-1])) if len(mask) else 0


def _other(side: str) -> str:
    return {"left": "right", "right": "left"}[side]


# ----------------------------------------------------------------------------- checks

def raised(m: GlbMotion, side: str) -> np.ndarray | None:
    """(T,) bool: the hand is above its shoulder — and, for an arm drawn already raised, higher
    than at rest by a tenth of the arm's length."""
    h, sh = hand(m, side), shoulder(m, side)
    if h is None or sh is None:
        return None
    arm = np.linalg.norm(m.positions[0, h] - m.positions[0, sh])
    above = m.positions[:, h, 1] - m.positions[:, sh, 1]
    return above > max(0.0, above[0] + 0.1 * arm) if above[0] > 0 else above > 0


def hand_up(side: str, share: float = 0.25) -> Check:
    """The named hand (or both) raised above its shoulder for ``share`` of the clip; the other
    not (for under 10 %)."""
    def fn(m):
        sides = ("left", "right") if side == "both" else (side,)
        out = []
        for s in sides:
            r = raised(m, s)
            if r is None:
                return False, f"no {s} arm"
            out.append(float(np.mean(r)))
        ok = all(u >= share for u in out)
        detail = ", ".join(f"{s} hand up {u:.0%}" for s, u in zip(sides, out))
        if side != "both":
            r = raised(m, _other(side))
            if r is not None:
                other = float(np.mean(r))
                ok = ok and other < 0.1
                detail += f", {_other(side)} hand up {other:.0%}"
        return ok, detail
    return Check(f"{side} hand above shoulder ≥{share:.0%}", fn)


def hand_forward(side: str, reach: float = 0.35) -> Check:
    """The named hand goes ≥ ``reach`` arm lengths in front of its shoulder, further than the other."""
    def fn(m):
        h, sh = hand(m, side), shoulder(m, side)
        if h is None or sh is None:
            return False, f"no {side} arm"
        arm = np.linalg.norm(m.positions[0, h] - m.positions[0, sh])
        fwd = float((in_body_frame(m, h)[:, 2] - in_body_frame(m, sh)[:, 2]).max() / arm)
        ho, so = hand(m, _other(side)), shoulder(m, _other(side))
        other = float((in_body_frame(m, ho)[:, 2] - in_body_frame(m, so)[:, 2]).max() / arm) if ho is not None else 0.0
        return fwd >= reach and fwd > other + 0.15, f"{side} {fwd:.2f} arm lengths forward, other {other:.2f}"
    return Check(f"{side} hand forward ≥{reach}", fn)


def _rise(m: GlbMotion, j: int) -> float:
    return float((m.positions[:, j, 1] - m.positions[0, j, 1]).max() / m.height)


def foot_rises(side: str, rise: float = 0.3, which: str = "any") -> Check:
    """The named foot rises ≥ ``rise`` h while the other of the pair stays planted (moves < 0.05 h)."""
    def fn(m):
        pool = {"any": feet(m), "front": front_feet(m), "hind": hind_feet(m)}[which] or feet(m)
        named = [f for f in pool if m.sides[f] == side]
        other = [f for f in pool if m.sides[f] == _other(side)]
        if not named:
            return False, f"no {side} foot"
        r = max(_rise(m, f) for f in named)
        drift = max((float(np.linalg.norm(m.positions[:, f] - m.positions[0, f], axis=-1).max() / m.height)
                     for f in other), default=0.0)
        return r >= rise and drift < 0.05, f"{side} foot rises {r:.2f} h, other moves {drift:.2f} h"
    return Check(f"{side} {which} foot rises ≥{rise} h", fn)


def feet_alternate(rise: float = 0.04) -> Check:
    """Two feet each rise ≥ ``rise`` h, at different times (stepping, not hopping)."""
    def fn(m):
        fs = feet(m)[:2]
        if len(fs) < 2:
            return False, "needs two feet"
        lift = [(m.positions[:, f, 1] - m.positions[0, f, 1]) / m.height for f in fs]
        up = [l > rise for l in lift]
        apart = bool(np.any(up[0] & ~up[1]) and np.any(up[1] & ~up[0]))
        return apart, f"feet rise {lift[0].max():.2f} / {lift[1].max():.2f} h, alternating: {apart}"
    return Check(f"feet step ≥{rise} h", fn)


def head_dips(times: int = 2, below: float = 0.5) -> Check:
    """The head goes under ``below`` × its rest height at least ``times`` separate times."""
    def fn(m):
        j = head(m)
        y = m.positions[:, j, 1] - m.min_y
        y0 = y[0]
        n = runs(y < below * y0)
        return n >= times, f"head under {below:.0%} of its height {n}× (lowest {y.min() / y0:.0%})"
    return Check(f"head dips under {below:.0%} ≥{times}×", fn)


def head_lowers(by: float = 0.1) -> Check:
    """The head (or top joint) comes down by ≥ ``by`` h at some point."""
    def fn(m):
        j = head(m)
        d = float((m.positions[0, j, 1] - m.positions[:, j, 1]).max() / m.height)
        return d >= by, f"head lowers {d:.2f} h"
    return Check(f"head lowers ≥{by} h", fn)


def head_pitch(m: GlbMotion) -> np.ndarray:
    """(T,) degrees the head's forward axis points down, relative to the root's."""
    def down(j):
        return np.degrees(np.arcsin(np.clip(-m.world[:, j, 1, 2], -1, 1)))
    rel = down(head(m)) - down(0)
    return rel - rel[0]


def nods(times: int = 2, degrees: float = 10) -> Check:
    """The head tips forward by ≥ ``degrees`` and back at least ``times`` times."""
    def fn(m):
        p = head_pitch(m)
        n = runs(p > degrees)
        return n >= times, f"head tips down {n}× (deepest {p.max():.0f}°)"
    return Check(f"head nods ≥{times}×", fn)


def hips_lower(by: float = 0.15) -> Check:
    """The hips (the rearmost leg tops, the root for a legless body) end ≥ ``by`` h lower."""
    def fn(m):
        tops = [j for j in m.joints("leg_upper") if m.labels[m.parents[j]] not in ("leg_upper",)]
        if tops:
            z = m.positions[0, tops, 2]
            tops = [j for j, zz in zip(tops, z) if zz <= z.min() + 0.1 * m.height]
            y = m.positions[:, tops, 1].mean(1)
        else:
            y = m.positions[:, top(m), 1]
        drop = float((y[0] - y[-1]) / m.height)
        return drop >= by, f"hips end {drop:.2f} h lower"
    return Check(f"hips end ≥{by} h lower", fn)


def turns(degrees: float = 150, sign: int = 0, cumulative: bool = False) -> Check:
    """The facing turns by ≥ ``degrees`` (to the left for sign +1, right −1; summed along the
    way when cumulative)."""
    def fn(m):
        th = np.degrees(yaw(m))
        total = float(np.abs(np.diff(th)).sum()) if cumulative else float(th[-1] - th[0])
        ok = abs(total) >= degrees and (sign == 0 or np.sign(total) == sign)
        return ok, f"facing turns {total:.0f}°"
    return Check(f"turns ≥{degrees:.0f}°" + {1: " left", -1: " right", 0: ""}[sign], fn)


def travels(distance: float = 0.3, direction: str = "forward") -> Check:
    """The root travels ≥ ``distance`` h along its starting facing (backward: against it)."""
    def fn(m):
        th = yaw(m)[0]
        d = m.positions[-1, 0] - m.positions[0, 0]
        along = float((np.sin(th) * d[0] + np.cos(th) * d[2]) / m.height)
        horizontal = float(np.linalg.norm(d[[0, 2]]) / m.height)
        if direction == "forward":
            ok = along >= distance
        elif direction == "backward":
            ok = along <= -distance
        else:
            ok = horizontal >= distance
        return ok, f"travels {along:+.2f} h along its facing ({horizontal:.2f} h in all)"
    return Check(f"travels {direction} ≥{distance} h", fn)


def stays_in_place(limit: float = 0.15) -> Check:
    def fn(m):
        d = float(np.linalg.norm(m.positions[:, 0, [0, 2]] - m.positions[0, 0, [0, 2]], axis=-1).max() / m.height)
        return d < limit, f"root wanders {d:.2f} h"
    return Check(f"stays within {limit} h", fn)


def _lowest(m: GlbMotion) -> np.ndarray:
    """(T,) height of the lowest joint above its frame-0 level, in h."""
    return (m.positions[:, :, 1].min(1) - m.positions[0, :, 1].min()) / m.height


def airborne(times: int = 1, clearance: float = 0.05) -> Check:
    """Every joint clears its starting ground level by ≥ ``clearance`` h, ``times`` separate times."""
    def fn(m):
        n = runs(_lowest(m) > clearance)
        return n >= times, f"off the ground {n}× (highest {_lowest(m).max():.2f} h)"
    return Check(f"leaves the ground ≥{times}×", fn)


def grounded(clearance: float = 0.05) -> Check:
    def fn(m):
        hi = float(_lowest(m).max())
        return hi < clearance, f"lowest joint rises at most {hi:.2f} h"
    return Check("stays on the ground", fn)


def hands_meet(times: int = 2, ratio: float = 0.45) -> Check:
    """The hands come within ``ratio`` × their rest distance apart at least ``times`` times."""
    def fn(m):
        l, r = hand(m, "left"), hand(m, "right")
        if l is None or r is None:
            return False, "needs two hands"
        d = np.linalg.norm(m.positions[:, l] - m.positions[:, r], axis=-1)
        n = runs(d < ratio * d[0])
        return n >= times, f"hands meet {n}× (closest {d.min() / d[0]:.2f} of rest)"
    return Check(f"hands meet ≥{times}×", fn)


def head_turns(degrees: float = 15, swings: int = 1) -> Check:
    """The head turns ≥ ``degrees`` left and right of the body's facing, ``swings`` times each way."""
    def fn(m):
        j = head(m)
        rel = np.degrees(yaw(m, j) - yaw(m, 0))
        rel -= rel[0]
        left, right = runs(rel > degrees), runs(rel < -degrees)
        return min(left, right) >= swings, f"head turns {rel.max():.0f}° / {rel.min():.0f}° ({left}×, {right}×)"
    return Check(f"head turns ±{degrees:.0f}° ≥{swings}×", fn)


def _oscillation(signal: np.ndarray) -> tuple[float, int]:
    """(peak-to-peak, number of crossings of the mean)."""
    x = signal - signal.mean()
    return float(np.ptp(signal)), int(np.sum(np.signbit(x[1:]) != np.signbit(x[:-1])))


def wings_beat(amplitude: float = 0.1, beats: int = 2) -> Check:
    """Each wing tip goes up and down by ≥ ``amplitude`` h relative to the body, ≥ ``beats`` times."""
    def fn(m):
        tips = _tips(m, "wing") or _tips(m, "hand")
        if not tips:
            return False, "no wings"
        res = [_oscillation(in_body_frame(m, t)[:, 1] / m.height) for t in tips]
        ok = all(a >= amplitude and c >= 2 * beats - 1 for a, c in res)
        return ok, ", ".join(f"tip {a:.2f} h, {c} crossings" for a, c in res)
    return Check(f"wings beat ≥{amplitude} h", fn)


def tail_wags(degrees: float = 12, swings: int = 3) -> Check:
    """A tail joint swings side to side (or up and down) relative to the root by ≥ ``degrees``
    either way, crossing the middle ≥ ``swings`` times. Measured on rotations: a tail drawn as
    one joint shows its wag only there."""
    def fn(m):
        js = m.joints("tail")
        if not js:
            return False, "no tail"
        root = m.world[:, 0, :3, :3]
        best = (0.0, 0)
        for j in js:
            rel = np.swapaxes(root, -1, -2) @ m.world[:, j, :3, :3]
            fwd = rel[:, :, 2]                                   # the joint's +Z in the root frame
            for a, b in ((0, 2), (1, 2)):                         # side to side, up and down
                ang = np.degrees(np.unwrap(np.arctan2(fwd[:, a], fwd[:, b])))
                best = max(best, (float(np.ptp(ang)) / 2, _oscillation(ang)[1]))
        return best[0] >= degrees and best[1] >= swings, f"tail swings ±{best[0]:.0f}°, {best[1]} crossings"
    return Check(f"tail wags ±{degrees:.0f}°", fn)


def sways(amplitude: float = 0.04, swings: int = 2, joint: str = "top") -> Check:
    """The top of the body moves side to side or back and forth by ≥ ``amplitude`` h."""
    def fn(m):
        j = top(m) if joint == "top" else head(m)
        rel = in_body_frame(m, j)
        a, c = max((_oscillation(rel[:, k] / m.height) for k in (0, 2)), key=lambda r: r[0])
        return a >= amplitude and c >= swings, f"top moves {a:.2f} h, {c} crossings"
    return Check(f"sways ≥{amplitude} h", fn)


def trembles(min_crossings_per_s: float = 8) -> Check:
    """A fast oscillation: the top joint crosses its mean position ≥ that many times a second."""
    def fn(m):
        rel = in_body_frame(m, top(m))[:, 0]
        _, c = _oscillation(rel)
        rate = c / max(m.times[-1] - m.times[0], 1e-6)
        return rate >= min_crossings_per_s, f"{rate:.1f} crossings / s"
    return Check("trembles", fn)


def arm_circles(side: str) -> Check:
    """The named hand goes above the shoulder, in front of it and behind it (a full swing)."""
    def fn(m):
        h, sh = hand(m, side), shoulder(m, side)
        if h is None or sh is None:
            return False, f"no {side} arm"
        arm = np.linalg.norm(m.positions[0, h] - m.positions[0, sh])
        rel = in_body_frame(m, h) - in_body_frame(m, sh)
        up, front, back = rel[:, 1].max() / arm, rel[:, 2].max() / arm, rel[:, 2].min() / arm
        detail = f"hand up {up:.2f}, front {front:.2f}, back {back:.2f} arm lengths"
        return up > 0.5 and front > 0.5 and back < -0.3, detail
    return Check(f"{side} arm circles", fn)


def limb_moves(label: str, distance: float = 0.15) -> Check:
    """Some joint labelled ``label`` moves ≥ ``distance`` h relative to the root."""
    def fn(m):
        js = m.joints(label)
        if not js:
            return False, f"no {label}"
        d = max(float(np.linalg.norm(in_body_frame(m, j) - in_body_frame(m, j)[0], axis=-1).max() / m.height)
                for j in js)
        return d >= distance, f"{label} moves {d:.2f} h"
    return Check(f"{label} moves ≥{distance} h", fn)


def limb_turns(label: str, degrees: float = 15) -> Check:
    """Some joint labelled ``label`` turns ≥ ``degrees`` relative to the root (a leaf joint —
    a fin, a hand — shows its motion in its rotation, not its position)."""
    def fn(m):
        js = m.joints(label)
        if not js:
            return False, f"no {label}"
        root = m.world[:, 0, :3, :3]
        best = 0.0
        for j in js:
            rel = np.swapaxes(root, -1, -2) @ m.world[:, j, :3, :3]               # (T, 3, 3)
            change = rel @ np.swapaxes(rel[:1], -1, -2)
            angle = np.degrees(np.arccos(np.clip((np.trace(change, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
            best = max(best, float(angle.max()))
        return best >= degrees, f"{label} turns {best:.0f}°"
    return Check(f"{label} turns ≥{degrees:.0f}°", fn)


def paw_up(side: str, rise: float = 0.12) -> Check:
    """A front paw (quadruped) rises ≥ ``rise`` h; the same-side hind foot stays down."""
    return foot_rises(side, rise, which="front")


def hand_near_head(side: str, within: float = 0.3) -> Check:
    """The named hand comes within ``within`` h of the head for a quarter of the clip."""
    def fn(m):
        h = hand(m, side)
        if h is None:
            return False, f"no {side} arm"
        d = np.linalg.norm(m.positions[:, h] - m.positions[:, head(m)], axis=-1) / m.height
        share = float(np.mean(d < within))
        return share >= 0.25, f"{side} hand by the head {share:.0%} (closest {d.min():.2f} h)"
    return Check(f"{side} hand at the head", fn)


def negate(check: Check) -> Check:
    def fn(m):
        ok, detail = check.fn(m)
        return not ok, detail
    return Check(f"not ({check.name})", fn, check.window)


# ----------------------------------------------------------------------------- paths

def _facing_axes(m: GlbMotion) -> tuple[np.ndarray, np.ndarray]:
    """((2,) forward, (2,) left) in the ground plane (x, z) of the starting facing."""
    th = yaw(m)[0]
    return np.array([np.sin(th), np.cos(th)]), np.array([np.cos(th), -np.sin(th)])


def travels_sideways(distance: float = 0.1, side: str = "any", max_turn: float = 25) -> Check:
    """The root moves ≥ ``distance`` h across its starting facing (to its ``side``), more than
    twice as far as along it, while the facing stays within ``max_turn`` degrees."""
    def fn(m):
        fwd, left = _facing_axes(m)
        d = m.positions[-1, 0, [0, 2]] - m.positions[0, 0, [0, 2]]
        lateral, along = float(d @ left / m.height), float(d @ fwd / m.height)
        turn = float(np.degrees(np.abs(yaw(m) - yaw(m)[0]).max()))
        wanted = {"left": lateral, "right": -lateral, "any": abs(lateral)}[side]
        ok = wanted >= distance and abs(along) < 0.5 * abs(lateral) and turn < max_turn
        return ok, f"{lateral:+.2f} h to its left, {along:+.2f} h forward, facing turns ≤{turn:.0f}°"
    return Check(f"moves sideways ({side}) ≥{distance} h", fn)


def zigzags(degrees: float = 15, switches: int = 2, distance: float = 0.1) -> Check:
    """The facing swings ≥ ``degrees`` to one side of the start and then the other, changing
    sides ≥ ``switches`` times, while the root gets ≥ ``distance`` h ahead along the start."""
    def fn(m):
        rel = np.degrees(yaw(m) - yaw(m)[0])
        side = np.where(rel > degrees, 1, np.where(rel < -degrees, -1, 0))
        seq = [s for s in side if s]
        changes = sum(1 for a, b in zip(seq, seq[1:]) if a != b)
        fwd, _ = _facing_axes(m)
        ahead = float((m.positions[-1, 0, [0, 2]] - m.positions[0, 0, [0, 2]]) @ fwd / m.height)
        ok = changes >= switches and ahead >= distance
        return ok, f"facing {rel.max():.0f}° / {rel.min():.0f}°, {changes} side changes, {ahead:+.2f} h ahead"
    return Check(f"zigzags ±{degrees:.0f}° ×{switches}", fn)


def circles(degrees: float = 300, away: float = 0.15) -> Check:
    """The facing turns ≥ ``degrees`` one way in all, the root goes ≥ ``away`` h from its start
    and ends nearer the start than its furthest point (a loop, not a line)."""
    def fn(m):
        total = float(np.degrees(yaw(m)[-1] - yaw(m)[0]))
        dist = np.linalg.norm(m.positions[:, 0, [0, 2]] - m.positions[0, 0, [0, 2]], axis=-1) / m.height
        ok = abs(total) >= degrees and dist.max() >= away and dist[-1] < 0.7 * dist.max()
        return ok, f"facing turns {total:.0f}°, furthest {dist.max():.2f} h, ends {dist[-1]:.2f} h from the start"
    return Check(f"goes round ≥{degrees:.0f}°", fn)


# ----------------------------------------------------------------------------- whole-body moves

def roll_angle(m: GlbMotion) -> np.ndarray:
    """(T,) unwrapped degrees the root has turned about the starting forward axis (its left
    axis measured against the starting left and up)."""
    fwd, left = _facing_axes(m)
    left3 = np.array([left[0], 0.0, left[1]])
    x_axis = m.world[:, 0, :3, 0]
    ang = np.unwrap(np.arctan2(x_axis[:, 1], x_axis @ left3))
    return np.degrees(ang - ang[0])


def rolls_over(degrees: float = 180, rise: float = 0.15, touch: float = 0.12) -> Check:
    """The root turns ≥ ``degrees`` about the forward axis on the floor: no joint sinks ≥ 0.05 h
    under it, and in every frame the root is under ``rise`` h above its rest height or some
    joint within ``touch`` h of the floor (a tall object rolling lifts its base, a fat one
    keeps its joints high inside it; neither leaves the floor)."""
    def fn(m):
        r = roll_angle(m)
        low = (m.positions[..., 1].min(1) - m.min_y) / m.height            # (T,) lowest joint
        up = (m.positions[:, 0, 1] - m.positions[0, 0, 1]) / m.height      # (T,) root rise
        on_floor = (up < rise) | (low < touch)
        ok = np.abs(r).max() >= degrees and low.min() > -0.05 and on_floor.all()
        return ok, (f"rolls {np.abs(r).max():.0f}°, lowest joint ≥{low.min():+.2f} h, "
                    f"on the floor {on_floor.mean():.0%} of frames")
    return Check(f"rolls over ≥{degrees:.0f}°", fn)


def lies_flat(tilt: float = 20, hips: float = 0.2) -> Check:
    """At the end the torso (root to head) is within ``tilt`` degrees of the ground plane and the
    hips (root) are under ``hips`` h above the floor."""
    def fn(m):
        v = m.positions[-1, head(m)] - m.positions[-1, 0]
        angle = float(np.degrees(np.arcsin(abs(v[1]) / max(np.linalg.norm(v), 1e-9))))
        height = float((m.positions[-1, 0, 1] - m.min_y) / m.height)
        return angle <= tilt and height <= hips, f"torso {angle:.0f}° off the ground, hips {height:.2f} h up"
    return Check(f"lies flat (≤{tilt:.0f}°)", fn)


def hips_drop(by: float = 0.2) -> Check:
    """The root comes down ≥ ``by`` h below its rest height at some point."""
    def fn(m):
        d = float((m.positions[0, 0, 1] - m.positions[:, 0, 1]).max() / m.height)
        return d >= by, f"hips drop {d:.2f} h"
    return Check(f"hips drop ≥{by} h", fn)


def bounces(amplitude: float = 0.02, times: int = 2) -> Check:
    """The root bobs up and down by ≥ ``amplitude`` h, ≥ ``times`` times."""
    def fn(m):
        a, c = _oscillation(m.positions[:, 0, 1] / m.height)
        return a >= amplitude and c >= 2 * times - 1, f"root bobs {a:.3f} h, {c} crossings"
    return Check(f"bounces ≥{amplitude} h", fn)


def hips_swivel(degrees: float = 15, swings: int = 2) -> Check:
    """The hips (root) swivel ≥ ``degrees`` either way about the vertical, ≥ ``swings`` times
    each way, and the shoulders (the highest spine joint) turn the other way relative to them."""
    def fn(m):
        th = np.degrees(yaw(m) - yaw(m)[0])
        th -= th.mean()
        spine = m.joints("spine")
        chest = max(spine, key=lambda j: m.positions[0, j, 1]) if spine else head(m)
        rel = np.degrees(yaw(m, chest) - yaw(m))
        rel -= rel.mean()
        counter = float(np.corrcoef(th, rel)[0, 1]) if np.ptp(rel) > 1e-6 and np.ptp(th) > 1e-6 else 0.0
        left, right = runs(th > degrees), runs(th < -degrees)
        ok = min(left, right) >= swings and counter < -0.5
        return ok, (f"hips swivel {th.max():.0f}° / {th.min():.0f}° ({left}×, {right}×), "
                    f"shoulders against {counter:+.2f}")
    return Check(f"hips swivel ±{degrees:.0f}°", fn)


def hand_pumps(side: str, times: int = 2) -> Check:
    """The named hand goes up above its shoulder ≥ ``times`` separate times; the other stays down."""
    def fn(m):
        r = raised(m, side)
        if r is None:
            return False, f"no {side} arm"
        other = raised(m, _other(side))
        o = float(np.mean(other)) if other is not None else 0.0
        n = runs(r)
        return n >= times and o < 0.1, f"{side} hand up {n}× ({np.mean(r):.0%}), other up {o:.0%}"
    return Check(f"{side} hand pumps ≥{times}×", fn)


# ----------------------------------------------------------------------------- ears and tails

def _ear_tips_in_head(m: GlbMotion) -> list[tuple[np.ndarray, float]]:
    """Per ear: ((T, 3) tip position in the head joint's own frame, the ear's rest length from
    its first joint to the tip)."""
    hd = head(m)
    inv = np.linalg.inv(m.world[:, hd])
    out = []
    for tip in _tips(m, "ear"):
        base = tip
        while m.parents[base] >= 0 and m.labels[m.parents[base]] == "ear":
            base = m.parents[base]
        length = float(np.linalg.norm(m.positions[0, tip] - m.positions[0, base]))
        if length < 1e-9:           # a one-joint ear: measure from the head joint
            length = float(np.linalg.norm(m.positions[0, tip] - m.positions[0, hd]))
        p = np.concatenate([m.positions[:, tip], np.ones((len(m.times), 1))], 1)
        out.append((np.einsum("tij,tj->ti", inv, p)[:, :3], max(length, 1e-9)))
    return out


def ears_flop(times: int = 2, drop: float = 0.3) -> Check:
    """Each ear tip comes down, relative to the head, by ≥ ``drop`` × the ear's length, ≥
    ``times`` separate times."""
    def fn(m):
        tips = _ear_tips_in_head(m)
        if not tips:
            return False, "no ears"
        res = []
        for p, length in tips:
            fall = (p[0, 1] - p[:, 1]) / length
            res.append((runs(fall > drop), float(fall.max())))
        ok = all(n >= times for n, _ in res)
        return ok, ", ".join(f"ear drops {f:.0%} {n}×" for n, f in res)
    return Check(f"ears flop ≥{times}×", fn)


def ears_twitch(rate: float = 4, amplitude: float = 0.1) -> Check:
    """Some ear tip flicks, relative to the head, by ≥ ``amplitude`` × the ear's length, crossing
    its mean ≥ ``rate`` times a second."""
    def fn(m):
        tips = _ear_tips_in_head(m)
        if not tips:
            return False, "no ears"
        dur = max(m.times[-1] - m.times[0], 1e-6)
        best = (0.0, 0.0)
        for p, length in tips:
            for k in range(3):
                a, c = _oscillation(p[:, k] / length)
                best = max(best, (a, c / dur)) if a >= amplitude else best
        detail = f"ear tip flicks {best[0]:.2f} of its length, {best[1]:.1f} / s"
        return best[0] >= amplitude and best[1] >= rate, detail
    return Check(f"ears twitch ≥{rate}/s", fn)


def tail_rate(low: float = 0.0, high: float = np.inf) -> Check:
    """The tail's fastest-swinging joint crosses its mean between ``low`` and ``high`` times a
    second (a swish is slow, a twitch quick)."""
    def fn(m):
        js = m.joints("tail")
        if not js:
            return False, "no tail"
        root = m.world[:, 0, :3, :3]
        dur = max(m.times[-1] - m.times[0], 1e-6)
        best = (0.0, 0.0)
        for j in js:
            fwd = (np.swapaxes(root, -1, -2) @ m.world[:, j, :3, :3])[:, :, 2]
            ang = np.degrees(np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2])))
            a, c = _oscillation(ang)
            best = max(best, (a, c / dur))
        return low <= best[1] <= high, f"tail swings {best[0] / 2:.0f}° at {best[1]:.1f} crossings / s"
    return Check(f"tail rate {low:g}–{high:g}/s", fn)
