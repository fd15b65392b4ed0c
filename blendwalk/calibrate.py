"""``blendwalk calibrate``: zero offsets and directions of a robot's servos, measured on the robot.

1. **Offsets.** The person holds the robot in its reference posture: the robot's home posture (``[robot.home_posture]``
   over the URDF's zero: for the robots ``blendwalk robot init`` writes, legs straight and arms hanging down). With
   every torque off, each servo's present position is read; the zero offset is what makes that tick the reference
   angle: ``offset = tick - centre - direction * angle / rad_per_tick``.
2. **Directions**, joint by joint and only with the person's go-ahead. A joint whose reference lies at least
   ``delta`` inside both of its limits, and that collides with nothing turned ``delta`` either way, is turned
   ``delta`` towards higher ticks and back (only that servo's torque on); the person says whether it moved the
   URDF's positive way, shown in a picture with the joint's axis. A joint at a limit at the reference (a straight
   knee, a straight elbow) is never driven, since the wrong way would push it into its stop: the person turns it a
   little the positive way by hand, torque off, and the ticks say which way that was. A joint that would collide is
   refused and left for the person to check.
3. **Nothing is lost.** After every joint the servo map in the robot TOML is rewritten (those two lines only) and the
   progress saved next to it (``NAME.calibration.json``); ``calibrate`` run again resumes where it stopped.

The person is an interface (:class:`Person`), so the terminal and a test's simulated person answer the same
questions.
"""

from __future__ import annotations

import datetime
import json
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

import planner
from drivers import Clock, DynamixelBus, Item
from planner.model.geometry import segment_segment_distance

from .config import RobotConfig
from .errors import UserError

__all__ = ["DEFAULT_DELTA_RAD", "CalibrationReport", "JointResult", "Person", "calibrate", "self_collision",
           "state_path_for", "write_servo_fields"]

DEFAULT_DELTA_RAD = math.radians(5.0)
ARRIVE_TOLERANCE_SHARE = 0.5  # of the move: the servo got there (or moved at all, by hand)
SETTLE_TIMEOUT_S = 2.0
POLL_PERIOD_S = 0.02
CALIBRATION_SCHEMA = 1


class Person(Protocol):
    """Who holds the robot and answers."""

    def ready(self, posture: str) -> bool:
        """Is the robot held in ``posture`` (torque is off)?"""

    def go_ahead(self, joint: str, servo_id: int, delta_deg: float) -> bool:
        """May ``joint`` be turned by ``delta_deg`` and back?"""

    def moved_positive(self, joint: str, picture: Path | None) -> bool | None:
        """Did ``joint`` just move the URDF's positive way (the picture shows it)? None: could not tell."""

    def turn_by_hand(self, joint: str, picture: Path | None) -> bool:
        """Turn ``joint`` a few degrees the positive way by hand and hold it there; False: declined."""


@dataclass(frozen=True)
class JointResult:
    joint: str
    servo_id: int
    zero_offset_ticks: int
    direction: int
    outcome: str  # "driven", "by hand", "declined", "refused: ...", "unsure"

    @property
    def measured(self) -> bool:
        return self.outcome in ("driven", "by hand")


@dataclass(frozen=True)
class CalibrationReport:
    robot_toml: Path
    state: Path
    joints: tuple[JointResult, ...]

    @property
    def unmeasured(self) -> tuple[JointResult, ...]:
        return tuple(j for j in self.joints if not j.measured)


def state_path_for(robot_toml: Path) -> Path:
    return robot_toml.with_name(robot_toml.stem + ".calibration.json")


def write_servo_fields(robot_toml: Path, joint: str, values: dict[str, int], note: str) -> None:
    """Set ``values`` in the ``[servos.JOINT]`` table of ``robot_toml``, leaving every other line as it is."""
    lines = robot_toml.read_text(encoding="utf-8").splitlines(keepends=True)
    header = re.compile(rf"^\s*\[servos\.{re.escape(joint)}\]\s*(#.*)?$")
    start = next((k for k, line in enumerate(lines) if header.match(line)), None)
    if start is None:
        raise UserError(f"{robot_toml}: no [servos.{joint}] table to write the calibration into")
    end = next((k for k in range(start + 1, len(lines)) if lines[k].lstrip().startswith("[")), len(lines))
    for key, value in values.items():
        pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
        text = f"{key} = {value}  # {note}\n"
        hit = next((k for k in range(start + 1, end) if pattern.match(lines[k])), None)
        if hit is None:
            lines.insert(start + 1, text)
            end += 1
        else:
            lines[hit] = text
    tmp = robot_toml.with_suffix(robot_toml.suffix + ".tmp")
    tmp.write_text("".join(lines), encoding="utf-8")
    tmp.replace(robot_toml)  # never half a file


