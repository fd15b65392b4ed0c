"""Kinesthetic teaching: release some joints, let a person move them, record the motion as an example clip.

Every servo is first held where it stands (goal = present, torque on), then the chosen
joints' servos are switched to torque off; every servo's present position is
read at a fixed rate on the bus's clock and turned into radians through the servo map
(joints without a servo keep their home value). When the recording ends, the released
servos hold where they were left (goal = present, torque on). The clip is saved next to
the action's BVH examples as ``NAME.robot.npz`` (robot name, joint names, times,
radians), which :func:`blendwalk.databases.load_action_database` takes in for that robot,
so the next database load rebuilds the database with it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import planner
from drivers import Clock, DynamixelBus, Item
from retarget.servo_map import ServoMap

from .errors import UserError

__all__ = ["RecordedClip", "record_clip", "save_recorded_clip", "load_recorded_clip", "ROBOT_CLIP_SUFFIX",
           "MIN_HAND_TRAVEL_M"]

ROBOT_CLIP_SUFFIX = ".robot.npz"
RECORDED_SCHEMA = 1
MIN_HAND_TRAVEL_M = 0.02  # a recording whose hand moved less than this is refused (nothing was taught)


@dataclass(frozen=True)
class RecordedClip:
    robot: str
    joint_names: tuple[str, ...]
    times_s: np.ndarray
    q_rad: np.ndarray  # (samples, joints)
    released: tuple[str, ...]

    @property
    def frame_time_s(self) -> float:
        return float(self.times_s[1] - self.times_s[0]) if len(self.times_s) > 1 else 0.0


def record_clip(bus: DynamixelBus, servo_map: ServoMap, robot: planner.Robot, joints: Sequence[str], duration_s: float,
                rate_hz: float, clock: Clock, on_sample: Callable[[int, float], None] | None = None) -> RecordedClip:
    """Hold every servo where it is, release ``joints``, record every servo for ``duration_s`` at ``rate_hz``, then
    hold the released ones where they were left."""
    mapped = {s.joint: s for s in servo_map.servos}
    unknown = [j for j in joints if j not in mapped]
    if unknown:
        raise UserError(f"no servo drives {', '.join(unknown)}; joints with servos: {', '.join(mapped)}")
    if not joints:
        raise UserError("name at least one joint to release (--joints), e.g. the acting arm's")
    if duration_s <= 0 or rate_hz <= 0:
        raise UserError(f"duration and rate must be positive (got {duration_s} s at {rate_hz} Hz)")
    released = [mapped[j].id for j in joints]
    ids = [s.id for s in servo_map.servos]
    n = int(round(duration_s * rate_hz)) + 1
    q = np.tile(robot.home(), (n, 1))
    cols = [robot.joint_names.index(s.joint) for s in servo_map.servos]
    # hold the whole body where it is (goal = present first: no jump to a stale goal), then release the chosen joints
    start = bus.read_items(ids, (Item.PRESENT_POSITION,))
    bus.sync_write_goals({i: start[i][Item.PRESENT_POSITION] for i in ids})
    bus.torque(ids, True)
    bus.torque(released, False)
    t0 = clock.now()
    try:
        for k in range(n):
            clock.sleep_until(t0 + k / rate_hz)
            if on_sample is not None:
                on_sample(k, k / rate_hz)
            present = bus.read_items(ids, (Item.PRESENT_POSITION,))
            for c, s in zip(cols, servo_map.servos, strict=True):
                q[k, c] = s.tick_to_rad(present[s.id][Item.PRESENT_POSITION])
    finally:  # hold where the person left the arm
        present = bus.read_items(released, (Item.PRESENT_POSITION,))
        bus.sync_write_goals({i: present[i][Item.PRESENT_POSITION] for i in released})
        bus.torque(released, True)
    return RecordedClip(robot.name, tuple(robot.joint_names), np.arange(n) / rate_hz, q, tuple(joints))


def save_recorded_clip(path: Path, clip: RecordedClip) -> Path:
    if not path.name.endswith(ROBOT_CLIP_SUFFIX):
        raise UserError(f"{path}: a recorded clip's file name ends in {ROBOT_CLIP_SUFFIX}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, schema=RECORDED_SCHEMA, robot=clip.robot, joint_names=np.array(clip.joint_names),
             times_s=clip.times_s, q_rad=clip.q_rad, released=np.array(clip.released))
    tmp.replace(path)
    return path


def load_recorded_clip(path: Path) -> RecordedClip:
    try:
        with np.load(path, allow_pickle=False) as z:
            if int(z["schema"]) != RECORDED_SCHEMA:
                raise UserError(f"{path}: recorded-clip schema {int(z['schema'])}; this version reads {RECORDED_SCHEMA}")
            clip = RecordedClip(str(z["robot"]), tuple(str(j) for j in z["joint_names"]), z["times_s"], z["q_rad"],
                                tuple(str(j) for j in z["released"]))
    except (OSError, ValueError, KeyError) as exc:
        raise UserError(f"{path}: not a recorded clip ({exc})") from None
    if clip.q_rad.shape != (len(clip.times_s), len(clip.joint_names)) or len(clip.times_s) < 2:
        raise UserError(f"{path}: inconsistent recorded clip (q is {clip.q_rad.shape})")
    return clip


def hand_travel_m(robot: planner.Robot, clip: RecordedClip, arm: str) -> float:
    """How far the arm's end effector got from where it started."""
    eef = robot.arm(arm).end_effector_link
    hand = robot.tree.fk_batch(clip.q_rad)[:, eef, :3, 3]
    return float(np.linalg.norm(hand - hand[0], axis=1).max())
