"""The three shipped scenes (paper Figs. 1, 8 and 9) load and mean what they say."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import planner
from tests.conftest import SCENES


@pytest.mark.parametrize(("name", "action", "kinds"), [
    ("light_switch", "press", {"box", "mesh"}),
    ("point_over", "point", {"mesh"}),
    ("pour_table", "pour", {"box", "cylinder", "mesh", "pointcloud"}),
])
def test_shipped_scene(name: str, action: str, kinds: set[str]) -> None:
    scene = planner.load_scene(SCENES / f"{name}.toml")
    assert scene.name == name and scene.target.action == action
    assert {o.kind for o in scene.obstacles} == kinds
    assert scene.robot_path is not None and scene.robot_path.is_file()
    target = scene.target.position_in_world_m
    # the target itself is free space, among the obstacles (within 0.5 m of one)
    distances = [float(o.signed_distance(target[None])[0]) for o in scene.obstacles]
    assert min(distances) >= 0.0
    assert min(distances) < 0.5


def test_light_switch_target_sits_on_the_switch() -> None:
    scene = planner.load_scene(SCENES / "light_switch.toml")
    plate = scene.obstacle("switch_plate")
    d = float(plate.signed_distance(scene.target.position_in_world_m[None])[0])
    assert 0.0 <= d < 0.005


def test_obstacle_poses_apply(tmp_path: Path) -> None:
    scene = planner.load_scene(SCENES / "pour_table.toml")
    mug = scene.obstacle("mug")
    verts, faces = mug.render_mesh()
    assert faces.shape[0] == mug.triangle_count > 0
    centre = verts.mean(axis=0)
    assert np.linalg.norm(centre[:2] - np.array([0.86, -0.20])) < 0.05
    cloud = scene.obstacle("fruit_bowl")
    pts, _ = cloud.render_mesh()
    assert pts.min(axis=0)[2] > 0.28  # the bowl stands on the table top


def test_demo_runs_and_draws(demo_run) -> None:  # type: ignore[no-untyped-def]
    out, proc = demo_run
    assert proc.returncode == 0, proc.stderr
    for name in ("light_switch_views.png", "light_switch_search.png", "light_switch_walk.png"):
        png = out / name
        assert png.is_file() and png.stat().st_size > 20_000
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "0 limit violations" in proc.stdout and "completed" in proc.stdout
    from blendwalk.log import read_log
    from blendwalk.planfile import load_plan

    plan = load_plan(out / "light_switch.npz")  # the plan file too, walk and press
    assert len(plan.footsteps) > 4 and plan.handover_t_s > 0 and len(plan.root_in_world) == len(plan.times_s)

    log = read_log(out / "light_switch_dryrun.mcap")
    assert len(log["/plan"]) == 1 and len(log["/joint_commands"]) > 100 and len(log["/joint_states"]) > 100
    kinds = [e["kind"] for e in log["/events"]]
    assert kinds[:4] == ["feedforward", "phase", "servo_map", "start"] and kinds[-1] == "stop"  # the gains, the walk
    assert kinds.count("stop") == kinds.count("phase") >= 3  # the walk's legs, the stand-up, the action


# -- failures that say why, before any search ---------------------------------------------------------------

def _variant(tmp_path: Path, old: str, new: str) -> Path:
    from tests.conftest import ROBOTS, SCENES

    text = (SCENES / "light_switch.toml").read_text()
    assert old in text
    text = text.replace(old, new).replace('robot = "../robots/', f'robot = "{ROBOTS}/')
    path = tmp_path / "variant.toml"
    path.write_text(text.replace('"assets/', f'"{SCENES}/assets/'))
    return path


@pytest.mark.parametrize(("old", "new", "field", "words"), [
    ("xy_m = [0.0, 0.0]", "xy_m = [1.2, 0.3]", "start.xy_m", "stands inside obstacle 'wall': move the start"),
    ("position_m = [1.185, -0.06, 0.43]", "position_m = [1.22, 0.3, 0.43]", "target.position_m",
     "lies 20 mm inside obstacle 'wall': a press target must be on its surface"),
])
def test_check_and_plan_name_a_start_or_target_inside_an_obstacle(tmp_path: Path, capsys, old: str, new: str,  # type: ignore[no-untyped-def]
                                                                 field: str, words: str) -> None:
    from blendwalk.cli import main

    scene = _variant(tmp_path, old, new)
    assert main(["check", str(scene)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{scene}: {field}: expected a scene the robot can act in" in err and words in err
    assert main(["plan", str(scene), "--out", str(tmp_path / "p.npz")]) == 1
    captured = capsys.readouterr()
    out = captured.out + captured.err
    assert "planning failed" in out and words in out and "time limit" not in out


def test_a_target_above_every_example_fails_at_once_naming_the_examples_reach() -> None:
    from blendwalk.action import plan_scene_action
    from blendwalk.config import load_robot_config

    scene = planner.load_scene(SCENES / "light_switch.toml")
    high = replace(scene, target=replace(scene.target, position_in_world_m=np.array([1.185, -0.06, 0.85])))
    placed = plan_scene_action(high, load_robot_config("bw_humanoid").robot, seed=0)
    assert placed is not None and not placed.plan.success
    why = placed.plan.reason
    assert "0.85 m above the floor; the right arm's press examples reach from 0.25 to 0.55 m" in why, why
    assert placed.whole_body.placements_tried == 0  # nothing was searched


def test_a_search_that_runs_out_counts_why_each_placement_failed() -> None:
    from planner.whole_body import FailureTally

    tally = FailureTally()
    for r in ("inverse blending: out of reach (residual 412.0 mm)", "inverse blending: out of reach (residual 61.5 mm)",
              "the walk there collides at t=3.20 s", "inverse blending: out of reach (residual 80.0 mm)"):
        tally.add(r, float(r.split("residual ")[1].split(" mm")[0]) / 1000 if "residual" in r else None)
    assert tally.describe() == "3: inverse blending: out of reach, best 62 mm short; 1: the walk there collides"


def test_a_target_on_the_left_with_no_arm_named_is_pressed_with_the_left_arm(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.cli import main
    from tests.conftest import ROBOTS

    text = (SCENES / "light_switch.toml").read_text()
    for old, new in (("position_m = [1.185, -0.06, 0.43]", "position_m = [1.185, 0.06, 0.43]"),
                     ('arm = "right"\n', ""), ("xyz_m = [1.194, -0.06, 0.43]", "xyz_m = [1.194, 0.06, 0.43]"),
                     ("xyz_m = [1.12, -0.12, 0.0]", "xyz_m = [1.12, 0.12, 0.0]"),  # the whole scene mirrored
                     ('robot = "../robots/', f'robot = "{ROBOTS}/'), ('"assets/', f'"{SCENES}/assets/')):
        assert old in text
        text = text.replace(old, new)
    scene = tmp_path / "mirrored.toml"
    scene.write_text(text)
    assert main(["plan", str(scene), "--out", str(tmp_path / "p.npz"), "--quiet"]) == 0
    assert "press with the left arm planned" in capsys.readouterr().out


def test_the_planning_budgets_are_settable_from_the_command_line(capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.cli import main

    for argv, words in ((["--time-limit", "0"], "--time-limit must be between 0.1 and 600 s, got 0"),
                        (["--max-expansions", "-3"], "--max-expansions must be between 1 and 1000000, got -3")):
        assert main(["plan", "point_over", *argv]) == 2
        assert words in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["plan", "--help"])
    out = capsys.readouterr().out
    assert "--time-limit S" in out and "--max-expansions N" in out


DATA_SCENES = Path(__file__).parent / "data" / "scenes"


def test_a_press_orientation_sets_the_direction_the_hand_moves_into_the_switch() -> None:
    from blendwalk.action import plan_scene_action
    from blendwalk.config import load_robot_config
    from planner.whole_body import hand_approach_error_deg

    robot = load_robot_config("bw_humanoid").robot
    scene = planner.load_scene(DATA_SCENES / "lwall_switch.toml")
    np.testing.assert_allclose(scene.target.approach_in_world, [0.0, 1.0, 0.0], atol=1e-12)  # rpy (0, 0, 90): +y
    placed = plan_scene_action(scene, robot, seed=0)
    assert placed is not None and placed.plan.success, placed.plan.reason if placed else "no placement"
    wb = placed.whole_body
    assert wb.approach_error_deg is not None and wb.approach_error_deg <= 15.0
    # measured again from the motion itself: the hand's last 2 cm before the stroke run into the side wall's face
    assert hand_approach_error_deg(robot, "right", placed.plan, placed.base_pose, np.array([0.0, 1.0, 0.0])) <= 15.0
    assert abs(wb.placement[2] - np.pi / 2) <= np.radians(15.0)  # the body faces the side wall
    # the closed loop's re-plan where the robot stands keeps to the approach too
    from planner.whole_body import plan_action_at

    q = wb.q[np.searchsorted(wb.t_s, wb.handover_t_s)]
    ok = plan_action_at(robot, placed.database, placed.checker, scene.target.position_in_world_m, placed.base_pose, q,
                        approach_in_world=np.array([0.0, 1.0, 0.0]))
    assert ok.plan.success, ok.plan.reason
    up = plan_action_at(robot, placed.database, placed.checker, scene.target.position_in_world_m, placed.base_pose, q,
                        approach_in_world=np.array([0.0, 0.0, 1.0]))
    assert not up.plan.success and "approaches the target too far off the direction it asks for" in up.plan.reason
    # without the orientation nothing is asked of the approach, and none is reported
    free = replace(scene, target=replace(scene.target, orientation_in_world=None))
    other = plan_scene_action(free, robot, seed=0)
    assert other is not None and other.plan.success and other.whole_body.approach_error_deg is None


def test_an_orientation_for_an_action_without_an_approach_is_refused_naming_the_field(tmp_path: Path) -> None:
    text = (SCENES / "point_over.toml").read_text().replace('action = "point"',
                                                             'action = "point"\norientation_rpy_deg = [0, 0, 90]')
    (tmp_path / "s.toml").write_text(text.replace('"assets/', f'"{SCENES}/assets/').replace(
        'robot = "../robots/', f'robot = "{SCENES.parent}/robots/'))
    with pytest.raises(planner.ConfigError) as err:
        planner.load_scene(tmp_path / "s.toml")
    assert "target.orientation_rpy_deg" in str(err.value) and "press" in str(err.value)


def test_the_approach_is_the_hands_travel_over_its_last_two_centimetres() -> None:
    from planner.actions.metrics import approach_error_deg

    path = np.array([[0.0, 0.0, -0.1], [0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.03, 0.0, 0.0]])
    assert approach_error_deg(path, np.array([1.0, 0.0, 0.0])) == pytest.approx(0.0, abs=1e-9)
    assert approach_error_deg(path, np.array([0.0, 1.0, 0.0])) == pytest.approx(90.0)
    assert np.isnan(approach_error_deg(path[2:], np.array([1.0, 0.0, 0.0])))  # 2 cm of path were never travelled
    # a hook just before the stroke counts: the last 2 cm come up from below
    hook = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.05, 0.0, 0.02]])
    assert approach_error_deg(hook, np.array([1.0, 0.0, 0.0])) == pytest.approx(90.0)


def test_a_reach_region_with_an_approach_takes_only_placements_facing_along_it() -> None:
    from planner.locomotion.astar import ReachRegion

    region = ReachRegion((1.0, 0.0), 0.08, 0.24, approach_xy=(1.0, 0.0))
    assert region.contains(0.85, 0.0, 0.0) and region.contains(0.85, 0.0, np.radians(14.0))
    assert not region.contains(0.85, 0.0, np.radians(20.0))
    assert ReachRegion((1.0, 0.0), 0.08, 0.24).contains(0.85, 0.0, np.radians(20.0))
    # the floor guide's goal: positions from which the target can be faced with such a heading
    ok = region.approachable(np.array([[0.85, 0.0], [1.0, 0.15], [1.15, 0.0]]))
    assert ok.tolist() == [True, False, False]


def _cubby(closed: bool) -> list[planner.Obstacle]:
    """A shelf cubby (12 cm inside) around (1.0, 0.0, 0.4), open toward the robot unless ``closed``."""
    centre = np.array([1.0, 0.0, 0.4])
    walls = []
    for axis in range(3):
        for sign in (-1, 1):
            if axis == 0 and sign == -1 and not closed:
                continue
            size = np.full(3, 0.14)
            size[axis] = 0.01
            c = centre.copy()
            c[axis] += sign * 0.065
            walls.append(planner.BoxObstacle(f"cubby_{'xyz'[axis]}{'+' if sign > 0 else '-'}",
                                             planner.make_transform(c), size))
    return walls


def test_an_enclosed_target_fails_at_once_naming_what_closes_it() -> None:
    from blendwalk.action import plan_scene_action
    from blendwalk.config import load_robot_config
    from planner.whole_body import enclosing_obstacles

    robot = load_robot_config("bw_humanoid").robot
    light = planner.load_scene(SCENES / "light_switch.toml")
    target = np.array([1.0, 0.0, 0.4])
    assert enclosing_obstacles(_cubby(closed=False), target, 0.22) == []  # the open side is a way in
    walls = enclosing_obstacles(_cubby(closed=True), target, 0.22)
    assert sorted(walls) == sorted(o.name for o in _cubby(closed=True))
    for action in ("press", "pour"):
        scene = replace(light, obstacles=tuple(_cubby(closed=True)),
                        target=replace(light.target, action=action, position_in_world_m=target))
        placed = plan_scene_action(scene, robot, seed=0)
        assert placed is not None and not placed.plan.success
        assert "is enclosed: every straight way out of it within 0.22 m (the arm's length) meets" in placed.plan.reason
        assert placed.whole_body.placements_tried == 0  # nothing was searched
    # an open cubby is searched as any scene (whatever comes of it, it is not called enclosed)
    scene = replace(light, obstacles=tuple(_cubby(closed=False)), target=replace(light.target, position_in_world_m=target))
    placed = plan_scene_action(scene, robot, seed=0)
    assert placed is not None and "enclosed" not in placed.plan.reason


def test_a_plan_with_no_arm_named_is_run_and_judged_with_the_arm_it_acts_with(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    # the light switch sits right of the robot's path: with no arm named the planner takes the right arm (the robot's
    # first arm is the left); the dry run's judge and the closed loop's re-plan must use the right one too
    from blendwalk.cli import _motion_of_plan_file, main
    from blendwalk.config import load_robot_config
    from blendwalk.planfile import load_plan
    from tests.conftest import ROBOTS

    text = (SCENES / "light_switch.toml").read_text()
    text = text.replace('arm = "right"\n', "").replace('robot = "../robots/', f'robot = "{ROBOTS}/').replace(
        '"assets/', f'"{SCENES}/assets/')
    (tmp_path / "no_arm.toml").write_text(text)
    cfg = load_robot_config("bw_humanoid")
    assert next(iter(cfg.robot.arms)) == "left"
    assert main(["plan", str(tmp_path / "no_arm.toml"), "--out", str(tmp_path / "p.npz"), "--quiet"]) == 0
    assert "press with the right arm planned" in capsys.readouterr().out
    motion = _motion_of_plan_file(load_plan(tmp_path / "p.npz"), cfg)
    assert motion.scene is not None and motion.arm == "right"


def test_where_to_stand_comes_from_the_examples_reach() -> None:
    """The ring of placements tried is measured on the database: a press stands where strokes at the target's height
    end; a point at something high stands back, as far as the examples' steepest ray needs."""
    from blendwalk.config import load_robot_config
    from blendwalk.databases import load_action_database
    from planner.whole_body import STANCE_HEIGHT_BAND_M, STANCE_SLACK_M, STAND_DROP_M, stance_from_coverage

    robot = load_robot_config("bw_humanoid").robot
    base_z = robot.base_height_m - STAND_DROP_M
    press = load_action_database(robot, "press", "right")
    for z in (0.30, 0.45):
        lo, hi = stance_from_coverage(robot, press, np.array([1.0, 0.0, z]), base_z)
        at_height = np.abs(press.reached_m[:, 2] + base_z - z) <= STANCE_HEIGHT_BAND_M
        d = np.hypot(*press.reached_m[at_height, :2].T)
        bounds = planner.action_spec("press").stance_m  # the measured ring, within the file's bounds
        assert at_height.sum() >= 4 and np.isclose(lo, max(d.min() - STANCE_SLACK_M, bounds[0]))
        assert np.isclose(hi, min(d.max() + STANCE_SLACK_M, bounds[1])) and lo > bounds[0]
    point = load_action_database(robot, "point", "right")
    shoulder = robot.tree.fk(robot.home())[robot.shoulder_centre_link("right"), :3, 3]
    rel = point.reached_m - shoulder
    steepest = np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1])).max()
    near = [stance_from_coverage(robot, point, np.array([1.0, 0.0, z]), base_z)[0] for z in (1.0, 2.0, 3.0)]
    assert near[0] < near[1] < near[2]
    # from the ring's near edge, the ray to the target leaves the shoulder no steeper than the steepest example
    h = 3.0 - base_z - shoulder[2]
    assert np.degrees(np.arctan2(h, near[2] - shoulder[0])) <= np.degrees(steepest) + 1e-9
    at_shoulder = stance_from_coverage(robot, point, np.array([1.0, 0.0, 0.6]), base_z)
    assert np.allclose(at_shoulder, planner.action_spec("point").stance_m)  # near shoulder height: the file's ring


