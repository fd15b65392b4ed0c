"""``blendwalk demo``: what exists today, end to end, on the embedded default data."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import planner

from .config import load_robot_config, shipped_scene
from .render import render_scene

__all__ = ["run_demo"]

# How far in front of the target the demo stands the robot (m), until locomotion lands.
_STANDOFF_M = 0.26


def run_demo(out_dir: Path, say: Callable[[str], None]) -> dict[str, object]:
    t0 = time.perf_counter()
    scene = planner.load_scene(shipped_scene("light_switch"))
    cfg = load_robot_config(scene.robot_path or "bw_humanoid")
    robot = cfg.robot
    say(f"scene {scene.name!r}: {len(scene.obstacles)} obstacles, {scene.triangle_count} triangles; "
        f"robot {robot.name!r}: {robot.tree.n_q} joints, {len(cfg.servo_map.servos)} servos, "
        f"{robot.total_mass_kg:.2f} kg")
    target = scene.target.position_in_world_m
    # Stand the robot facing the target, _STANDOFF_M short of it (placeholder for locomotion).
    heading = np.arctan2(target[1] - scene.start.y_m, target[0] - scene.start.x_m)
    x = target[0] - _STANDOFF_M * np.cos(heading)
    y = target[1] - _STANDOFF_M * np.sin(heading)
    base = robot.base_pose(float(x), float(y), float(heading))
    checker = planner.CollisionChecker(robot, scene.obstacles, base)
    q = robot.home()
    fast = float(checker.clearance(q)[0])
    exact = float(checker.exact_clearance(q)[0])
    arm = scene.target.arm or next(iter(robot.arms))
    hand = robot.end_effector_position(q, arm, base)
    say(f"robot placed at x={x:.3f} m, y={y:.3f} m, heading {np.degrees(heading):.1f} deg; rest-pose clearance "
        f"{fast * 1000:.1f} mm (fast), {exact * 1000:.1f} mm (exact); "
        f"{arm} hand {np.linalg.norm(hand - target) * 1000:.0f} mm "
        "from the target")
    picture = render_scene(out_dir / "light_switch_scene.png", robot, q, base, scene,
                           title="light_switch: robot at rest in front of the switch (planner not yet landed)")
    say(f"picture: {picture}")
    say("coming next: action databases and inverse blending (issue 3), the blending-space action planner "
        "(issue 4), locomotion (issue 5), the simulated bus and drivers (issue 6), logs and review (issue 7).")
    return {"picture": str(picture), "clearance_m": fast, "seconds": time.perf_counter() - t0}
