"""The scene suite: scenes of the kinds a user writes (tests/data/scenes), each with what must come of it on each
legged robot: solved (and then the hand within the action's tolerance, the approach within its tolerance where the
target asks for one, the arm that must act), or a failure whose reason names its cause (never a time limit)."""

from __future__ import annotations

from pathlib import Path

import pytest

import planner
from blendwalk.action import plan_scene_action
from blendwalk.config import load_robot_config

SUITE = Path(__file__).parent / "data" / "scenes"
ROBOTS = ("bw_humanoid", "op3")

# scene -> robot -> expected: "solved", "solved:left" (with that arm), or "fails:<words of the reason>"
EXPECTED: dict[str, dict[str, str]] = {
    "closed_box": dict.fromkeys(ROBOTS, "fails:is enclosed: every straight way out of it"),
    "corridor": dict.fromkeys(ROBOTS, "solved"),
    "doorway_point": dict.fromkeys(ROBOTS, "solved"),
    "elevator_button": dict.fromkeys(ROBOTS, "solved"),
    "facing_away": dict.fromkeys(ROBOTS, "solved"),
    "high_point": dict.fromkeys(ROBOTS, "solved"),  # before session 9: out of reach from every placement (80-87 mm)
    "left_switch": dict.fromkeys(ROBOTS, "solved:left"),
    "low_table_button": dict.fromkeys(ROBOTS, "solved"),  # before session 9, bw_humanoid: 19 mm out of reach
    "lwall_switch": dict.fromkeys(ROBOTS, "solved:right"),
    "pour_vase": dict.fromkeys(ROBOTS, "solved"),  # before session 9, op3: out of reach by 8-9 mm
    "shelf_cubby": dict.fromkeys(ROBOTS, "solved"),
    "side_step_switch": dict.fromkeys(ROBOTS, "solved"),  # before session 12 (no side-steps): no walk reached it
    "start_in_wall": dict.fromkeys(ROBOTS, "fails:stands inside obstacle 'wall': move the start"),
    "table_button_pillar": dict.fromkeys(ROBOTS, "solved"),
    "too_high": dict.fromkeys(ROBOTS, "fails:the target is 0.90 m above the floor; the right arm's press examples "
                                      "reach from"),
}


def test_the_suite_covers_every_scene_file() -> None:
    assert sorted(p.stem for p in SUITE.glob("*.toml")) == sorted(EXPECTED)
    kinds = {o.kind for p in SUITE.glob("*.toml") for o in planner.load_scene(p).obstacles}
    assert kinds >= {"box", "cylinder", "mesh", "pointcloud"}
    actions = {planner.load_scene(p).target.action for p in SUITE.glob("*.toml")}
    assert actions == {"press", "reach", "point", "pour"}


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("scene_name", sorted(EXPECTED))
def test_scene(scene_name: str, robot_name: str) -> None:
    scene = planner.load_scene(SUITE / f"{scene_name}.toml")
    robot = load_robot_config(robot_name).robot
    expected = EXPECTED[scene_name][robot_name]
    placed = plan_scene_action(scene, robot, seed=0)
    assert placed is not None
    plan, wb = placed.plan, placed.whole_body
    if expected.startswith("fails:"):
        assert not plan.success, f"{scene_name} on {robot_name} was expected to fail"
        assert expected.removeprefix("fails:") in plan.reason, plan.reason
        assert "time limit" not in plan.reason
        return
    assert plan.success, plan.reason
    spec = planner.action_spec(scene.target.action)
    if not spec.points:
        assert plan.residual_m <= spec.tolerance_m
    if ":" in expected:
        assert placed.database.arm == expected.split(":")[1]
    if scene.target.approach_in_world is not None:
        assert spec.approach_tolerance_deg is not None
        assert wb.approach_error_deg is not None and wb.approach_error_deg <= spec.approach_tolerance_deg
    else:
        assert wb.approach_error_deg is None
    if robot.legged:
        assert len(wb.footsteps) > 2  # every suite scene starts away from its target


def test_a_start_facing_away_turns_on_the_spot_first() -> None:
    import numpy as np

    scene = planner.load_scene(SUITE / "facing_away.toml")
    placed = plan_scene_action(scene, load_robot_config("bw_humanoid").robot, seed=0)
    assert placed is not None and placed.plan.success, placed.plan.reason if placed else ""
    steps = placed.whole_body.footsteps
    start = np.array([scene.start.x_m, scene.start.y_m])
    # within its first ten steps the robot turns at least 100 degrees, its feet within 12 cm of where it stood
    turned = abs(float(np.unwrap([s.yaw_rad for s in steps[:12]])[-1]) - scene.start.yaw_rad)
    assert turned >= np.radians(100.0), np.degrees(turned)
    assert max(float(np.hypot(s.x_m - start[0], s.y_m - start[1])) for s in steps[:12]) <= 0.12
    # the turn-on-the-spot clips are in the motion graph, with transitions in and out of them
    _assert_in_the_graph_with_transitions("walk_pivot")


def _assert_in_the_graph_with_transitions(clip_prefix: str) -> None:
    """The clips ``<prefix>_left`` and ``<prefix>_right`` have segments in the motion graph's strongly connected
    part, with transitions from and to other clips."""
    from blendwalk.locomotion import cached_graph

    graph = cached_graph()
    names = [c.name for c in graph.clips]
    for side in ("left", "right"):
        clip = names.index(f"{clip_prefix}_{side}")
        kept = [i for i in graph.kept.tolist() if graph.segments[i].clip == clip]
        assert kept
        ins = [t for t in graph.kept_transitions() if t.target in kept and graph.segments[t.source].clip != clip]
        outs = [t for t in graph.kept_transitions() if t.source in kept and graph.segments[t.target].clip != clip]
        assert ins and outs


def test_a_wall_just_ahead_is_side_stepped_along() -> None:
    """The switch is on the wall right in front of the robot, 25 cm to its left: the robot side-steps (feet out and
    in, no step forward or round) instead of walking, which the wall leaves no room for."""
    import itertools

    import numpy as np

    from planner.locomotion.footsteps import relative_step

    scene = planner.load_scene(SUITE / "side_step_switch.toml")
    robot = load_robot_config("bw_humanoid").robot
    placed = plan_scene_action(scene, robot, seed=0)
    assert placed is not None and placed.plan.success, placed.plan.reason if placed else ""
    steps = placed.whole_body.footsteps
    rel = [relative_step(a, b) for a, b in itertools.pairwise(steps)]
    limits = robot.steps
    wide = limits.max_width_m - 0.15 * (limits.max_width_m - limits.min_width_m)
    side_steps = [r for r in rel if abs(r[0]) < 0.01 and r[1] > wide]
    assert len(side_steps) >= 2, np.round(rel, 3)
    end = 0.5 * (steps[-1].xy + steps[-2].xy)
    assert end[1] > 0.1 and abs(end[0]) < 0.1  # it went left, along the wall
    assert abs(float(np.degrees(steps[-1].yaw_rad))) < 15.0  # still facing the wall
    _assert_in_the_graph_with_transitions("walk_side")
    # the search tells side-steps by their paths (it walks them only near where the robot may stand)
    from blendwalk.locomotion import walking_for
    from planner.locomotion.astar import sideways_segments

    walking = walking_for(robot)
    assert walking is not None
    names = {walking.graph.clips[walking.graph.segments[i].clip].name for i in sideways_segments(walking.paths)}
    assert names == {"walk_side_left", "walk_side_right"}
