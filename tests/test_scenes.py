"""The three shipped scenes (paper Figs. 1, 8 and 9) load and mean what they say."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import planner
from tests.conftest import ROOT, SCENES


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


def test_demo_runs_and_draws(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "blendwalk", "demo", "--out", str(out)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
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
