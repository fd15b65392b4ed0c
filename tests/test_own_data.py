"""Your own motion data: a long real recording cut into examples (`blendwalk segment`), their stroke frames read
from the index, a database built from them and a scene planned with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blendwalk.cli import main
from blendwalk.config import CONFIG_DIR, load_robot_config
from blendwalk.databases import load_action_database, read_stroke_index

MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap" / "cmu_amc2bvh"


def test_a_long_recording_is_segmented_into_a_database_that_plans(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    clips = tmp_path / "clips"
    out = clips / "point"
    assert main(["segment", str(MOCAP / "14_24.bvh"), "--action", "point", "--arm", "right", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    written = sorted(out.glob("*.bvh"))
    assert len(written) >= 6 and "point gestures of the right arm" in table  # directing traffic, waving, pointing
    strokes = read_stroke_index(out)
    assert set(strokes) == {p.stem for p in written}
    robot = load_robot_config("bw_upper").robot
    db = load_action_database(robot, "point", "right", folder=clips, cache_dir=None)
    # one gesture is left out: there the arm swaps between its IK branches (14_24 jumps at frame 1424, the upper
    # arm's twist at its limit), and an example that jumps would make every blend of it jump
    assert db.n_examples + len(db.left_out) == len(written) and len(db.left_out) == 1
    # the database takes its strokes from the index: a person moving one there moves what that example reaches
    index = out / "index.csv"
    lines = index.read_text(encoding="utf-8").splitlines()
    name, stroke, *rest = (p.strip() for p in lines[1].split(","))
    lines[1] = ", ".join([name, str(max(1, int(stroke) // 2)), *rest])
    index.write_text("\n".join(lines) + "\n", encoding="utf-8")
    moved = load_action_database(robot, "point", "right", folder=clips, cache_dir=None)
    assert np.linalg.norm(moved.reached_m[0] - db.reached_m[0]) > 0.01
    # a scene whose target lies along what two neighbouring gestures point at: planned with these examples
    eef = robot.arm("right").end_effector_link
    near = moved.nearest(moved.reached_m[1], 2)
    w = np.zeros(moved.n_examples)
    w[near] = 0.5
    hand = robot.tree.fk(w @ moved.stroke_postures)[eef, :3, 3]
    shoulder = robot.tree.fk(robot.home())[robot.shoulder_centre_link("right"), :3, 3]
    target = shoulder + 2.5 * (hand - shoulder)
    scene = tmp_path / "point_at_it.toml"
    scene.write_text(f'[scene]\nname = "point_at_it"\ndescription = "where the recorded gestures point"\n'
                     f'robot = "{CONFIG_DIR / "robots" / "bw_upper.toml"}"\n\n[start]\nxy_m = [0.0, 0.0]\n'
                     f'yaw_deg = 0.0\n\n[target]\naction = "point"\narm = "right"\n'
                     f'position_m = [{target[0]:.4f}, {target[1]:.4f}, {target[2]:.4f}]\n', encoding="utf-8")
    assert main(["plan", str(scene), "--clips", str(clips), "--out", str(tmp_path / "p.npz"), "--quiet"]) == 0
    assert "point with the right arm planned" in capsys.readouterr().out


def test_segment_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def refused(*argv: str) -> str:
        assert main(list(argv)) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        return err[0]

    clip = str(MOCAP / "14_24.bvh")
    assert "unknown action 'wave'" in refused("segment", clip, "--action", "wave", "--out", str(tmp_path))
    assert "no arm 'middle'" in refused("segment", clip, "--action", "point", "--arm", "middle", "--out",
                                        str(tmp_path))
    assert "no gesture" in refused("segment", str(MOCAP / "16_12.bvh"), "--action", "point", "--prominence", "1.9",
                                   "--out", str(tmp_path))
    assert "no such file" in refused("segment", str(tmp_path / "x.bvh"), "--action", "point", "--out", str(tmp_path))


def test_real_walks_as_the_walking_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    from blendwalk.locomotion import WALK_RATE_HZ, cached_graph, dropped_clips

    walks = tmp_path / "walks"
    walks.mkdir()
    for clip in sorted(MOCAP.glob("16_*.bvh")):  # one actor's walks, turns and veers at 120 fps
        shutil.copy(clip, walks / clip.name)
    graph = cached_graph(walks, threshold=0.03, cache_dir=None)
    assert all(abs(c.frame_time_s * WALK_RATE_HZ - 1.0) < 1e-6 for c in graph.clips)  # resampled to one rate
    assert len(graph.kept) > 20 and len(dropped_clips(graph)) < len(graph.clips) // 2
    plan = tmp_path / "ls.npz"
    assert main(["plan", "light_switch", "--walks", str(walks), "--walk-threshold", "0.03", "--out", str(plan),
                 "--time-limit", "30"]) == 0
    captured = capsys.readouterr()
    assert "of 10 clips in the motion graph" in captured.err
    assert "press with the right arm planned after" in captured.out and plan.is_file()


CMU_TO = {  # the same skeleton in other conventions' names (the joints the maps name)
    "daz": {"LeftUpLeg": "lThigh", "LeftLeg": "lShin", "LeftFoot": "lFoot", "RightUpLeg": "rThigh",
            "RightLeg": "rShin", "RightFoot": "rFoot", "LeftArm": "lShldr", "LeftForeArm": "lForeArm",
            "LeftHand": "lHand", "RightArm": "rShldr", "RightForeArm": "rForeArm", "RightHand": "rHand",
            "Hips": "hip"},
    "mixamo": {},  # every joint gets the prefix
    "cmu_asf": {"LeftUpLeg": "lfemur", "LeftLeg": "ltibia", "LeftFoot": "lfoot", "RightUpLeg": "rfemur",
                "RightLeg": "rtibia", "RightFoot": "rfoot", "LeftArm": "lhumerus", "LeftForeArm": "lradius",
                "LeftHand": "lwrist", "RightArm": "rhumerus", "RightForeArm": "rradius", "RightHand": "rwrist",
                "Hips": "root"},
}


@pytest.mark.parametrize("convention", sorted(CMU_TO))
def test_a_clip_s_convention_is_recognised_without_a_map(convention: str, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    import json
    import re

    text = (MOCAP / "16_12.bvh").read_text(encoding="utf-8")
    names = CMU_TO[convention]

    def rename(m: re.Match[str]) -> str:
        name = m.group(2)
        new = f"mixamorig:{name}" if convention == "mixamo" else names.get(name, name)
        return f"{m.group(1)} {new}"

    clip = tmp_path / f"walk_{convention}.bvh"
    clip.write_text(re.sub(r"^(\s*(?:ROOT|JOINT))\s+(\S+)", rename, text, flags=re.MULTILINE), encoding="utf-8")
    assert main(["retarget", str(clip), "--robot", "bw_upper", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)[clip.name]
    assert row["map"] == convention and row["up_axis"] == "y"
    assert row["right_arm_mean_mm"] < 5.0


def test_a_skeleton_no_map_fits_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (MOCAP / "16_12.bvh").read_text(encoding="utf-8").replace("LeftForeArm", "LeftForeArm_L")
    clip = tmp_path / "odd.bvh"
    clip.write_text(text, encoding="utf-8")
    assert main(["retarget", str(clip), "--robot", "bw_upper"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no shipped skeleton map fits it" in err[0] and "'cmu'" in err[0], err
    assert "LeftForeArm_L" in err[0] and str(clip) in err[0]  # the file and its closest joint name


@pytest.fixture()
def forget_wave():  # type: ignore[no-untyped-def]
    """The registry of actions is the process's: leave it as it was for the other tests."""
    import planner

    yield
    planner.unregister_action("wave")


