"""BVH motion files: reader, writer and forward kinematics of the skeleton (vectorised over frames).

Rotation channels are applied in the order they are listed (``Zrotation Yrotation
Xrotation`` means ``R = Rz @ Ry @ Rx``); a joint's global transform is
``parent @ translate(offset + position channels) @ R``. Angles are in degrees in
the file and in :attr:`BvhMotion.values`; lengths are in the file's own units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.errors import ConfigError
from planner.model.config_fields import read_utf8

from .errors import RetargetError

__all__ = ["BvhError", "BvhJoint", "BvhMotion", "read_bvh", "parse_bvh", "write_bvh", "CHANNEL_NAMES",
           "euler_to_matrices", "matrices_to_euler"]

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


class BvhError(RetargetError, ValueError):
    """A malformed BVH file; the message names the file and the line."""

    def __init__(self, path: Path | None, line: int, message: str) -> None:
        self.path = path
        self.line = line
        super().__init__(f"{path or '<bvh>'}:{line}: {message}")


@dataclass(frozen=True)
class BvhJoint:
    name: str
    parent: int  # -1 for the root
    offset: np.ndarray  # (3,)
    channels: tuple[str, ...]
    end_site: np.ndarray | None = None  # offset of the end site, when the joint has one


@dataclass(frozen=True)
class BvhMotion:
    """A skeleton and its motion: ``values`` is (frames, channels) in file order."""

    joints: tuple[BvhJoint, ...]
    frame_time_s: float
    values: np.ndarray
    source: Path | None = None

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint_index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(f"no joint {name!r} in {self.source or 'this skeleton'}; joints: {', '.join(self.joint_names)}")

    def channel_slices(self) -> list[slice]:
        out, k = [], 0
        for j in self.joints:
            out.append(slice(k, k + len(j.channels)))
            k += len(j.channels)
        return out

    def global_transforms(self) -> np.ndarray:
        """(frames, joints, 4, 4) global transforms of every joint."""
        n, J = self.n_frames, len(self.joints)
        out = np.zeros((n, J, 4, 4))
        for ji, (joint, sl) in enumerate(zip(self.joints, self.channel_slices(), strict=True)):
            vals = self.values[:, sl]
            local = np.zeros((n, 4, 4))
            local[:, 3, 3] = 1.0
            trans = np.broadcast_to(joint.offset, (n, 3)).copy()
            rot_names, rot_cols = [], []
            for c, ch in enumerate(joint.channels):
                if ch.endswith("position"):
                    trans[:, "XYZ".index(ch[0])] += vals[:, c]
                else:
                    rot_names.append(ch[0])
                    rot_cols.append(vals[:, c])
            local[:, :3, :3] = euler_to_matrices("".join(rot_names), np.stack(rot_cols, axis=1)) if rot_names \
                else np.eye(3)
            local[:, :3, 3] = trans
            out[:, ji] = local if joint.parent < 0 else out[:, joint.parent] @ local
        return out

    def positions(self) -> np.ndarray:
        """(frames, joints, 3) global joint positions."""
        return self.global_transforms()[:, :, :3, 3]

    def end_site_positions(self) -> dict[str, np.ndarray]:
        """Global end-site positions (frames, 3), keyed by the joint that carries them."""
        T = self.global_transforms()
        return {j.name: T[:, i, :3, :3] @ j.end_site + T[:, i, :3, 3] for i, j in enumerate(self.joints)
                if j.end_site is not None}


def _axis_rotations(axis: str, angles_deg: np.ndarray) -> np.ndarray:
    a = np.radians(angles_deg)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def euler_to_matrices(order: str, angles_deg: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) for angles (N, len(order)) applied in ``order`` (e.g. "ZYX": Rz Ry Rx)."""
    R = np.broadcast_to(np.eye(3), angles_deg.shape[:1] + (3, 3)).copy()
    for c, axis in enumerate(order):
        R = R @ _axis_rotations(axis, angles_deg[:, c])
    return R


