"""The physics twin: a body that stands, falls when it should, servos that move as their model says, a press
that is felt, and the same result every time."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import planner
import sim
from blendwalk.action import plan_scene_action
from blendwalk.config import load_robot_config
from blendwalk.dryrun import dry_run_plan
from blendwalk.physics import PlannedMotion
from drivers import Item, ManualClock
from tests.conftest import SCENES, crouch, hold


@pytest.fixture(scope="module")
def humanoid_cfg():  # type: ignore[no-untyped-def]
    return load_robot_config("bw_humanoid")


def test_standing_holds_for_five_seconds(humanoid_cfg, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    motion = hold(humanoid_cfg.robot, crouch(humanoid_cfg.robot), 5.0)
    result, verdict = dry_run_plan(humanoid_cfg, motion, np.zeros((0, 5)), tmp_path / "stand.mcap", {})
    assert verdict is not None and result.report.completed
    assert not verdict.fell and not verdict.unplanned_contacts, verdict
    assert verdict.end_placement_error_m < 0.005 and verdict.end_heading_error_deg < 1.0
    assert verdict.max_tracking_error_rad < math.radians(3.0)  # holding against gravity: a small sag
    assert verdict.executed_s == pytest.approx(5.0, abs=2 * sim.RECORD_PERIOD_S)
    _assert_foxglove_channels(tmp_path / "stand.mcap", humanoid_cfg.robot)


def _assert_foxglove_channels(log: Path, robot: planner.Robot) -> None:
    """The body's link poses and the scene are in Foxglove's own schemas, the frames named as the URDF's links."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with log.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        schemas = {c.topic: reader.get_summary().schemas[c.schema_id].name
                   for c in reader.get_summary().channels.values()}
        assert schemas["/tf"] == "foxglove.FrameTransforms" and schemas["/scene"] == "foxglove.SceneUpdate"
        first = next(msg for _s, ch, _m, msg in reader.iter_decoded_messages(topics=["/tf"]))
    frames = {t.child_frame_id for t in first.transforms}
    assert set(robot.tree.link_names) <= frames and all(t.parent_frame_id == "world" for t in first.transforms)


