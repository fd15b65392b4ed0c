"""Executable plans: joints within their drives' speed-torque lines, the walk made within them, the action re-timed
only where it must be, soles planted while standing up, clearance from obstacles."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import planner
from blendwalk.action import plan_scene_action
from blendwalk.config import load_robot_config
from blendwalk.limits import DUTY_SHARE, derived_limits, joint_drive
from blendwalk.locomotion import gait_for
from planner.locomotion.footsteps import footsteps_along
from planner.locomotion.gait import check_walk, choose_gait, retime_steps
from planner.locomotion.walking_pattern import Gait, WalkingPattern, generate_walk, load_shares
from planner.model.drive import speed_torque_ratio, static_torques
from planner.model.timing import retime
from planner.whole_body import LEG_DRIVE_SHARE, MIN_STAND_KNEE_RAD, STAND_DROP_M, stand_up, walk_leg
from tests.conftest import SCENES


@pytest.fixture(scope="module")
def cfg():  # type: ignore[no-untyped-def]
    return load_robot_config("bw_humanoid")


def _crouch(robot: planner.Robot, knee: float) -> np.ndarray:
    q = robot.home()
    for side in ("l", "r"):
        for j, a in (("hip_pitch", knee / 2), ("knee", knee), ("ank_pitch", knee / 2)):
            q[robot.joint_names.index(f"{side}_{j}")] = a
    return q


def test_static_torques_follow_the_load(cfg) -> None:  # type: ignore[no-untyped-def]
    robot = cfg.robot
    names = robot.joint_names
    straight = static_torques(robot, robot.home()[None], robot.base_pose()[None])[0]
    assert abs(straight[names.index("l_knee")]) < 0.02  # straight legs: the weight goes through the knees
    bent = np.abs(static_torques(robot, np.stack([_crouch(robot, 0.4), _crouch(robot, 0.8)]),
                                 np.repeat(robot.base_pose()[None], 2, axis=0)))
    knee = names.index("l_knee")
    assert 0.05 < bent[0, knee] < bent[1, knee] < 1.0  # deeper, more; on two feet, under a newton-metre
    single = np.abs(static_torques(robot, _crouch(robot, 0.8)[None], robot.base_pose()[None], np.array([[1.0, 0.0]])))
    assert single[0, knee] > 1.8 * bent[1, knee]  # one foot carries the whole body
    assert single[0, names.index("r_knee")] < 0.1  # the other leg in the air holds only its foot and shin
    # the speed-torque line: free at no load up to the share of the no-load speed, slower under load
    drive = joint_drive(cfg)
    v = np.full((1, robot.tree.n_q), DUTY_SHARE * 4.0)
    free, loaded = speed_torque_ratio(drive, v, np.zeros_like(v)), speed_torque_ratio(drive, v, np.full_like(v, 1.5))
    assert np.all(free < 1.0) and np.all(loaded > 1.0)


def test_a_walk_at_a_period_on_the_sample_grid_keeps_its_feet(cfg) -> None:  # type: ignore[no-untyped-def]
    """At a 0.6 s period some landings fall on the 10 ms grid by a rounding; the feet stay on their footsteps."""
    robot = cfg.robot
    s = np.linspace(0.0, 1.0, 50)
    path = np.column_stack([s * 4, 0.6 * s, np.zeros(50), np.zeros(50)])
    gait = Gait(0.6, 0.1, 0.02, 0.04, 0.4, 0.6)
    walk = generate_walk(robot, retime_steps(footsteps_along(path, robot.steps), gait), gait=gait)
    assert walk.ik_unreachable == 0 and walk.limit_violations == 0
    assert np.abs(np.diff(walk.q, axis=0)).max() / 0.01 < 6.0  # no jump back to the start stance


def test_the_chosen_gait_keeps_every_joint_under_its_line_and_a_faster_one_does_not(cfg) -> None:  # type: ignore[no-untyped-def]
    robot, drive = cfg.robot, joint_drive(cfg)
    gait = choose_gait(robot, drive)
    s = np.linspace(0.0, 1.0, 60)
    steps = footsteps_along(np.column_stack([s * 5, 0.7 * s, np.zeros(60), np.zeros(60)]), robot.steps)
    walk = generate_walk(robot, retime_steps(steps, gait), gait=gait)
    check = check_walk(robot, walk, drive)
    assert check.ok, check.describe()
    v = np.diff(walk.q, axis=0) / np.diff(walk.t_s)[:, None]
    tau = static_torques(robot, walk.q[1:], walk.root_in_world[1:], load_shares(walk)[1:])
    assert speed_torque_ratio(drive, v, tau).max() <= 1.02  # every sample, not only the checked ones
    hurried = Gait(0.35, gait.double_support_ratio, gait.foot_lift_m, gait.pelvis_drop_m)
    fast = check_walk(robot, generate_walk(robot, retime_steps(steps, hurried), gait=hurried), drive)
    assert not fast.ok and (fast.speed_ratio > 1.0 or fast.acceleration_ratio > 1.0)


def test_retiming_slows_only_what_needs_it_and_holds_still_stretches() -> None:
    t = np.linspace(0.0, 3.0, 301)
    q = np.zeros((301, 2))
    q[:100, 0] = 0.2 * (1 - np.cos(np.pi * t[:100] / 1.0)) / 2  # slow: 0.2 rad in a second
    q[100:150, 0] = q[99, 0]  # held for half a second
    fast = (t[150:] - 1.5) / 1.5
    q[150:, 0] = q[99, 0] + 2.0 * (fast - np.sin(2 * np.pi * fast) / (2 * np.pi))  # 2 rad in 1.5 s, peak 2.7 rad/s
    r = retime(t, q, np.array([1.5, 1.5]), np.array([20.0, 20.0]))
    v = np.abs(np.diff(r.q, axis=0)) / np.diff(r.t_s)[:, None]
    assert v.max() <= 1.5 * 1.03
    early = r.t_s <= 0.98
    assert np.allclose(r.q[early, 0], np.interp(r.t_s[early], t, q[:, 0]), atol=2e-3)  # the slow part as planned
    held = (r.source_t_s > 1.01) & (r.source_t_s < 1.49)
    assert np.ptp(r.q[held, 0]) < 1e-9 and np.ptp(r.t_s[held]) > 0.4  # the hold kept its time
    assert 1.0 < r.duration_ratio < 1.8 and r.slowest_share < 0.8
    assert abs(r.q[-1, 0] - q[-1, 0]) < 1e-9  # and it ends where it should


def test_the_light_switch_plan_is_timed_within_the_drives_stands_up_planted_and_keeps_clear(cfg) -> None:  # type: ignore[no-untyped-def]
    robot, drive = cfg.robot, joint_drive(cfg)
    scene = planner.load_scene(SCENES / "light_switch.toml")
    placed = plan_scene_action(scene, robot, seed=0, drive=drive)
    assert placed is not None and placed.plan.success, placed.plan.reason if placed else ""
    wb = placed.whole_body
    v = np.abs(np.diff(wb.q, axis=0)) / np.diff(wb.t_s)[:, None]
    assert np.all(v <= drive.max_speed_rad_s * 1.02)  # nothing for the servo mapping to stretch
    # the stand-up: the root rises to the action's base, the soles stay where the last steps put them
    up = (wb.t_s >= wb.walk.t_s[-1] - 1e-9) & (wb.t_s <= wb.handover_t_s + 1e-9)
    assert up.sum() > 10
    for leg in robot.legs.values():
        soles = np.array([robot.tree.fk(q, r)[leg.sole_link, :3, 3] for q, r in zip(wb.q[up], wb.root_in_world[up],
                                                                                    strict=True)])
        assert np.abs(soles - soles[0]).max() < 1e-3
    assert abs(wb.action_base[2, 3] - (robot.base_height_m - STAND_DROP_M)) < 1e-9
    # the action keeps 1 cm from every obstacle but the target's own surface (the hand touches the switch)
    act = wb.t_s >= wb.handover_t_s
    others = [o for o in scene.obstacles if o.name not in ("switch_plate", "wall")]
    arm = planner.CollisionChecker(robot, others, links=["r_upper_arm", "r_forearm", "r_hand"], self_collision=False)
    clearance = arm.at(wb.action_base).clearance(wb.q[act])
    assert clearance.min() >= 0.01 - 1e-3, clearance.min()
    assert wb.retiming["action"] < 1.6  # slowed where it had to be, not stretched four times over
    assert math.isfinite(wb.retiming["stand"])
    from blendwalk.planfile import cruise_speed_m_s, walk_speed_m_s

    overall, cruise = walk_speed_m_s(wb), cruise_speed_m_s(wb)
    assert overall is not None and cruise is not None and 0.05 < overall < cruise < 0.15  # holds left out: faster


def test_derived_limits_say_where_they_come_from(cfg, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.cli import main

    rows = {d.joint: d for d in derived_limits(cfg)}
    knee, pan = rows["l_knee"], rows["head_pan"]
    assert knee.max_velocity_rad_s == pytest.approx(DUTY_SHARE * 46 * 2 * math.pi / 60)  # 0.8 x 46 rev/min
    assert knee.holding_torque_nm > 0.5 and knee.velocity_at_load_rad_s < pan.velocity_at_load_rad_s
    assert cfg.servo_map.by_joint("l_knee").max_acceleration_rad_s2 is None  # no firmware profile: no limit
    assert main(["check", "bw_humanoid"]) == 0
    out = capsys.readouterr().out
    assert "no-load speed at 12 V (e-manual)" in out and "l_knee" in out and "at load" in out


def test_a_joint_space_path_ending_on_a_corner_is_re_timed_not_crawled() -> None:
    # a joint-space fallback's arm path (the planner's, kept as data) that turns 84 degrees four samples before it
    # comes to rest: TOPP-RA's spline curves hard there and used to crawl (1.36 s re-timed to 718 s)
    d = np.load(Path(__file__).parent / "data" / "crawl_path.npz")
    r = retime(d["t_s"], d["q"], d["v_max"], d["a_max"])
    assert r.duration_ratio < 2.0, r.duration_ratio
    v = np.abs(np.diff(r.q, axis=0)) / np.diff(r.t_s)[:, None]
    assert np.all(v <= d["v_max"] * 1.05)
    assert np.allclose(r.q[-1], d["q"][-1])


def _short_walk(robot: planner.Robot, gait: Gait) -> WalkingPattern:
    s = np.linspace(0.0, 1.0, 20)
    path = np.column_stack([s, 0.3 * s, np.zeros(20), np.zeros(20)])
    assert robot.steps is not None
    return generate_walk(robot, retime_steps(footsteps_along(path, robot.steps), gait), robot.home(), gait=gait)


def test_a_stand_up_on_wide_soles_lowers_the_root_instead_of_locking_the_knees(cfg) -> None:  # type: ignore[no-untyped-def]
    robot = cfg.robot
    walk = _short_walk(robot, Gait.of(robot))
    feet = walk.feet_in_world.copy()
    feet[-1, 0, 1] += 0.05  # the left sole 5 cm further out, the right 5 cm: a stance a drifted walk can leave
    feet[-1, 1, 1] -= 0.05
    wide = replace(walk, feet_in_world=feet)
    x, y = feet[-1, :, 0].mean(), feet[-1, :, 1].mean()
    base = robot.base_pose(float(x), float(y), 0.0)
    base[2, 3] -= STAND_DROP_M
    _, q, roots = stand_up(robot, wide, robot.home(), base)
    assert roots[-1][2, 3] < base[2, 3] - 1e-3  # lower than asked
    for side in ("l", "r"):
        assert abs(q[-1, robot.joint_names.index(f"{side}_knee")]) >= MIN_STAND_KNEE_RAD - 1e-6
    for k, leg in enumerate(robot.legs.values()):  # the soles stay planted where the walk left them
        sole = robot.tree.fk(q[-1], roots[-1])[leg.sole_link, :3, 3]
        assert np.linalg.norm(sole[:2] - feet[-1, k, :2]) < 2e-3


def test_a_walk_leg_keeps_its_gait_and_is_refused_when_far_beyond_its_drives(cfg) -> None:  # type: ignore[no-untyped-def]
    robot = cfg.robot
    drive = joint_drive(cfg)
    gait = gait_for(robot, drive)  # the fastest gait these drives allow
    walk = _short_walk(robot, gait)
    assert check_walk(robot, walk, drive).ok
    feet = [(float(x), float(y), float(yaw)) for x, y, _, yaw in walk.feet_in_world[0]]
    assert robot.steps is not None
    path = np.column_stack([np.linspace(0, 1, 20), np.linspace(0, 0.3, 20), np.zeros(20), np.zeros(20)])
    ahead = retime_steps(footsteps_along(path, robot.steps), gait)[2:]
    little = replace(drive, no_load_speed_rad_s=drive.no_load_speed_rad_s * 0.9)  # a little over: kept as it is
    assert not check_walk(robot, walk, little).ok and check_walk(robot, walk, little).within(LEG_DRIVE_SHARE)
    leg = walk_leg(robot, feet, ahead, robot.home(), gait, drive=little)
    assert leg.gait == gait  # the same gait: the servo mapping slows it uniformly, it is not re-made slower
    far = replace(drive, no_load_speed_rad_s=drive.no_load_speed_rad_s * 0.5)
    with pytest.raises(planner.PlannerError, match="ask too much of a joint"):
        walk_leg(robot, feet, ahead, robot.home(), gait, drive=far)


def test_the_action_is_replanned_from_the_root_as_the_legs_hold_it(cfg) -> None:  # type: ignore[no-untyped-def]
    # the legs' sag leans the body: the root's pose over the two flat soles comes from the servos' present angles
    from blendwalk.execution import root_over_soles

    robot = cfg.robot
    place = planner.Placement(0.4, -0.2, 0.3)
    q = _crouch(robot, 0.4)
    upright = root_over_soles(robot, q, place)
    assert upright is not None
    np.testing.assert_allclose(upright[:3, :3], planner.make_transform(None, (0.0, 0.0, 0.3))[:3, :3], atol=1e-9)
    sole = robot.tree.fk(q)[robot.legs["left"].sole_link][:3, 3]
    assert upright[2, 3] == pytest.approx(-sole[2], abs=1e-9) and tuple(upright[:2, 3]) == (0.4, -0.2)
    leaning = q.copy()  # both ankles give 0.03 rad under the load: the body above them pitches by as much
    for side in ("l", "r"):
        leaning[robot.joint_names.index(f"{side}_ank_pitch")] += 0.03
    T = root_over_soles(robot, leaning, place)
    assert T is not None
    pitch = math.atan2(-T[2, 0], math.hypot(T[0, 0], T[1, 0]))
    assert abs(abs(pitch) - 0.03) < 1e-6  # (its sign is the ankle axis's)
    assert math.atan2(T[1, 0], T[0, 0]) == pytest.approx(0.3, abs=1e-9)  # the heading stays the placement's


def test_re_timing_keeps_a_sharp_cornered_path_within_its_velocity_bounds() -> None:
    # a joint-space path (RRT-Connect's: straight segments meeting at sharp corners), read back through its samples
    # after TOPP-RA timed a spline through them, must not run over a bound for a step either
    rng = np.random.default_rng(3)
    corners = np.cumsum(rng.normal(scale=0.6, size=(6, 3)), axis=0)
    q = np.concatenate([np.linspace(a, b, 12, endpoint=False) for a, b in itertools.pairwise(corners)]
                       + [corners[-1:]])
    t = np.linspace(0.0, 1.0, len(q))
    v_max, a_max = np.array([2.0, 3.0, 4.0]), np.array([40.0, 40.0, 40.0])
    r = retime(t, q, v_max, a_max, 0.01)
    v = np.abs(np.diff(r.q, axis=0)) / np.diff(r.t_s)[:, None]
    assert np.all(v <= v_max * 1.02), (v / v_max).max()
    np.testing.assert_allclose(r.q[[0, -1]], q[[0, -1]], atol=1e-9)