@pytest.mark.parametrize("action", ["press", "reach"])
def test_a_robot_on_a_stand_acts_at_95_percent_of_its_arms_reach(action: str) -> None:
    """Issue 15 item 3: bw_upper, which cannot walk closer, presses a switch (reaches a spot) on a wall 95 % of its
    arm's reach ahead of its shoulder (a press aims 3 mm deeper; before the examples reached 97 % of the arm, 90 %)."""
    from blendwalk.action import plan_scene_action
    from blendwalk.config import load_robot_config

    robot = load_robot_config("bw_upper").robot
    base = robot.base_pose(0.0, 0.0, 0.0)
    shoulder = planner.transform_points(base, robot.tree.fk(robot.home())[robot.shoulder_centre_link("right"), :3, 3]
                                        [None])[0]
    reach_m = 0.2150  # the fingertip's farthest from the shoulder over postures within the limits (BENCHMARKS.md)
    target = shoulder + np.array([0.95 * reach_m, 0.0, 0.0])
    wall = planner.BoxObstacle("wall", planner.make_transform(target + np.array([0.011, 0.0, 0.0])),
                               size_m=np.array([0.02, 0.6, 0.6]))
    scene = planner.Scene("arms_length", (wall,), planner.Target(action, target, None, "right"),
                          planner.Placement(0.0, 0.0, 0.0))
    placed = plan_scene_action(scene, robot, seed=0)
    assert placed is not None and placed.plan.success, None if placed is None else placed.plan.reason
    plan = placed.plan
    tip = planner.transform_points(base, robot.tree.fk(plan.q[plan.stroke_index])[robot.arm("right").end_effector_link,
                                                                                  :3, 3][None])[0]
    # the hand at the switch (a press aims its contact depth past it, into the wall)
    aim = target + planner.action_spec(action).contact_depth_m * np.array([1.0, 0.0, 0.0])
    assert np.linalg.norm(tip - aim) <= planner.action_spec(action).tolerance_m + 1e-9
    # beyond the arm it fails at once, saying by how much
    far = replace(scene, target=replace(scene.target, position_in_world_m=shoulder + np.array([1.05 * reach_m, 0, 0])))
    placed = plan_scene_action(far, robot, seed=0)
    assert placed is not None and not placed.plan.success
    assert f"beyond the farthest of its {action} strokes" in placed.plan.reason, placed.plan.reason
    assert "the robot cannot walk" in placed.plan.reason and placed.whole_body.placements_tried == 0


