"""Procedural generator of humanlike example clips (the embedded default data), written as BVH.

A human skeleton with CMU joint names (Y up, facing +Z, left +X, metres) performs
families of actions — point, reach, press, pour — toward targets spread over the
workspace in front of the body: rest -> stroke -> rest, a minimum-jerk time law along a
smooth path through a via point (straight, over, around, below or tucked), a natural elbow
(down and slightly out), a torso lean toward far targets, and the other arm's
counter-motion (it swings back, more for pouring, as in the paper's Fig. 9).
Deterministic under its seed. The same BVH reader and retargeting serve these files
and real motion capture.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget.bvh import BvhJoint, BvhMotion, matrices_to_euler, write_bvh

__all__ = ["ACTION_FAMILIES", "ExampleSpec", "action_specs", "generate_clip", "write_action_clips", "skeleton"]

FPS = 30.0
# Human proportions (m): upper arm, forearm, hand; shoulder height is set by the skeleton below.
UPPER_ARM_M, FOREARM_M, HAND_M = 0.28, 0.26, 0.08
ARM_REACH_M = UPPER_ARM_M + FOREARM_M
HIP_HEIGHT_M = 0.95
SPINE_BASE_M = 0.10  # Spine joint above the hips
CHEST_M = 0.20  # Spine1 above the Spine joint
SHOULDER_UP_M, SHOULDER_IN_M, SHOULDER_OUT_M = 0.18, 0.03, 0.15
# Body frame (x forward, y left, z up) -> BVH frame (X left, Y up, Z forward).
BODY_TO_BVH = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
MAX_REACH_SHARE = 0.985  # the elbow never locks completely
VIA_MIN_REACH_SHARE = 0.5
# a press ends with a push: the last PRESS_PUSH_M in PRESS_PUSH_S, straight ahead of the body and level, as a hand
# presses a switch or a button on a wall it faces (the surface's normal is where the body faces)
PRESS_PUSH_M, PRESS_PUSH_S = 0.06, 0.3
PRESS_PUSH_DIRECTION = np.array([1.0, 0.0, 0.0])
# where the hand passes on its way (from the midpoint of rest and target); "tucked" draws it in toward the chest,
# elbow bent, before it extends, as a person brings the hand past something right in front of it
VIA_OFFSETS_M = {"straight": np.zeros(3), "over": np.array([0.0, 0.0, 0.16]), "around": np.array([0.0, -0.16, 0.0]),
                 "below": np.array([0.05, 0.0, -0.14]), "tucked": np.array([-0.12, 0.10, 0.06])}


@dataclass(frozen=True)
class ExampleSpec:
    """One example: target direction from the right shoulder (deg; positive azimuth toward the right), reach share, via."""

    action: str
    index: int
    azimuth_deg: float
    elevation_deg: float
    reach_share: float
    via: str
    move_s: float
    hold_s: float
    counter_deg: float

    @property
    def name(self) -> str:
        return f"{self.action}_{self.index:02d}_{self.via}"


def _spec_grid(action: str, azimuths: list[float], elevations: list[float], reaches: list[float], vias: list[str],
               hold_s: float, counter_deg: float, rng: np.random.Generator) -> list[ExampleSpec]:
    """One example per grid point, its via taken in turn from ``vias``."""
    out = []
    k = 0
    for r_i, reach in enumerate(reaches):
        for e_i, el in enumerate(elevations):
            for a_i, az in enumerate(azimuths):
                via = vias[(a_i + e_i + r_i) % len(vias)]
                out.append(ExampleSpec(action, k, az + rng.uniform(-3, 3), el + rng.uniform(-3, 3),
                                       reach, via, 0.9 + 0.25 * reach + rng.uniform(-0.08, 0.08), hold_s, counter_deg))
                k += 1
    return out


def _strategy_grid(action: str, azimuths: list[float], elevations: list[float],
                   strategies: list[tuple[float, Callable[[float, float], list[str]]]], hold_s: float,
                   counter_deg: float, rng: np.random.Generator) -> list[ExampleSpec]:
    """For each reach share, every via that ``vias(azimuth, elevation)`` names to each grid point: the same target
    (one jitter per point) reached by several strategies, so that a blend can pass an obstacle that lies on one
    strategy's way by leaning toward another's."""
    out: list[ExampleSpec] = []
    for reach, vias in strategies:
        for el in elevations:
            for az in azimuths:
                d_az, d_el = rng.uniform(-3, 3), rng.uniform(-3, 3)
                for via in vias(az, el):
                    out.append(ExampleSpec(action, len(out), az + d_az, el + d_el, reach, via,
                                           0.9 + 0.25 * reach + rng.uniform(-0.08, 0.08), hold_s, counter_deg))
    return out


TUCK_MAX_AZIMUTH_DEG, TUCK_MAX_ELEVATION_DEG = 70.0, 45.0


def _pointing_vias(azimuth_deg: float, elevation_deg: float) -> list[str]:
    """Straight, over and tucked; far to the side or above the shoulder, where a tucked hand would cross the face or
    wind the upper arm past its twist, around instead."""
    if azimuth_deg > TUCK_MAX_AZIMUTH_DEG or elevation_deg > TUCK_MAX_ELEVATION_DEG:
        return ["straight", "over", "around"]
    return ["straight", "over", "tucked"]


def action_specs(action: str, seed: int = 2011) -> list[ExampleSpec]:
    """The example family of one action. Pointing: 20 directions from the right shoulder, -20 to +92 deg of azimuth
    (toward the right; the left arm's mirrored examples cover -92 to +20) and -40 to +60 deg of elevation, each
    reached three ways with the arm outstretched (see _pointing_vias), and straight with the elbow bent (a pointing
    hand drawn back along its ray, past something in the way): 80 examples, where the paper's database has 36.
    Press and reach: -45 to +45 deg of elevation at two reaches, the farther at 97 % of the arm's length (so that
    blends reach 97 % of a robot arm's geometric reach), from a table's height to above the head of the shipped
    robots (0.25-0.55 m on bw_humanoid, whose head is at 0.46 m). Pour: -50 to +10 deg, at 75 and 97 %."""
    rng = np.random.default_rng([seed, ACTION_FAMILIES.index(action)])
    if action == "point":
        return _strategy_grid(action, [-20, 8, 36, 64, 92], [-40, -7, 27, 60],
                              [(0.97, _pointing_vias), (0.75, lambda az, el: ["straight"])], 0.35, 12.0, rng)
    if action == "reach":
        return _spec_grid(action, [-15, 10, 35, 60], [-45, -15, 15, 45], [0.7, 0.97], ["straight", "around", "below"],
                          0.3, 10.0, rng)
    if action == "press":
        return _spec_grid(action, [-15, 10, 35, 60], [-45, -15, 15, 45], [0.72, 0.97], ["straight", "over"], 0.25, 8.0,
                          rng)
    if action == "pour":
        return _spec_grid(action, [-10, 20, 50], [-50, -30, -10, 10], [0.75, 0.97], ["straight", "over", "around"],
                          1.0, 30.0, rng)
    raise ValueError(f"unknown action {action!r}; choose one of {', '.join(ACTION_FAMILIES)}")


ACTION_FAMILIES = ("point", "reach", "press", "pour")


def skeleton() -> tuple[BvhJoint, ...]:
    """A CMU-named skeleton (subset) in metres, rest pose: arms horizontal, legs straight."""
    rot = ("Zrotation", "Yrotation", "Xrotation")
    root = ("Xposition", "Yposition", "Zposition", *rot)
    j: list[BvhJoint] = []

    def add(name: str, parent: str | None, offset: tuple[float, float, float], channels: tuple[str, ...] = rot,
            end: tuple[float, float, float] | None = None) -> None:
        pidx = -1 if parent is None else [x.name for x in j].index(parent)
        j.append(BvhJoint(name, pidx, np.array(offset, dtype=float), channels,
                          None if end is None else np.array(end, dtype=float)))

    add("Hips", None, (0.0, 0.0, 0.0), root)
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        add(f"{side}UpLeg", "Hips", (s * 0.09, -0.05, 0.0))
        add(f"{side}Leg", f"{side}UpLeg", (0.0, -0.42, 0.0))
        add(f"{side}Foot", f"{side}Leg", (0.0, -0.42, 0.0))
        add(f"{side}ToeBase", f"{side}Foot", (0.0, -0.06, 0.12), end=(0.0, 0.0, 0.05))
    add("Spine", "Hips", (0.0, SPINE_BASE_M, 0.0))
    add("Spine1", "Spine", (0.0, CHEST_M, 0.0))
    add("Neck", "Spine1", (0.0, 0.22, 0.0))
    add("Head", "Neck", (0.0, 0.08, 0.0), end=(0.0, 0.15, 0.0))
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        add(f"{side}Shoulder", "Spine1", (s * SHOULDER_IN_M, SHOULDER_UP_M, 0.0))
        add(f"{side}Arm", f"{side}Shoulder", (s * SHOULDER_OUT_M, 0.0, 0.0))
        add(f"{side}ForeArm", f"{side}Arm", (s * UPPER_ARM_M, 0.0, 0.0))
        add(f"{side}Hand", f"{side}ForeArm", (s * FOREARM_M, 0.0, 0.0), end=(s * HAND_M, 0.0, 0.0))
    return tuple(j)


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10 - 15 * t + 6 * t**2)


def _rot_y_body(angle: np.ndarray) -> np.ndarray:
    """Rotation about the body's left axis (positive pitches the torso forward, x toward -z... see below)."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    # forward lean: the up axis z tilts toward +x
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


# The elbow's swivel: down, a little out, and back by ELBOW_BACK for targets ahead. Toward the side the elbow hangs
# straight down (back fades to 0 from ELBOW_BACK_FADE_DEG to 90 deg of azimuth): an elbow drawn back behind an arm
# that points sideways needs the upper arm twisted past 90 deg, beyond the shipped robots' shoulder yaw (1.6 rad),
# and the retargeted arm would swap between its inverse-kinematics branches to follow it.
ELBOW_DOWN, ELBOW_OUT, ELBOW_BACK = 1.0, 0.45, 0.25
ELBOW_BACK_FADE_DEG = 65.0


def elbow_preference(azimuth_deg: float, side: float) -> np.ndarray:
    """The direction (body frame) the elbow swings toward, for a target at ``azimuth_deg`` toward the arm's side."""
    back = ELBOW_BACK * float(np.clip((90.0 - azimuth_deg) / (90.0 - ELBOW_BACK_FADE_DEG), 0.0, 1.0))
    return np.array([-back, side * ELBOW_OUT, -ELBOW_DOWN])


def _elbow(shoulder: np.ndarray, wrist: np.ndarray, pref_dir: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-link arm with a natural swivel: the elbow toward ``pref_dir`` (see elbow_preference)."""
    d = wrist - shoulder
    D = np.linalg.norm(d, axis=-1, keepdims=True)
    D_c = np.minimum(D, MAX_REACH_SHARE * ARM_REACH_M)
    wrist = shoulder + d / D * D_c
    a = d / D
    cos_al = (UPPER_ARM_M**2 + D_c**2 - FOREARM_M**2) / (2 * UPPER_ARM_M * D_c)
    sin_al = np.sqrt(np.clip(1 - cos_al**2, 0.0, 1.0))
    pref = np.broadcast_to(pref_dir, a.shape)
    perp = pref - np.sum(pref * a, axis=-1, keepdims=True) * a
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    elbow = shoulder + a * UPPER_ARM_M * cos_al + perp * UPPER_ARM_M * sin_al
    return elbow, wrist


def _bone_rotation(d: np.ndarray, n: np.ndarray, d0: np.ndarray, n0: np.ndarray) -> np.ndarray:
    """Rotation taking the rest frame (d0, n0) onto (d, n); all (N, 3) in one frame."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    n = n - np.sum(n * d, axis=-1, keepdims=True) * d
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    F = np.stack([d, n, np.cross(d, n)], axis=-1)
    F0 = np.stack([d0, n0, np.cross(d0, n0)], axis=-1)
    return F @ F0.T


def generate_clip(spec: ExampleSpec) -> tuple[BvhMotion, int]:
    """The BVH clip of one example and the frame of its stroke (the hand's arrival at the target)."""
    rest_s, back_s, tail_s = 0.3, 0.85 * spec.move_s, 0.25
    durations = [rest_s, spec.move_s, spec.hold_s, back_s, tail_s]
    n = int(round(sum(durations) * FPS)) + 1
    t = np.arange(n) / FPS
    t1, t2, t3 = rest_s, rest_s + spec.move_s, rest_s + spec.move_s + spec.hold_s
    go = _min_jerk((t - t1) / spec.move_s)
    ret = _min_jerk((t - t3) / back_s)
    progress = go * (1 - ret)  # 0 at rest, 1 at the stroke
    # a press reaches the start of its push first, then pushes: the curve's own time law ends before the push
    push_s = PRESS_PUSH_S if spec.action == "press" else 0.0
    go_curve = _min_jerk((t - t1) / (spec.move_s - push_s))
    stroke_frame = int(round(t2 * FPS))

    spine_pivot = np.array([0.0, 0.0, HIP_HEIGHT_M + SPINE_BASE_M])
    shoulder_rest = {s: np.array([0.0, s * (SHOULDER_IN_M + SHOULDER_OUT_M), HIP_HEIGHT_M + SPINE_BASE_M + CHEST_M
                                  + SHOULDER_UP_M]) for s in (1.0, -1.0)}
    az, el = np.radians(spec.azimuth_deg), np.radians(spec.elevation_deg)
    direction = np.array([np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])  # azimuth toward the right
    lean_max = np.radians(3.0 + 10.0 * max(direction[0], 0.0) * max(spec.reach_share - 0.6, 0.0) / 0.4)
    lean = lean_max * progress
    R_lean = _rot_y_body(lean)  # (n, 3, 3)
    shoulders = {s: spine_pivot + np.einsum("nij,j->ni", R_lean, shoulder_rest[s] - spine_pivot) for s in (1.0, -1.0)}
    # the target is set from the shoulder as it is at the stroke (the lean helps to reach it)
    shoulder = shoulders[-1.0][stroke_frame]
    target = shoulder + spec.reach_share * ARM_REACH_M * direction

    # right hand: rest -> (via) -> target along a quadratic Bezier, min-jerk in time; then back the same way
    hang = np.array([0.06, 0.0, -MAX_REACH_SHARE * ARM_REACH_M])
    rest_wrist = shoulder_rest[-1.0] + hang
    # a press's curve ends where its push starts: PRESS_PUSH_M short of the target, straight behind it
    end = target - PRESS_PUSH_M * PRESS_PUSH_DIRECTION if spec.action == "press" else target
    via = 0.5 * (rest_wrist + end) + VIA_OFFSETS_M[spec.via] * (1.0 if spec.action != "press" else 0.6)
    # the arm rises in an arc: on its way the hand keeps VIA_MIN_REACH_SHARE of the arm's length from the shoulder
    # (a straight line from the hanging hand to a target high in front would fold the elbow against the shoulder)
    out, out_m = via - shoulder, float(np.linalg.norm(via - shoulder))
    if out_m < VIA_MIN_REACH_SHARE * ARM_REACH_M:
        via = shoulder + out / out_m * VIA_MIN_REACH_SHARE * ARM_REACH_M
    control = 2 * via - 0.5 * (rest_wrist + end)
    # arc-length parametrisation, so that the hand's speed follows the bell of the time law
    fine = np.linspace(0.0, 1.0, 400)[:, None]
    curve = (1 - fine) ** 2 * rest_wrist + 2 * fine * (1 - fine) * control + fine**2 * end
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    s_go = np.interp(go_curve * arc[-1], arc, fine[:, 0])[:, None]
    bez = (1 - s_go) ** 2 * rest_wrist + 2 * s_go * (1 - s_go) * control + s_go**2 * end
    if spec.action == "press":  # then the push: straight ahead and level, into a surface the body faces
        bez = bez + PRESS_PUSH_M * PRESS_PUSH_DIRECTION * _min_jerk((t[:, None] - (t2 - push_s)) / push_s)
    # and back the way it came (a press first draws back out of its push), on the return's own time law
    s_back = np.interp((1.0 - ret) * arc[-1], arc, fine[:, 0])[:, None]
    back = (1 - s_back) ** 2 * rest_wrist + 2 * s_back * (1 - s_back) * control + s_back**2 * end + \
        (target - end) * (1.0 - ret[:, None])
    wrist_r = np.where((t < t3)[:, None], bez, back)
    # the left arm swings back, in step with the stroke
    beta = np.radians(spec.counter_deg) * progress
    wrist_l = shoulders[1.0] + np.stack([hang[0] - np.sin(beta) * 0.5, np.zeros(n), -np.cos(beta)], axis=1) * \
        MAX_REACH_SHARE * ARM_REACH_M

    joints = skeleton()
    names = [j.name for j in joints]
    values = np.zeros((n, sum(len(j.channels) for j in joints)))
    col = {nm: sum(len(j.channels) for j in joints[:i]) for i, nm in enumerate(names)}
    values[:, col["Hips"] + 1] = HIP_HEIGHT_M

    def set_rotation(joint: str, R_local_bvh: np.ndarray) -> None:
        values[:, col[joint] + (3 if joint == "Hips" else 0): col[joint] + (6 if joint == "Hips" else 3)] = \
            matrices_to_euler("ZYX", R_local_bvh)

    to_bvh: Callable[[np.ndarray], np.ndarray] = lambda R: BODY_TO_BVH @ R @ BODY_TO_BVH.T  # noqa: E731
    R_chest = to_bvh(R_lean)
    set_rotation("Spine", R_chest)
    for side, s, wrist in (("Left", 1.0, wrist_l), ("Right", -1.0, wrist_r)):
        # the acting (right) arm's swivel follows its target; the other arm hangs, swinging back
        elbow, wrist_c = _elbow(shoulders[s], wrist, elbow_preference(spec.azimuth_deg if s < 0 else 0.0, s))
        u = (elbow - shoulders[s]) @ BODY_TO_BVH.T
        f = (wrist_c - elbow) @ BODY_TO_BVH.T
        n_axis = np.cross(u, f)
        d0 = np.array([s, 0.0, 0.0])
        n0 = np.array([0.0, -s, 0.0])
        R_u = _bone_rotation(u, n_axis, d0, n0)
        R_f = _bone_rotation(f, n_axis, d0, n0)
        set_rotation(f"{side}Arm", np.swapaxes(R_chest, -1, -2) @ R_u)
        set_rotation(f"{side}ForeArm", np.swapaxes(R_u, -1, -2) @ R_f)
    return BvhMotion(joints, 1.0 / FPS, values), stroke_frame


def write_action_clips(out_dir: Path, action: str, seed: int = 2011,
                       progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """Write the example family of ``action`` to ``out_dir/<action>/*.bvh`` plus an index of stroke frames."""
    folder = out_dir / action
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.bvh"):
        old.unlink()
    specs = action_specs(action, seed)
    paths = []
    index_lines = ["# example, arrival_frame, azimuth_deg, elevation_deg, reach_share, via"]
    for i, spec in enumerate(specs):
        motion, stroke = generate_clip(spec)
        paths.append(write_bvh(folder / f"{spec.name}.bvh", motion, decimals=4))
        index_lines.append(f"{spec.name}, {stroke}, {spec.azimuth_deg:.2f}, {spec.elevation_deg:.2f}, "
                           f"{spec.reach_share:.2f}, {spec.via}")
        if progress is not None:
            progress(i + 1, len(specs))
    (folder / "index.csv").write_text("\n".join(index_lines) + "\n")
    return paths