def self_collision(robot: planner.Robot, q: np.ndarray) -> tuple[str, str] | None:
    """The first pair of links whose capsules overlap at ``q`` (pairs that overlap at home do not count)."""
    caps = robot.capsules
    a, b = caps.world_segments(robot.tree.fk(q))
    for i, j in robot.self_collision_pairs:
        if segment_segment_distance(a[i], b[i], a[j], b[j]) < caps.radius_m[i] + caps.radius_m[j]:
            names = robot.tree.link_names
            return names[int(caps.link[i])], names[int(caps.link[j])]
    return None


def _load_state(path: Path, robot_toml: Path) -> dict:  # type: ignore[type-arg]
    if not path.is_file():
        return {"schema": CALIBRATION_SCHEMA, "robot": str(robot_toml), "offsets": False, "joints": {}}
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: not a calibration state ({exc}); delete it to start over") from None
    if not isinstance(state, dict) or state.get("schema") != CALIBRATION_SCHEMA or not isinstance(
            state.get("joints"), dict):
        raise UserError(f"{path}: not a calibration state of this blendwalk; delete it to start over")
    return state


def _save_state(path: Path, state: dict) -> None:  # type: ignore[type-arg]
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(state, indent=2), encoding="utf-8")
    tmp.replace(path)


def _wait_for(bus: DynamixelBus, servo_id: int, clock: Clock, tick: int, near: bool, ticks: float,
              timeout_s: float = SETTLE_TIMEOUT_S) -> int:
    """Poll the servo's present position until it is within ``ticks`` of ``tick`` (``near``) or at least ``ticks``
    away from it (not ``near``), or the timeout; the last position read."""
    t0 = clock.now()
    present = bus.read(servo_id, Item.PRESENT_POSITION)
    k = 0
    while (abs(present - tick) <= ticks) != near and clock.now() - t0 < timeout_s:
        k += 1
        clock.sleep_until(t0 + k * POLL_PERIOD_S)
        present = bus.read(servo_id, Item.PRESENT_POSITION)
    return present


def _drive_and_ask(bus: DynamixelBus, servo_id: int, joint: str, ref: int, delta_ticks: int, clock: Clock,
                   person: Person, picture: Path | None) -> tuple[bool | None, str]:
    """Turn the servo ``delta_ticks`` up from ``ref`` and back (its torque on only meanwhile); ask the person."""
    goal = ref + delta_ticks
    moved_enough = ARRIVE_TOLERANCE_SHARE * delta_ticks
    bus.write(servo_id, Item.GOAL_POSITION, ref)
    bus.torque([servo_id], True)
    try:
        bus.write(servo_id, Item.GOAL_POSITION, goal)
        reached = _wait_for(bus, servo_id, clock, goal, True, delta_ticks - moved_enough)
        answer = person.moved_positive(joint, picture) if abs(reached - ref) >= moved_enough else None
        bus.write(servo_id, Item.GOAL_POSITION, ref)
        _wait_for(bus, servo_id, clock, ref, True, delta_ticks - moved_enough)
    finally:
        bus.torque([servo_id], False)
    if abs(reached - ref) < moved_enough:
        return None, "refused: the servo did not move (blocked, or its torque limit is 0)"
    return answer, ("driven" if answer is not None else "unsure")


def _turned_by_hand(bus: DynamixelBus, servo_id: int, joint: str, ref: int, delta_ticks: int, clock: Clock,
                    person: Person, picture: Path | None) -> tuple[bool | None, str]:
    """The person turns the joint the positive way (torque off); the ticks say which way that was."""
    if not person.turn_by_hand(joint, picture):
        return None, "declined"
    moved_enough = ARRIVE_TOLERANCE_SHARE * delta_ticks
    present = _wait_for(bus, servo_id, clock, ref, False, moved_enough)
    if abs(present - ref) < moved_enough:
        return None, "unsure"
    return present > ref, "by hand"