def test_a_new_action_defined_in_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        forget_wave) -> None:  # type: ignore[no-untyped-def]
    clips = tmp_path / "clips"
    (clips / "wave").mkdir(parents=True)
    (clips / "wave" / "action.toml").write_text(
        '[action]\nname = "wave"\ntarget = "position"\ntolerance_m = 0.005\ncontact = false\nstance_m = [0.2, 0.6]\n',
        encoding="utf-8")
    assert main(["segment", str(MOCAP / "14_24.bvh"), "--action", "wave", "--out", str(clips / "wave")]) == 0
    assert main(["database", "wave", "--clips", str(clips), "--robot", "bw_upper"]) == 0
    out = capsys.readouterr().out
    assert "wave database for bw_upper (right arm): 10 examples" in out
    assert "1 clip left out: retargeted onto bw_upper, some joint turns faster than 50 rad/s" in out, out
    import planner

    assert planner.action_spec("wave").stance_m == (0.2, 0.6)
    (clips / "wave" / "action.toml").write_text(
        '[action]\nname = "wave"\ntarget = "position"\ntolerance_m = 0.005\nstance_m = [0.2, 0.6]\narms = ["left"]\n',
        encoding="utf-8")
    assert main(["database", "wave", "--clips", str(clips), "--robot", "bw_upper"]) == 2  # the right arm: not its
    assert "defined for the left arm only" in capsys.readouterr().err
    (clips / "wave" / "action.toml").write_text('[action]\nname = "wave"\ntarget = "sideways"\ntolerance_m = 0.005\n'
                                                'stance_m = [0.2, 0.6]\n', encoding="utf-8")
    assert main(["database", "wave", "--clips", str(clips), "--robot", "bw_upper"]) == 2
    err = capsys.readouterr().err
    assert "action.toml" in err and "action.target" in err and "direction" in err, err
    # an action that does not touch its target has no contact depth to aim past it
    (clips / "wave" / "action.toml").write_text('[action]\nname = "wave"\ntarget = "position"\ntolerance_m = 0.005\n'
                                                'stance_m = [0.2, 0.6]\ncontact_depth_m = 0.005\n', encoding="utf-8")
    assert main(["database", "wave", "--clips", str(clips), "--robot", "bw_upper"]) == 2
    err = capsys.readouterr().err
    assert "action.contact_depth_m" in err and "contact = true" in err, err


