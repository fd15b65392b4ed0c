"""``blendwalk demo``: what exists today, end to end, on the embedded default data."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import planner

from .config import load_robot_config, shipped_scene
from .databases import load_action_database
from .render import render_scene

__all__ = ["run_demo"]

# Placements the demo tries, relative to the target: sideways (m, toward the robot's left)
# and how far short of it along the heading (m).
_LATERAL_OFFSETS_M = (0.06, 0.03, 0.09, 0.0, 0.12)
_STANDOFF_DISTANCES_M = (0.12, 0.14, 0.16, 0.18, 0.20, 0.22)


def run_demo(out_dir: Path, say: Callable[[str], None]) -> dict[str, object]:
    t0 = time.perf_counter()
    scene = planner.load_scene(shipped_scene("light_switch"))
    cfg = load_robot_config(scene.robot_path or "bw_humanoid")
    robot = cfg.robot
    say(f"scene {scene.name!r}: {len(scene.obstacles)} obstacles, {scene.triangle_count} triangles; "
        f"robot {robot.name!r}: {robot.tree.n_q} joints, {len(cfg.servo_map.servos)} servos, "
        f"{robot.total_mass_kg:.2f} kg")
    target = scene.target.position_in_world_m
    arm = scene.target.arm or next(iter(robot.arms))
    db = load_action_database(robot, scene.target.action, arm)
    # A stand-in for the locomotion planner (issue 5): try placements facing the target, a little
    # short of it, and keep the first where the rest posture is free and inverse blending succeeds.
    heading = float(np.arctan2(target[1] - scene.start.y_m, target[0] - scene.start.x_m))
    forward = np.array([np.cos(heading), np.sin(heading)])
    left = np.array([-forward[1], forward[0]])
    checker = planner.CollisionChecker(robot, scene.obstacles)
    choice = None
    for lateral_m in _LATERAL_OFFSETS_M:
        for distance_m in _STANDOFF_DISTANCES_M:
            x, y = target[:2] - distance_m * forward + lateral_m * left
            base = robot.base_pose(float(x), float(y), heading)
            if checker.at(base).collides(robot.home()):
                continue
            target_in_root = planner.transform_points(planner.invert_transform(base), target[None])[0]
            result = planner.inverse_blend(db, robot, target_in_root)
            if result.success:
                choice = (float(x), float(y), base, result)
                break
        if choice is not None:
            break
    if choice is None:
        say("no placement in front of the target lets inverse blending reach it; nothing more to show")
        return {"picture": "", "residual_m": float("nan"), "colliding_frames": -1, "seconds": time.perf_counter() - t0}
    x, y, base, result = choice
    say(f"robot placed at x={x:.3f} m, y={y:.3f} m, heading {np.degrees(heading):.1f} deg; inverse blending of the "
        f"{db.n_examples}-example {db.action!r} database: residual {result.residual_m * 1000:.2f} mm")
    checker = checker.at(base)
    motion = db.blend(result.weights)
    colliding = checker.collides_batch(motion[: db.stroke_frame + 1])
    exact = checker.exact_collides(motion[: db.stroke_frame + 1])
    say(f"blended motion M(w) over [t_a, t_g] ({db.stroke_frame + 1} frames): {int(colliding.sum())} frames collide "
        f"(fast checker), {int(exact.sum())} (exact)"
        + ("; the action planner (issue 4) will repair them" if colliding.any() else "; collision-free"))
    eef = robot.arm(arm).end_effector_link
    hand_path = robot.tree.fk_batch(motion, base)[:, eef, :3, 3]
    picture = render_scene(out_dir.resolve() / "light_switch_scene.png", robot, motion[db.stroke_frame], base, scene,
                           hand_path=hand_path,
                           title=f"light_switch: inverse-blended press (residual {result.residual_m * 1000:.1f} mm, "
                                 f"{int(colliding.sum())} colliding frames before planning)")
    say(f"picture: {picture}")
    say("coming next: the blending-space action planner (issue 4), locomotion (issue 5), the simulated bus and "
        "drivers (issue 6), logs and review (issue 7).")
    return {"picture": str(picture), "residual_m": result.residual_m, "colliding_frames": int(colliding.sum()),
            "seconds": time.perf_counter() - t0}