def _stand_point_scene(tmp_path: Path, azimuth_deg: float) -> planner.Scene:
    """bw_upper (on a stand: it cannot turn) points at a spot 1.5 m away, ``azimuth_deg`` to its right; no arm named."""
    from tests.conftest import ROBOTS

    az = np.radians(azimuth_deg)
    path = tmp_path / f"point_{azimuth_deg:.0f}.toml"
    path.write_text(f'[scene]\nname = "side_point"\ndescription = "point to the side from a stand"\n'
                    f'robot = "{ROBOTS}/bw_upper.toml"\n\n[start]\nxy_m = [0.0, 0.0]\nyaw_deg = 0.0\n\n'
                    f'[target]\naction = "point"\nposition_m = [{1.5 * np.cos(az):.4f}, {-1.5 * np.sin(az):.4f}, 0.4]\n',
                    encoding="utf-8")
    return planner.load_scene(path)


def test_a_robot_on_a_stand_points_ninety_degrees_to_its_side_and_says_why_it_cannot_point_behind(
        tmp_path: Path) -> None:
    from blendwalk.action import plan_scene_action
    from blendwalk.config import load_robot_config

    robot = load_robot_config("bw_upper").robot
    side = plan_scene_action(_stand_point_scene(tmp_path, 90.0), robot, seed=0)
    assert side is not None and side.plan.success and side.database.arm == "right", side.plan.reason if side else None
    behind = plan_scene_action(_stand_point_scene(tmp_path, 150.0), robot, seed=0)
    assert behind is not None and not behind.plan.success
    why = behind.plan.reason
    # both arms tried, each failure named, the nearer arm's first, with how far its examples point from the target
    right, left = why.split("; the left arm: ")
    assert right.startswith("the right arm: ") and "inverse blending: out of reach" in right, why
    gap = float(right.split("the nearest example points ")[1].split(" deg")[0])
    assert 50.0 < gap < 70.0, why  # the examples reach 92 deg out; the target is 150 deg out, 13 deg below
    assert "the nearest example points" in left and behind.whole_body.reason == why


def test_a_search_stopped_by_its_expansion_budget_says_so() -> None:
    """OP3's left arm cannot press the elevator button from where its body can stand: the walk search finds
    placements until its expansion budget is spent, and the failure names that budget and the CLI option."""
    from blendwalk.action import plan_scene_action
    from blendwalk.config import load_robot_config
    from planner.whole_body import WholeBodyParams
    from tests.conftest import ROOT

    scene = planner.load_scene(ROOT / "tests" / "data" / "scenes" / "elevator_button.toml")
    left = replace(scene, target=replace(scene.target, arm="left"))
    placed = plan_scene_action(left, load_robot_config("op3").robot, seed=0, params=WholeBodyParams(max_expansions=2000))
    assert placed is not None and not placed.plan.success
    assert "placements the walk search found within its 2000 expansions (the budget, --max-expansions)" in \
        placed.plan.reason, placed.plan.reason
