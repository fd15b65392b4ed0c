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
    assert kinds[:3] == ["phase", "servo_map", "start"] and kinds[-1] == "stop"  # the walk's phase first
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
    assert "0.85 m above the floor; the right arm's press examples reach from 0.3" in why, why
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
