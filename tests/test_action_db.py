"""BVH I/O, retargeting (generated and real clips), action databases and inverse blending."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import planner
from blendwalk.databases import DEFAULT_SKELETON_MAP, load_action_database
from blendwalk.examples import action_specs, generate_clip
from planner.actions.action_db import detect_stroke_frame
from retarget import BvhError, load_skeleton_map, parse_bvh, read_bvh, retarget_arms, write_bvh
from tests.conftest import ROBOTS, ROOT, SHARED

MOCAP = SHARED / "mocap" / "cmu_amc2bvh"


def test_bvh_write_read_round_trip_keeps_fk(tmp_path: Path) -> None:
    motion, _ = generate_clip(action_specs("pour")[4])
    path = write_bvh(tmp_path / "clip.bvh", motion, decimals=12)
    back = read_bvh(path)
    assert back.joint_names == motion.joint_names and back.n_frames == motion.n_frames
    np.testing.assert_allclose(back.positions(), motion.positions(), atol=1e-9, rtol=0)
    ends_a, ends_b = motion.end_site_positions(), back.end_site_positions()
    assert ends_a.keys() == ends_b.keys()
    for k in ends_a:
        np.testing.assert_allclose(ends_a[k], ends_b[k], atol=1e-9, rtol=0)


GOOD = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Arm
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 1 0 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 0 0 0 0 0 90 0 0
0 1 0 0 0 0 0 0 0
"""