def matrices_to_euler(order: str, R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_matrices` for three distinct axes (degrees, (N, 3))."""
    i, j, k = ("XYZ".index(a) for a in order)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # even permutation of XYZ
    # R = R_i(a) R_j(b) R_k(c); R[i, k] = sign * sin(b)
    b = np.arcsin(np.clip(sign * R[:, i, k], -1.0, 1.0))
    a = np.arctan2(-sign * R[:, j, k], R[:, k, k])
    c = np.arctan2(-sign * R[:, i, j], R[:, i, i])
    return np.degrees(np.stack([a, b, c], axis=1))


def read_bvh(path: str | Path) -> BvhMotion:
    p = Path(path)
    try:
        text = read_utf8(p, "a BVH file (UTF-8 text)")
    except ConfigError as exc:  # its field is "<line N>" for a byte that is not UTF-8, "<file>" otherwise
        line = int(exc.field[6:-1]) if exc.field.startswith("<line ") else 0
        raise BvhError(p, line, f"cannot read the file: {exc.got}") from None
    return parse_bvh(text, p)


def parse_bvh(text: str, path: Path | None = None) -> BvhMotion:
    lines = text.splitlines()
    joints: list[BvhJoint] = []
    stack: list[int] = []
    pending: dict[str, object] | None = None
    in_end_site = False
    end_offset: np.ndarray | None = None
    i = 0

    def err(line_no: int, msg: str) -> BvhError:
        return BvhError(path, line_no, msg)

    def floats(tokens: list[str], n: int, line_no: int, what: str) -> np.ndarray:
        if len(tokens) != n:
            raise err(line_no, f"{what}: expected {n} numbers, got {len(tokens)}")
        try:
            vals = np.array([float(t) for t in tokens])
        except ValueError:
            raise err(line_no, f"{what}: not a number in {' '.join(tokens)!r}") from None
        if not np.all(np.isfinite(vals)):
            raise err(line_no, f"{what}: non-finite value")
        return vals

    # -- HIERARCHY -------------------------------------------------------------------------
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines) or lines[i].strip() != "HIERARCHY":
        raise err(i + 1, "expected HIERARCHY")
    i += 1
    names: list[str] = []
    offsets: dict[int, np.ndarray] = {}
    channels: dict[int, tuple[str, ...]] = {}
    parents: list[int] = []
    end_sites: dict[int, np.ndarray] = {}
    while i < len(lines):
        raw = lines[i]
        tokens = raw.split()
        i += 1
        if not tokens:
            continue
        head = tokens[0]
        if head in ("ROOT", "JOINT"):
            if head == "ROOT" and names:
                raise err(i, "a second ROOT is not supported")
            if len(tokens) < 2:
                raise err(i, f"{head} needs a name")
            names.append(" ".join(tokens[1:]))
            parents.append(stack[-1] if stack else -1)
            pending = {"index": len(names) - 1}
        elif head == "End" and len(tokens) > 1 and tokens[1] == "Site":
            if not stack:
                raise err(i, "End Site outside a joint")
            in_end_site = True
            end_offset = None
        elif head == "{":
            if in_end_site:
                continue
            if pending is None:
                raise err(i, "unexpected '{'")
            stack.append(int(pending["index"]))  # type: ignore[call-overload]
            pending = None
        elif head == "}":
            if in_end_site:
                in_end_site = False
                if end_offset is not None:
                    end_sites[stack[-1]] = end_offset
                continue
            if not stack:
                raise err(i, "unbalanced '}'")
            stack.pop()
            if not stack:
                break
        elif head == "OFFSET":
            vals = floats(tokens[1:], 3, i, "OFFSET")
            if in_end_site:
                end_offset = vals
            elif stack:
                offsets[stack[-1]] = vals
            else:
                raise err(i, "OFFSET outside a joint")
        elif head == "CHANNELS":
            if not stack or in_end_site:
                raise err(i, "CHANNELS outside a joint")
            try:
                n = int(tokens[1])
            except (IndexError, ValueError):
                raise err(i, "CHANNELS needs a count") from None
            chans = tuple(tokens[2:])
            if len(chans) != n:
                raise err(i, f"CHANNELS says {n} but lists {len(chans)}")
            for ch in chans:
                if ch not in CHANNEL_NAMES:
                    raise err(i, f"unknown channel {ch!r}; known: {', '.join(CHANNEL_NAMES)}")
            channels[stack[-1]] = chans
        else:
            raise err(i, f"unexpected {head!r} in HIERARCHY")
    if stack:
        raise err(i, "HIERARCHY ends inside a joint (missing '}')")
    if not names:
        raise err(i, "no ROOT joint")
    for k, name in enumerate(names):
        joints.append(BvhJoint(name, parents[k], offsets.get(k, np.zeros(3)), channels.get(k, ()), end_sites.get(k)))

    # -- MOTION -------------------------------------------------------------------------------
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines) or lines[i].strip() != "MOTION":
        raise err(i + 1, "expected MOTION")
    i += 1
    frames_line = lines[i].split() if i < len(lines) else []
    if len(frames_line) != 2 or frames_line[0] != "Frames:" or not (frames_line[1].isascii()
                                                                     and frames_line[1].isdigit()):
        raise err(i + 1, "expected 'Frames: N' (N a whole number of frames, in ASCII digits)")
    n_frames = int(frames_line[1])
    if n_frames < 1:
        raise err(i + 1, "'Frames: 0': the clip has no motion; a clip needs at least one frame")
    i += 1
    ft = lines[i].split() if i < len(lines) else []
    if len(ft) != 3 or ft[:2] != ["Frame", "Time:"]:
        raise err(i + 1, "expected 'Frame Time: SECONDS'")
    try:
        frame_time = float(ft[2])
    except ValueError:
        raise err(i + 1, f"frame time {ft[2]!r} is not a number") from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise err(i + 1, "frame time must be > 0")
    i += 1
    n_channels = sum(len(j.channels) for j in joints)
    rows = [ln for ln in range(i, len(lines)) if lines[ln].strip()]
    if len(rows) < n_frames:
        raise err(len(lines) + 1, f"truncated MOTION: {len(rows)} of {n_frames} frames present")
    values = np.empty((n_frames, n_channels))
    for f in range(n_frames):
        ln = rows[f]
        tokens = lines[ln].split()
        if len(tokens) != n_channels:
            raise err(ln + 1, f"frame {f}: expected {n_channels} values (one per channel), got {len(tokens)}")
        try:
            values[f] = np.array(tokens, dtype=float)
        except ValueError:
            bad = next(t for t in tokens if not _is_float(t))
            raise err(ln + 1, f"frame {f}: not a number: {bad!r}") from None
    if len(rows) > n_frames:
        raise err(rows[n_frames] + 1, f"more frame lines than 'Frames: {n_frames}'")
    if not np.all(np.isfinite(values)):
        raise err(i + 1, "non-finite motion values")
    return BvhMotion(tuple(joints), frame_time, values, path)


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def write_bvh(path: str | Path, motion: BvhMotion, decimals: int = 6) -> Path:
    """Write a BVH file; ``decimals`` digits after the point (enough for 1e-9 FK round trips at 9+)."""
    p = Path(path)
    children: dict[int, list[int]] = {}
    for k, j in enumerate(motion.joints):
        children.setdefault(j.parent, []).append(k)
    out = ["HIERARCHY"]

    def num(x: float) -> str:
        text = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
        return "0" if text in ("", "-0") else text

    def fmt(v: np.ndarray) -> str:
        return " ".join(num(float(x)) for x in v)

    def emit(k: int, depth: int) -> None:
        j = motion.joints[k]
        pad = "\t" * depth
        out.append(f"{pad}{'ROOT' if j.parent < 0 else 'JOINT'} {j.name}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET {fmt(j.offset)}")
        out.append(f"{pad}\tCHANNELS {len(j.channels)} {' '.join(j.channels)}".rstrip())
        for c in children.get(k, []):
            emit(c, depth + 1)
        if j.end_site is not None:
            out.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {fmt(j.end_site)}", f"{pad}\t}}"])
        out.append(f"{pad}}}")

    for root in children.get(-1, []):
        emit(root, 0)
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {motion.frame_time_s:.7f}"]
    out += [fmt(row) for row in motion.values]
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join(out) + "\n", encoding="utf-8")
    return p