def test_a_motion_that_moves_the_centre_of_mass_out_of_the_feet_falls(humanoid_cfg, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    robot = humanoid_cfg.robot
    q0 = crouch(robot)
    t = np.linspace(0.0, 3.0, 301)
    q = np.repeat(q0[None], len(t), axis=0)
    lean = np.clip(t / 1.0, 0.0, 1.0) * 0.9  # both ankles pitch 0.9 rad within a second: the body tips forward
    for side in ("l", "r"):
        q[:, robot.joint_names.index(f"{side}_ank_pitch")] = q0[robot.joint_names.index(f"{side}_ank_pitch")] - lean
    root = sim.on_the_floor(robot, q0, robot.base_pose())
    motion = PlannedMotion(robot, None, t, q, np.repeat(root[None], len(t), axis=0), 0.0)
    _, verdict = dry_run_plan(humanoid_cfg, motion, np.zeros((0, 5)), tmp_path / "topple.mcap", {})
    assert verdict is not None and verdict.fell and verdict.fell_at_s is not None
    assert 0.0 < verdict.fell_at_s < 6.0
    assert any(c["other"] == "floor" and c["link"] not in ("l_foot", "r_foot") for c in verdict.unplanned_contacts)


ROTOR_URDF = """<?xml version="1.0"?>
<robot name="rotor">
  <link name="base"><inertial><mass value="1.0"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>
    </inertial></link>
  <link name="arm"><inertial><origin xyz="0 0 0"/><mass value="0.1"/>
    <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="{izz}"/></inertial></link>
  <joint name="spin" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.5"/>
    <axis xyz="0 0 1"/><limit lower="-3.0" upper="3.0" velocity="5" effort="4"/></joint>
</robot>
"""


def test_a_servo_in_the_twin_tracks_a_step_with_its_documented_speed_and_rise_time(tmp_path: Path) -> None:
    """An XM430-W350 on a vertical axis (no gravity load) given a 90° step: while its duty is saturated the
    speed follows omega(t) = omega_ss (1 - exp(-t / tau)) with omega_ss = (tau_stall - friction) / b and
    tau = J / b (b the back-EMF and viscous damping, J the armature and the load): the no-load speed less the
    friction's share."""
    izz = 2e-3
    urdf = tmp_path / "rotor.urdf"
    urdf.write_text(ROTOR_URDF.format(izz=izz))
    robot = planner.Robot("rotor", planner.parse_urdf(urdf), {}, None, {}, 0.0, None)
    spec = sim.motor_spec("XM430-W350")
    body = sim.build_body(robot, {"spin": spec})
    twin = sim.PhysicsTwin(body, [sim.TwinServo(1, "spin", "XM430-W350")], np.zeros(1), np.eye(4))
    clock = ManualClock()
    bus = sim.SimBus([(1, "XM430-W350")], clock=clock, body=twin)
    servo = bus.servos[1]
    servo.write_item(Item.TORQUE_ENABLE, 1)
    servo.write_item(Item.GOAL_POSITION, 2048 + 1024)  # +90°
    for _ in range(100):
        clock.sleep_until(clock.now() + 0.01)
        bus.advance()
    tr = twin.trace.arrays()
    t, q = tr["t_s"], tr["q_rad"][:, 0]
    b = spec.back_emf_damping_nm_s_rad + spec.damping_nm_s_rad
    omega_ss = (spec.stall_torque_nm - spec.frictionloss_nm) / b
    tau = (spec.armature_kg_m2 + izz) / b

    def angle(time_s: float) -> float:
        return omega_ss * (time_s - tau * (1.0 - math.exp(-time_s / tau)))

    goal = math.pi / 2
    t10, t70 = (brentq(lambda x, a=a: angle(x) - a * goal, 1e-6, 2.0) for a in (0.1, 0.7))
    measured = np.interp([0.1 * goal, 0.7 * goal], q, t)
    assert abs((measured[1] - measured[0]) - (t70 - t10)) < 0.1 * (t70 - t10)
    speed = np.gradient(q, t).max()
    assert 0.93 * omega_ss < speed < 1.02 * omega_ss
    assert omega_ss < spec.no_load_speed_rad_s
    assert abs(q[-1] - goal) < math.radians(0.5)  # it settles on the goal
    present = servo.read_item(Item.PRESENT_POSITION)
    assert abs(present - 3072) <= 6  # and the servo reports where the body is


def _stand_then_press(cfg) -> PlannedMotion:  # type: ignore[no-untyped-def]
    scene = planner.load_scene(SCENES / "light_switch.toml")
    placed = plan_scene_action(scene, cfg.robot, seed=0)
    assert placed is not None and placed.plan.success
    wb = placed.whole_body
    act = wb.t_s >= wb.handover_t_s - 1e-9  # the action alone, from where the walk put the robot
    t = wb.t_s[act] - wb.t_s[act][0]
    return PlannedMotion(cfg.robot, scene, t, wb.q[act], wb.root_in_world[act], 0.0)


def test_the_demos_press_touches_the_switch_when_the_robot_stands_at_its_placement(humanoid_cfg, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    motion = _stand_then_press(humanoid_cfg)
    _, verdict = dry_run_plan(humanoid_cfg, motion, np.zeros((0, 5)), tmp_path / "press.mcap", {})
    assert verdict is not None and not verdict.fell
    touched = [c for c in verdict.target_contacts if c["other"] in ("switch_plate", "wall")]
    assert touched and max(c["max_force_n"] for c in touched) > 0.05, verdict
    assert verdict.hand_error_m is not None and verdict.hand_error_m < 0.02


def test_a_dry_run_with_the_twin_is_deterministic(humanoid_cfg, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    robot = humanoid_cfg.robot
    motion = hold(robot, crouch(robot), 1.0)
    a = dry_run_plan(humanoid_cfg, motion, np.zeros((0, 5)), tmp_path / "a.mcap", {})[0].twin
    b = dry_run_plan(humanoid_cfg, motion, np.zeros((0, 5)), tmp_path / "b.mcap", {})[0].twin
    assert a is not None and b is not None
    assert np.array_equal(a.trace.arrays()["body_pos"], b.trace.arrays()["body_pos"])


def _light_switch_plan(cfg):  # type: ignore[no-untyped-def]
    """The demo's whole-body plan on ``cfg``'s robot, and its motion for the twin."""
    from blendwalk.limits import joint_drive

    scene = planner.load_scene(SCENES / "light_switch.toml")
    placed = plan_scene_action(scene, cfg.robot, seed=0, drive=joint_drive(cfg))
    assert placed is not None and placed.plan.success
    wb = placed.whole_body
    return wb, PlannedMotion(cfg.robot, scene, wb.t_s, wb.q, wb.root_in_world, wb.handover_t_s)


def test_after_the_walk_the_action_is_replanned_where_the_body_stands(humanoid_cfg, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.planfile import footstep_rows, gait_summary
    from planner.whole_body import LEG_DRIVE_SHARE

    wb, motion = _light_switch_plan(humanoid_cfg)
    result, verdict = dry_run_plan(humanoid_cfg, motion, footstep_rows(wb.footsteps), tmp_path / "loop.mcap",
                                   {"gait": gait_summary(wb)})
    assert verdict is not None and result.run is not None
    names = [p.name for p, _, _ in result.run.phases]
    assert result.run.completed and names[-2:] == ["stand", "action"], result.run.replan_note
    assert set(names[:-2]) == {"walk"} and len(names) - 2 >= (len(wb.footsteps) - 2) // 5  # legs of 5 steps
    assert verdict.replanned and verdict.placement_source == "physics twin"
    assert verdict.open_loop_drift_m is not None and verdict.open_loop_drift_m > verdict.placement_error_m
    assert verdict.placement_error_m < 0.005 and verdict.heading_error_deg < 1.0  # planned where it stands
    assert not verdict.fell and not verdict.unplanned_contacts
    assert verdict.hand_error_m is not None and verdict.hand_error_m < 0.01
    # a leg re-laid from drifted feet may be slowed uniformly by the servo mapping (never re-made at a slower gait)
    assert result.limit_violations == 0 and result.scaling.stretch <= LEG_DRIVE_SHARE
    assert verdict.executed_s <= 1.3 * float(wb.t_s[-1])
    from blendwalk.log import read_log

    kinds = [e["kind"] for e in read_log(tmp_path / "loop.mcap")["/events"]]
    assert kinds.count("phase") == len(names) and "placement" in kinds  # planned and measured placements logged


def test_leg_odometry_follows_the_walk_streamed_in_legs(humanoid_cfg, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The walk is streamed in legs of 5 steps, each on its own timeline: the odometry follows each leg's own
    support (it read the plan's whole-walk timeline from every leg's start, and lost the feet from the second)."""
    from blendwalk.planfile import footstep_rows, gait_summary

    wb, motion = _light_switch_plan(humanoid_cfg)
    result, verdict = dry_run_plan(humanoid_cfg, motion, footstep_rows(wb.footsteps), tmp_path / "odometry.mcap",
                                   {"gait": gait_summary(wb)}, placement_from="odometry")
    assert verdict is not None and result.run is not None
    assert result.run.completed and [p.name for p, _, _ in result.run.phases][-2:] == ["stand", "action"]
    assert verdict.replanned and verdict.placement_source == "leg odometry"
    assert verdict.placement_error_m < 0.01 and verdict.heading_error_deg < 2.0  # what the odometry measured
    assert verdict.hand_error_m is not None and verdict.hand_error_m < 0.01
    assert not verdict.fell and not verdict.unplanned_contacts