def test_the_views_of_a_point_draw_a_ray_through_the_target(tmp_path: Path) -> None:
    import planner
    from blendwalk.action import plan_scene_action
    from blendwalk.config import shipped_scene
    from blendwalk.render import pointing_ray, render_scene

    scene = planner.load_scene(shipped_scene("point_over"))
    robot = load_robot_config("bw_humanoid").robot
    placed = plan_scene_action(scene, robot)
    assert placed is not None and placed.plan.success, placed.plan.reason if placed else None
    q = placed.plan.q[placed.plan.stroke_index]
    ray = pointing_ray(robot, q, placed.base_pose, placed.database.arm, scene.target.position_in_world_m)
    d = ray[1] - ray[0]
    miss = np.linalg.norm(np.cross(d, scene.target.position_in_world_m - ray[0])) / np.linalg.norm(d)
    assert miss < 0.01  # the drawn ray passes the target (the plan points at it)
    png = render_scene(tmp_path / "v.png", robot, q, placed.base_pose, scene, arm=placed.database.arm)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_action_picture_of_a_failure_draws_the_robot_the_target_and_the_reason(tmp_path: Path,
                                                                              capsys: pytest.CaptureFixture[str]
                                                                              ) -> None:
    scene = tmp_path / "too_high.toml"
    scene.write_text(f'[scene]\nname = "too_high"\ndescription = "a switch at 0.85 m"\n'
                     f'robot = "{CONFIG_DIR / "robots" / "bw_humanoid.toml"}"\n[start]\nxy_m = [0.0, 0.0]\n'
                     'yaw_deg = 0.0\n[target]\naction = "press"\nposition_m = [1.2, 0.0, 0.85]\narm = "right"\n',
                     encoding="utf-8")
    png = tmp_path / "fail.png"
    assert main(["action", str(scene), "--png", str(png)]) == 1
    assert "examples reach from" in capsys.readouterr().out  # the reason, as the picture's title shows it
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