def calibrate(bus: DynamixelBus, cfg: RobotConfig, person: Person, clock: Clock, *,
              delta_rad: float = DEFAULT_DELTA_RAD, pictures: Path | None = None, joints: Iterable[str] | None = None,
              restart: bool = False, say: Callable[[str], None] = lambda _: None) -> CalibrationReport:
    """Measure the offsets, then the directions of ``joints`` (default: all), writing the robot TOML as it goes."""
    robot, smap = cfg.robot, cfg.servo_map
    toml = smap.source
    if toml is None:
        raise UserError("the servo map has no file to write the calibration into")
    state_path = state_path_for(toml)
    if restart and state_path.exists():
        state_path.unlink()
    state = _load_state(state_path, toml)
    today = datetime.date.today().isoformat()
    q_ref = robot.home()
    ids = [s.id for s in smap.servos]
    missing = [f"{s.id} ({s.joint})" for s in smap.servos if not bus.scan([s.id])]
    if missing:
        raise UserError(f"servo {', '.join(missing)} does not answer: check its cable and power, "
                        "and that its ID and baud rate are the servo map's (blendwalk scan)")
    bus.torque(ids, False)
    offsets: dict[str, int] = dict(state.get("offset_ticks", {}))
    directions: dict[str, int] = {s.joint: s.direction for s in smap.servos}
    directions.update({j: int(v["direction"]) for j, v in state["joints"].items() if "direction" in v})
    posture = "its home posture (" + (", ".join(f"{j} {math.degrees(a):.0f} deg" for j, a in
                                               robot.home_posture.items()) or "the URDF's zero") + "; others at 0)"
    if not state["offsets"]:
        if not person.ready(posture):
            raise UserError("calibration stopped: the robot was not held in its reference posture (nothing written)")
        present = bus.read_items(ids, (Item.PRESENT_POSITION,))
        for s in smap.servos:
            angle = float(q_ref[robot.tree.joint_index(s.joint)])
            tick = present[s.id][Item.PRESENT_POSITION]
            offsets[s.joint] = int(round(tick - s.model.center_tick - directions[s.joint] * angle / s.model.rad_per_tick))
            write_servo_fields(toml, s.joint, {"zero_offset_ticks": offsets[s.joint]},
                               f"measured by blendwalk calibrate on {today}")
        state.update(offsets=True, offset_ticks=offsets, reference_ticks={
            s.joint: present[s.id][Item.PRESENT_POSITION] for s in smap.servos})
        _save_state(state_path, state)
        say(f"offsets: {len(ids)} servos read in the reference posture and written to {toml}")
    ref_ticks: dict[str, int] = state["reference_ticks"]
    wanted = list(joints) if joints is not None else [s.joint for s in smap.servos]
    unknown = [j for j in wanted if j not in {s.joint for s in smap.servos}]
    if unknown:
        raise UserError(f"--joints: no servo for {', '.join(unknown)}; joints: {', '.join(s.joint for s in smap.servos)}")
    results = []
    for s in smap.servos:
        k = robot.tree.joint_index(s.joint)
        done = state["joints"].get(s.joint)
        if s.joint not in wanted or (done and done["outcome"] in ("driven", "by hand")):
            outcome = done["outcome"] if done else "not asked"
            results.append(JointResult(s.joint, s.id, offsets[s.joint], directions[s.joint], outcome))
            continue
        lo, hi = robot.tree.lower[k], robot.tree.upper[k]
        q_lo, q_hi = q_ref.copy(), q_ref.copy()
        q_lo[k] -= delta_rad
        q_hi[k] += delta_rad
        picture = None
        if pictures is not None:
            from .render import render_joint_axis

            picture = render_joint_axis(pictures / f"{s.joint}.png", robot, q_ref, s.joint, delta_rad)
        hit = self_collision(robot, q_lo) or self_collision(robot, q_hi)
        delta_ticks = max(1, int(round(delta_rad / s.model.rad_per_tick)))
        ref = int(ref_ticks[s.joint])
        positive: bool | None
        if hit is not None:
            positive, outcome = None, f"refused: turned {math.degrees(delta_rad):.0f} deg, {hit[0]} would touch {hit[1]}"
        elif q_ref[k] - delta_rad < lo or q_ref[k] + delta_rad > hi:  # at a limit: never driven, turned by hand
            positive, outcome = _turned_by_hand(bus, s.id, s.joint, ref, delta_ticks, clock, person, picture)
        elif not person.go_ahead(s.joint, s.id, math.degrees(delta_rad)):
            positive, outcome = None, "declined"
        else:
            positive, outcome = _drive_and_ask(bus, s.id, s.joint, ref, delta_ticks, clock, person, picture)
        if positive is not None:
            directions[s.joint] = 1 if positive else -1
            angle = float(q_ref[k])
            offsets[s.joint] = int(round(ref - s.model.center_tick - directions[s.joint] * angle / s.model.rad_per_tick))
            write_servo_fields(toml, s.joint, {"zero_offset_ticks": offsets[s.joint],
                                               "direction": directions[s.joint]},
                               f"measured by blendwalk calibrate on {today}")
        state["joints"][s.joint] = {"outcome": outcome, "direction": directions[s.joint]}
        state["offset_ticks"] = offsets
        _save_state(state_path, state)
        say(f"{s.joint} (ID {s.id}): {outcome}" + (f", direction {directions[s.joint]:+d}" if positive is not None
                                                    else ""))
        results.append(JointResult(s.joint, s.id, offsets[s.joint], directions[s.joint], outcome))
    return CalibrationReport(toml, state_path, tuple(results))