def test_bvh_fk_of_a_known_skeleton() -> None:
    m = parse_bvh(GOOD)
    ends = m.end_site_positions()["Arm"]
    np.testing.assert_allclose(ends[0], [1.0, 1.0, 0.0], atol=1e-12)  # arm rotated 90 deg about Z
    np.testing.assert_allclose(ends[1], [2.0, 1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(("edit", "line", "message"), [
    (("0 1 0 0 0 0 0 0 0\n", ""), 20, "truncated MOTION: 1 of 2 frames"),
    (("0 1 0 0 0 0 0 0 0", "0 1 0 0 0 0 0 0"), 20, "expected 9 values"),
    (("0 1 0 0 0 0 0 0 0", "0 1 0 0 zero 0 0 0 0"), 20, "not a number: 'zero'"),
    (("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Yrotation Wrotation"), 9,
     "unknown channel 'Wrotation'"),
    (("Frames: 2", "Frames: two"), 17, "expected 'Frames: N'"),
])
def test_bad_bvh_names_the_line(edit: tuple[str, str], line: int, message: str) -> None:
    with pytest.raises(BvhError) as info:
        parse_bvh(GOOD.replace(*edit), Path("bad.bvh"))
    text = str(info.value)
    assert text.startswith(f"bad.bvh:{line}:"), text
    assert message in text


def _shared_clips() -> list[Path]:
    clips = sorted(MOCAP.glob("*.bvh"))
    if not clips:
        msg = f"the real mocap clips are missing: {MOCAP} (../shared beside the checkout)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip("LOUD: " + msg)
    return clips


@pytest.mark.parametrize("robot_name", ["bw_humanoid", "op3"])
def test_every_real_clip_loads_and_retargets_within_limits(robot_name: str) -> None:
    robot = planner.load_robot(ROBOTS / f"{robot_name}.toml")
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    clips = _shared_clips()
    assert len(clips) == 11
    deviations = []
    for path in clips:
        motion = read_bvh(path)
        Q, results = retarget_arms(motion, smap, robot)
        assert Q.shape == (motion.n_frames, robot.tree.n_q)
        assert np.all(Q >= robot.tree.lower - 1e-12) and np.all(Q <= robot.tree.upper + 1e-12), path.name
        for res in results.values():
            deviations.append(res.mean_deviation_m)
    # the robot's hand follows the human hand path scaled to the robot (OP3 has no upper-arm yaw: looser)
    assert np.mean(deviations) < (0.002 if robot_name == "bw_humanoid" else 0.01), deviations


def test_generated_clips_retarget_closely_and_within_limits(humanoid: planner.Robot) -> None:
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    for action in ("point", "reach", "press", "pour"):
        for spec in action_specs(action):
            motion, _ = generate_clip(spec)
            Q, results = retarget_arms(motion, smap, humanoid)
            assert np.all(Q >= humanoid.tree.lower - 1e-12) and np.all(Q <= humanoid.tree.upper + 1e-12)
            # (13.8 mm at most before the retarget put the hand first where the shoulder's yaw limit leaves the elbow
            # where the human's is not: 10.2 mm; 11.4 mm with examples out to 92 deg)
            assert results["right"].residual_m.max() < 0.015, (spec.name, results["right"].residual_m.max())
            # (2.1 mm on average at 93 deg out and shoulder height, where the hand is on the shoulder's lateral axis and
            # the elbow, bent, needs the upper arm twisted to its 1.6 rad limit; below 1.4 mm elsewhere)
            assert results["right"].residual_m.mean() < 0.0025, (spec.name, results["right"].residual_m.mean())


def test_generated_motion_is_humanlike(humanoid: planner.Robot) -> None:
    """Bell-shaped hand speed into the stroke, rest -> stroke -> rest, the other arm swings back."""
    spec = action_specs("pour")[7]
    motion, stroke = generate_clip(spec)
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    Q, _ = retarget_arms(motion, smap, humanoid)
    eef = humanoid.tree.fk_batch(Q)[:, humanoid.arm("right").end_effector_link, :3, 3]
    speed = np.linalg.norm(np.diff(eef, axis=0), axis=1)
    go = speed[: stroke]
    peak = int(np.argmax(go))
    assert 0.25 * stroke < peak < 0.85 * stroke  # a single bell, not at the ends
    assert go[0] < 0.05 * go.max() and go[-1] < 0.1 * go.max()
    assert np.linalg.norm(eef[0] - eef[-1]) < 0.005  # back to rest
    left = humanoid.tree.fk_batch(Q)[:, humanoid.arm("left").end_effector_link, :3, 3]
    assert left[stroke, 0] < left[0, 0] - 0.01  # the left hand moved backwards


def test_generator_is_deterministic() -> None:
    a, sa = generate_clip(action_specs("reach", seed=5)[3])
    b, sb = generate_clip(action_specs("reach", seed=5)[3])
    assert sa == sb and np.array_equal(a.values, b.values)
    assert len(action_specs("point")) == 80


@pytest.fixture(scope="module")
def point_db(tmp_path_factory: pytest.TempPathFactory) -> tuple[planner.Robot, planner.ActionDatabase]:
    robot = planner.load_robot(ROBOTS / "bw_humanoid.toml")
    db = load_action_database(robot, "point", "right", cache_dir=tmp_path_factory.mktemp("cache"))
    return robot, db


def test_database_is_aligned_and_cached(point_db: tuple[planner.Robot, planner.ActionDatabase], tmp_path: Path) -> None:
    robot, db = point_db
    assert db.n_examples == 80 and 0 < db.stroke_frame < db.n_frames - 1
    eef = robot.tree.fk_batch(db.motions.reshape(-1, robot.tree.n_q))[:, robot.arm("right").end_effector_link, :3, 3]
    eef = eef.reshape(db.n_examples, db.n_frames, 3)
    # the common stroke frame is where each example's hand arrives at its hold: it stays there for the next frames
    # (an example over or around its way may pass farther out before)
    hold = eef[:, db.stroke_frame: db.stroke_frame + 4]
    assert np.all(np.linalg.norm(hold - hold[:, :1], axis=2) < 0.01)
    np.testing.assert_allclose(eef[:, db.stroke_frame], db.reached_m, atol=1e-12)
    cache = tmp_path / "c"
    first = load_action_database(robot, "point", "right", cache_dir=cache)
    files = list(cache.glob("*.npz"))
    assert len(files) == 1
    second = load_action_database(robot, "point", "right", cache_dir=cache)
    assert np.array_equal(first.motions, second.motions) and first.source_hash == second.source_hash
    # blending stays inside the joint limits
    w = np.random.default_rng(0).dirichlet(np.ones(db.n_examples))
    M = db.blend(w)
    assert np.all(M >= robot.tree.lower - 1e-12) and np.all(M <= robot.tree.upper + 1e-12)


def test_inverse_blending_hits_targets_inside_reach(point_db: tuple[planner.Robot, planner.ActionDatabase]) -> None:
    robot, db = point_db
    rng = np.random.default_rng(11)
    eef = robot.arm("right").end_effector_link
    hits, n = 0, 200
    for _ in range(n):
        near = db.nearest(db.reached_m[rng.integers(db.n_examples)], 4)
        w = np.zeros(db.n_examples)
        w[near] = rng.dirichlet(np.ones(len(near)))
        target = robot.tree.fk(w @ db.stroke_postures)[eef, :3, 3]
        res = planner.inverse_blend(db, robot, target)
        if res.success:
            hits += 1
            assert res.residual_m <= 0.001
            assert abs(res.weights.sum() - 1) < 1e-9 and np.all(res.weights >= 0)
            reached = robot.tree.fk(res.weights @ db.stroke_postures)[eef, :3, 3]
            assert np.linalg.norm(reached - target) <= 0.001 + 1e-12
    assert hits >= 0.95 * n


def test_inverse_blending_fails_out_of_reach(point_db: tuple[planner.Robot, planner.ActionDatabase]) -> None:
    robot, db = point_db
    for target in ([0.6, -0.1, 0.1], [0.0, -0.6, 0.1], [0.1, -0.1, 0.8]):
        res = planner.inverse_blend(db, robot, np.array(target))
        assert not res.success and res.reason == "out of reach" and res.residual_m > 0.1


@pytest.mark.parametrize("arm", ["right", "left"])
def test_pointing_covers_ninety_degrees_to_the_side_and_minus_thirty_to_sixty_up(arm: str, tmp_path: Path) -> None:
    """Issue 15 item 3: each arm points from straight ahead to 90 deg out to its own side, every 15 deg from 30 deg
    below the shoulder to 45 deg above it, and at 60 deg above it straight ahead, 45 and 90 deg out (the right arm's
    examples reach +92 deg of azimuth, the left's mirrored ones -92). At 60 deg up, 65-85 deg out lies between two
    columns of examples whose postures differ too much for their blends to reach it (BENCHMARKS.md, session 14)."""
    robot = planner.load_robot(ROBOTS / "bw_humanoid.toml")
    db = load_action_database(robot, "point", arm, cache_dir=tmp_path)
    assert db.left_out == ()
    checker = planner.CollisionChecker(robot, planner.ObstacleSet.from_obstacles([]))
    tree = robot.tree
    shoulder = tree.fk(robot.home())[robot.shoulder_centre_link(arm), :3, 3]
    out = -1.0 if arm == "right" else 1.0  # the body's y axis points left
    directions = [(a, e) for a in range(0, 91, 15) for e in range(-30, 46, 15)] + [(0, 60), (45, 60), (90, 60)]
    for azimuth_deg, elevation_deg in directions:
        az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
        ray = np.array([np.cos(el) * np.cos(az), out * np.cos(el) * np.sin(az), np.sin(el)])
        plan = planner.plan_action(robot, db, checker, shoulder + 1.5 * ray, seed=1)
        assert plan.success, (azimuth_deg, elevation_deg, plan.reason)
        poses = tree.fk(plan.q[plan.stroke_index])
        tip = poses[robot.arm(arm).end_effector_link, :3, 3]
        centre = poses[robot.shoulder_centre_link(arm), :3, 3]
        pointing = (tip - centre) / np.linalg.norm(tip - centre)
        assert np.degrees(np.arccos(min(1.0, float(pointing @ ray)))) < 2.0, (azimuth_deg, elevation_deg)


def test_no_generated_example_jumps_on_a_four_joint_arm(humanoid: planner.Robot) -> None:
    """Retargeted onto bw_humanoid (a 3-joint shoulder and an elbow), no generated clip moves an arm joint faster than
    MAX_EXAMPLE_JOINT_SPEED_RAD_S from one frame to the next: every example goes into its databases. Before the
    elbow hung straight down toward the side (examples.elbow_preference), pointing examples at 92 deg jumped by up to
    3.2 rad in one frame (the upper arm's twist at its limit, the arm over to its other branch)."""
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    for action in ("point", "reach", "press", "pour"):
        for spec in action_specs(action):
            motion, _ = generate_clip(spec)
            _, results = retarget_arms(motion, smap, humanoid)
            for arm, res in results.items():
                assert len(res.jump_frames(planner.MAX_EXAMPLE_JOINT_SPEED_RAD_S * motion.frame_time_s)) == 0, \
                    (spec.name, arm)


def test_op3_leaves_out_the_side_pointing_examples_its_three_joint_arm_follows_only_by_jumping(tmp_path: Path) -> None:
    """OP3's arm (shoulder pitch and roll, elbow; no upper-arm twist) bends its forearm only across the lines of its
    pitch axis: with the elbow bent it cannot put the hand on the shoulder's lateral axis, nor follow a human elbow
    that hangs below an arm pointing sideways. The examples it follows only by jumping between its IK branches are
    left out of its databases, and named; the rest of every family goes in."""
    robot = planner.load_robot(ROBOTS / "op3.toml")
    specs = {s.name: s for s in action_specs("point")}
    for arm in ("right", "left"):
        db = load_action_database(robot, "point", arm, cache_dir=tmp_path)
        assert 0 < len(db.left_out) <= 12 and db.n_examples + len(db.left_out) == len(specs)
        assert all(specs[name].azimuth_deg > 60.0 for name in db.left_out), db.left_out  # far out to the arm's side
        assert not set(db.left_out) & set(db.example_names)
        assert load_action_database(robot, "point", arm, cache_dir=tmp_path).left_out == db.left_out  # (cached)
    for action in ("reach", "press", "pour"):
        assert load_action_database(robot, action, "right", cache_dir=tmp_path).left_out == ()


def test_a_clip_that_jumps_is_left_out_of_a_database_and_named(humanoid: planner.Robot) -> None:
    """build_action_database takes in clips that move no joint faster than MAX_EXAMPLE_JOINT_SPEED_RAD_S, names the
    others in ``left_out``, and refuses when every clip jumps."""
    frames = 40
    t = np.linspace(0.0, 1.0, frames)
    q = np.tile(humanoid.home(), (frames, 1))
    j = humanoid.arm("right").q_indices[1]
    q[:, j] = humanoid.tree.lower[j] + 1.0 * np.sin(np.pi * t)  # out to the side and back
    smooth = planner.ExampleClip("smooth", q, 1 / 30)
    jumpy_q = q.copy()
    jumpy_q[20:, humanoid.arm("right").q_indices[0]] += 2.0  # 2 rad in one frame: 60 rad/s
    jumpy = planner.ExampleClip("jumpy", jumpy_q, 1 / 30)
    db = planner.build_action_database("point", "right", humanoid, [smooth, jumpy])
    assert db.example_names == ("smooth",) and db.left_out == ("jumpy",)
    assert planner.example_jumps(jumpy) and not planner.example_jumps(smooth)
    with pytest.raises(planner.PlannerError, match="every example clip of action 'point' jumps.*jumpy"):
        planner.build_action_database("point", "right", humanoid, [jumpy])


def test_the_cli_jump_threshold_is_the_databases() -> None:
    from blendwalk.cli import ARM_JUMP_RAD_S

    assert ARM_JUMP_RAD_S == planner.MAX_EXAMPLE_JOINT_SPEED_RAD_S


@pytest.mark.parametrize("action", ["press", "reach"])
def test_press_and_reach_blend_out_to_97_percent_of_the_arms_reach(action: str, tmp_path: Path) -> None:
    """Issue 15 item 3: inverse blending reaches targets at 97 % of the arm's geometric reach (the fingertip's
    farthest from the shoulder over postures within the limits), in directions across the examples' span."""
    robot = planner.load_robot(ROBOTS / "bw_humanoid.toml")
    db = load_action_database(robot, action, "right", cache_dir=tmp_path)
    tree, spec = robot.tree, robot.arm("right")
    shoulder = tree.fk(robot.home())[robot.shoulder_centre_link("right"), :3, 3]
    idx = list(spec.q_indices)
    Q = np.tile(robot.home(), (20000, 1))
    Q[:, idx] = np.random.default_rng(0).uniform(tree.lower[idx], tree.upper[idx], (len(Q), len(idx)))
    reach_m = float(np.linalg.norm(tree.fk_batch(Q)[:, spec.end_effector_link, :3, 3] - shoulder, axis=1).max())
    for azimuth_deg in (-10.0, 10.0, 30.0, 50.0):  # toward the right
        for elevation_deg in (-40.0, -15.0, 15.0, 40.0):
            az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
            ray = np.array([np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])
            res = planner.inverse_blend(db, robot, shoulder + 0.97 * reach_m * ray)
            assert res.success, (azimuth_deg, elevation_deg, res.reason, res.residual_m)
    # and no farther than the arm: beyond it inverse blending says so
    res = planner.inverse_blend(db, robot, shoulder + 1.05 * reach_m * np.array([1.0, 0.0, 0.0]))
    assert not res.success and res.reason == "out of reach"


def test_cli_examples_and_database(tmp_path: Path) -> None:
    import subprocess
    import sys

    from tests.conftest import ROOT

    proc = subprocess.run([sys.executable, "-m", "blendwalk", "examples", "point", "--out", str(tmp_path / "clips")],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert len(list((tmp_path / "clips" / "point").glob("*.bvh"))) == 80
    png = tmp_path / "db.png"
    proc = subprocess.run([sys.executable, "-m", "blendwalk", "database", "point", "--clips", str(tmp_path / "clips"),
                           "--png", str(png)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    proc = subprocess.run([sys.executable, "-m", "blendwalk", "database", "juggle"], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 2 and "unknown action 'juggle'" in proc.stderr and "Traceback" not in proc.stderr


# -- walking clips and legs (for the locomotion planner) ----------------------------------------------------

def _crossings(motion) -> int:  # type: ignore[no-untyped-def]
    """Flips of the paper's foot-crossing test: right ankle against the plane (left hip, right hip, left ankle)."""
    P = motion.positions()
    lh, rh = P[:, motion.joint_index("LeftUpLeg")], P[:, motion.joint_index("RightUpLeg")]
    la, ra = P[:, motion.joint_index("LeftFoot")], P[:, motion.joint_index("RightFoot")]
    side = np.sign(np.einsum("ij,ij->i", ra - lh, np.cross(rh - lh, la - lh)))
    return int(np.sum(side[1:] != side[:-1]))


def test_generated_walks_step_as_specified() -> None:
    from blendwalk.walking import ANKLE_HEIGHT_M, generate_walk, walking_specs

    specs = walking_specs()
    names = [s.name for s in specs]
    assert any("turn_left" in n for n in names) and any("turn_right" in n for n in names)
    assert "walk_start" in names and "walk_stop" in names
    for spec in specs:
        motion, steps = generate_walk(spec)
        n_steps = len(steps) - 2  # the two initial stances are not steps
        assert n_steps >= 5
        assert abs(_crossings(motion) - n_steps) <= 2, (spec.name, _crossings(motion), n_steps)
        ankles = motion.positions()[:, motion.joint_index("LeftFoot")]
        assert abs(ankles[:, 1].min() - ANKLE_HEIGHT_M) < 1e-6  # planted feet rest on the floor
    # a left turn ends to the left (+X in the BVH frame), a right turn to the right
    left, _ = generate_walk(next(s for s in specs if s.name == "walk_turn_left_r1"))
    right, _ = generate_walk(next(s for s in specs if s.name == "walk_turn_right_r1"))
    assert left.values[-1, 0] > 0.5 and right.values[-1, 0] < -0.5


@pytest.mark.parametrize("robot_name", ["bw_humanoid", "op3"])
def test_legs_and_root_retarget_on_real_and_generated_walks(robot_name: str) -> None:
    from blendwalk.walking import generate_walk, walking_specs
    from retarget.human_to_robot import retarget_legs, retarget_root

    robot = planner.load_robot(ROBOTS / f"{robot_name}.toml")
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    motions = [read_bvh(p) for p in _shared_clips()] + [generate_walk(walking_specs()[1])[0]]
    for motion in motions:
        Q, legs = retarget_legs(motion, smap, robot)
        assert np.all(Q >= robot.tree.lower - 1e-12) and np.all(Q <= robot.tree.upper + 1e-12)
        for res in legs.values():
            assert res.mean_deviation_m < 0.002
        soles = robot.tree.fk_batch(Q)[:, robot.legs["left"].sole_link]
        assert np.all(soles[:, 2, 2] > np.cos(np.radians(2.0)))  # the sole stays level
        root = retarget_root(motion, smap, robot)
        assert root.xy_m.shape == (motion.n_frames, 2)
    # a straight generated walk moves the robot forward by the human distance times the leg ratio
    root = retarget_root(generate_walk(walking_specs()[1])[0], smap, robot)
    assert root.xy_m[-1, 0] > 0.5 and abs(root.xy_m[-1, 1]) < 0.05


# -- the other arm: mirrored examples --------------------------------------------------------------------------

@pytest.mark.parametrize("clip", [ROOT / "configs/actions/point/point_00_straight.bvh", MOCAP / "16_12.bvh"])
def test_a_mirrored_clip_is_the_mirror_image_of_the_original_and_mirroring_twice_gives_it_back(clip: Path) -> None:
    from retarget import lateral_axis, mirror_motion, mirror_partners, read_bvh

    motion = read_bvh(clip)
    motion = type(motion)(motion.joints, motion.frame_time_s, motion.values[:200], motion.source)
    axis = lateral_axis(motion, "LeftUpLeg", "RightUpLeg")
    partner = mirror_partners(motion, axis)
    names = motion.joint_names
    assert names[partner[names.index("LeftHand")]] == "RightHand" and partner[names.index("Spine")] == names.index("Spine")
    M = np.ones(3)
    M[axis] = -1.0
    P, Q = motion.positions(), mirror_motion(motion, axis).positions()
    scale = float(np.abs(P - P[:, :1]).max())  # the figure's size
    error = np.abs((Q[:, partner] - Q[:, :1]) - (P - P[:, :1]) * M).max() / scale
    # every joint lands on its partner's mirror image: exactly on the generated skeleton, as near as a real
    # subject's unequal sides allow on a capture
    assert error < (1e-9 if clip.parent.name == "point" else 0.15), error
    back = mirror_motion(mirror_motion(motion, axis), axis).positions()
    assert np.abs(back - P).max() < 1e-9 * scale


def test_the_left_arm_database_is_the_right_arms_mirrored_its_strokes_on_the_left(humanoid) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.databases import load_action_database

    left, right = (load_action_database(humanoid, "press", a, cache_dir=None) for a in ("left", "right"))
    assert (left.reached_m[:, 1] > 0.02).all() and (right.reached_m[:, 1] < -0.02).all()
    assert np.allclose(left.reached_m * [1, -1, 1], right.reached_m, atol=2e-3)  # a symmetric robot: mirror strokes


# -- your own skeletons: missing joints named, the up axis and the unit found ------------------------------------

def _z_up(motion):  # type: ignore[no-untyped-def]
    """The clip turned so that its figure stands along +z (as a Z-up capture is stored)."""
    from retarget import BvhMotion
    from retarget.bvh import euler_to_matrices, matrices_to_euler

    root = motion.joints[0]
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    v = motion.values.copy()
    pos = [k for k, c in enumerate(root.channels) if c.endswith("position")]
    rot = [k for k, c in enumerate(root.channels) if c.endswith("rotation")]
    order = "".join(root.channels[k][0] for k in rot)
    v[:, pos] = v[:, pos] @ Rx.T
    v[:, rot] = matrices_to_euler(order, Rx @ euler_to_matrices(order, v[:, rot]))
    return BvhMotion(motion.joints, motion.frame_time_s, v, motion.source)


def test_a_z_up_clip_is_found_z_up_and_retargeted_as_its_y_up_original(humanoid) -> None:  # type: ignore[no-untyped-def]
    from retarget.human_to_robot import fit_skeleton

    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    motion = read_bvh(MOCAP / "16_12.bvh")
    motion = type(motion)(motion.joints, motion.frame_time_s, motion.values[:200], motion.source)
    fit_y, fit_z = fit_skeleton(motion, smap), fit_skeleton(_z_up(motion), smap)
    assert (fit_y.up_axis, fit_z.up_axis) == ("y", "z") and fit_y.unit == "CMU (inch / 0.45)"
    q_y, _ = retarget_arms(motion, smap, humanoid)
    q_z, _ = retarget_arms(_z_up(motion), smap, humanoid)
    assert np.abs(q_y - q_z).max() < 1e-6  # before, the map's y was trusted: the arm clamped, the hand overhead


def test_a_skeleton_the_map_does_not_fit_is_named_part_by_part_with_the_closest_joints(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.cli import main

    clip = tmp_path / "renamed.bvh"
    text = (ROOT / "configs/actions/point/point_00_straight.bvh").read_text()
    clip.write_text(text.replace("LeftArm", "L_UpperArm").replace("RightForeArm", "R_Elbow"))
    assert main(["retarget", str(clip), "--robot", "bw_upper"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "the left arm's shoulder 'LeftArm' (closest: 'LeftForeArm', 'L_UpperArm'" in err[0]
    assert "the right arm's elbow 'RightForeArm'" in err[0] and "pass it with --map" in err[0]


def test_retarget_out_on_a_legged_robot_keeps_the_arms_and_reports_map_axis_and_unit(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    import json

    from blendwalk.cli import main

    assert main(["retarget", str(MOCAP / "16_12.bvh"), "--out", str(tmp_path), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["16_12.bvh"]
    assert (row["map"], row["up_axis"], round(row["unit_m"], 4)) == ("cmu", "y", 0.0564)
    saved = np.load(tmp_path / "16_12.npz")
    names = list(saved["joint_names"])
    assert saved["q"][:, names.index("r_sho_pitch")].std() > 0.01  # the arms move, as they do in the clip
    assert saved["q"][:, names.index("r_knee")].std() > 0.01
    with pytest.raises(SystemExit):
        main(["database", "--help"])
    assert "--map" in capsys.readouterr().out


def test_stroke_is_the_hold_not_a_via_passing_farther_out() -> None:
    """A hand that rises high over an obstacle and comes down onto a low target: the stroke is its arrival there."""
    tau = np.linspace(0.0, 1.0, 41)
    bell = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    rest, via, target = np.zeros(3), np.array([0.15, 0.0, 0.35]), np.array([0.3, 0.0, 0.05])
    s = bell[:, None]
    go = (1 - s) ** 2 * rest + 2 * s * (1 - s) * (2 * via - 0.5 * (rest + target)) + s**2 * target
    path = np.concatenate([np.zeros((5, 3)), go, np.repeat(target[None], 10, axis=0), go[::-1]])
    assert np.linalg.norm(path - rest, axis=1).argmax() < 5 + 35  # it does pass farther out on its way
    stroke = detect_stroke_frame(path)
    assert 5 + 36 <= stroke <= 5 + 40 and np.linalg.norm(path[stroke] - target) < 0.002
    # a straight reach that turns back at once: its farthest point
    straight = np.concatenate([np.zeros((5, 3)), go * [1, 1, 0], go[::-1] * [1, 1, 0]])
    assert abs(detect_stroke_frame(straight) - (5 + 40)) <= 3


def test_retarget_counts_the_frames_at_which_an_arm_jumps(capsys: pytest.CaptureFixture[str]) -> None:
    """CMU 14_24 twice switches bw_humanoid's right arm to its other inverse-kinematics branch (the upper arm's
    twist at its limit); 16_15 starts with CMU's T-pose, from which the left arm drops in one frame."""
    from blendwalk.cli import main

    clips = {p.name: p for p in _shared_clips()}
    assert main(["retarget", "--json", str(clips["14_24.bvh"]), str(clips["16_15.bvh"])]) == 0
    report = json.loads(capsys.readouterr().out)
    assert (report["14_24.bvh"]["right_arm_jumps"], report["14_24.bvh"]["left_arm_jumps"]) == (2, 0)
    assert (report["16_15.bvh"]["right_arm_jumps"], report["16_15.bvh"]["left_arm_jumps"]) == (0, 1)
