"""``blendwalk demo``: plan the light-switch press, dry-run it on the simulated bus with the robot's body behind it
(the physics twin), log it, draw it, and say what the body did."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import planner
from planner.whole_body import warm_up_action_kernels, warm_up_collision_kernels

from . import precompile
from .action import plan_scene_action
from .config import CONFIG_DIR, load_robot_config, shipped_scene
from .databases import load_action_database
from .dryrun import dry_run_plan
from .errors import UserError
from .limits import joint_drive
from .locomotion import walking_for
from .physics import PlannedMotion, format_verdict
from .planfile import gait_summary, plan_file_of, save_plan
from .render import render_plan_problem, render_scene, render_whole_body
from .video import render_twin_video

__all__ = ["run_demo"]


def robot_toml_default() -> Path:
    return CONFIG_DIR / "robots" / "bw_humanoid.toml"


def run_demo(out_dir: Path, say: Callable[[str], None], walks: Path | None = None,
             walk_threshold: float | None = None) -> dict[str, object]:
    """The demo; ``walks`` a folder of your own walking clips for the motion graph (see ``plan --walks``)."""
    t0 = time.perf_counter()
    out_dir = out_dir.resolve()
    scene = planner.load_scene(shipped_scene("light_switch"))
    cfg = load_robot_config(scene.robot_path or "bw_humanoid")
    robot = cfg.robot
    say(f"scene {scene.name!r}: {len(scene.obstacles)} obstacles, {scene.triangle_count} triangles; "
        f"robot {robot.name!r}: {robot.tree.n_q} joints, {len(cfg.servo_map.servos)} servos, "
        f"{robot.total_mass_kg:.2f} kg")
    arm = scene.target.arm or next(iter(robot.arms))
    # a first run compiles the kernels (about 35 s here): the action planner's in a second process meanwhile
    child = precompile.start(Path(cfg.robot.source or robot_toml_default()), scene.target.action, arm)
    if child is not None:
        say("first run: compiling the planner's kernels (numba caches them for the next runs)")
        walking_for(robot)
        warm_up_collision_kernels(robot, planner.CollisionChecker(robot, scene.obstacles, self_collision=False))
        warm_up_action_kernels(robot, load_action_database(robot, scene.target.action, arm), search=False)
        child.wait()
    if walks is not None:
        from .locomotion import DEFAULT_THRESHOLD, cached_graph, dropped_clips

        graph = cached_graph(walks, None, threshold=walk_threshold or DEFAULT_THRESHOLD)  # conventions recognised
        dropped = dropped_clips(graph)
        say(f"walking set {walks}: {len(graph.clips) - len(dropped)} of {len(graph.clips)} clips in the motion graph"
            + ("; dropped " + "; ".join(dropped) if dropped else ""))
        placed = plan_scene_action(scene, robot, seed=0, drive=joint_drive(cfg), walks=walks,
                                   walk_threshold=walk_threshold or DEFAULT_THRESHOLD)
    else:
        placed = plan_scene_action(scene, robot, seed=0, drive=joint_drive(cfg))
    if placed is None or not placed.plan.success:
        reason = "no free placement" if placed is None else placed.plan.reason
        raise UserError(f"the demo could not plan the press: {reason}")
    plan = placed.plan
    wb = placed.whole_body
    say(f"walk: {max(len(wb.footsteps) - 2, 0)} steps within the step limits ({wb.handover_t_s:.1f} s, "
        f"{int(wb.stats.get('expansions', 0))} motion-graph expansions) to x={placed.placement.x_m:.3f} m, "
        f"y={placed.placement.y_m:.3f} m, heading {np.degrees(placed.placement.yaw_rad):.1f} deg "
        f"({placed.tried} placements handed to the action planner, {wb.stats.get('ms_total', 0.0):.0f} ms); "
        f"inverse blending of the {placed.database.n_examples}-example press database: "
        f"residual {plan.residual_m * 1000:.2f} mm; the blended motion collided in "
        f"{int(plan.initial_collisions.sum())} of {len(plan.initial_collisions)} samples; the planner repaired it "
        f"in {plan.stats.expansions} expansions, {plan.stats.ms_total:.1f} ms")
    eef = robot.arm(placed.database.arm).end_effector_link
    hand = robot.tree.fk_batch(plan.q[: plan.stroke_index + 1], placed.base_pose)[:, eef, :3, 3]
    views = render_scene(out_dir / "light_switch_views.png", robot, plan.q[plan.stroke_index], placed.base_pose,
                         scene, hand_path=hand, title="light_switch: the planned press at the stroke")
    search = render_plan_problem(out_dir / "light_switch_search.png", robot, placed.base_pose, scene, plan,
                                 placed.database)
    robot_path = str(Path(cfg.robot.source or robot_toml_default()).resolve())
    pf = plan_file_of(robot_path, str(Path(shipped_scene("light_switch")).resolve()), robot.joint_names, placed,
                      {"scene": scene.name, "robot": robot.name, "action": scene.target.action,
                       "placement": [placed.placement.x_m, placed.placement.y_m, placed.placement.yaw_rad]})
    plan_path = save_plan(out_dir / "light_switch.npz", pf)
    walk_png = render_whole_body(out_dir / "light_switch_walk.png", robot, scene, pf)
    log_path = out_dir / "light_switch_dryrun.mcap"
    motion = PlannedMotion(robot, scene, wb.t_s, wb.q, wb.root_in_world, wb.handover_t_s)
    result, verdict = dry_run_plan(cfg, motion, pf.footsteps, log_path, {
        "scene": scene.name, "robot": robot.name, "action": scene.target.action,
        "placement": [placed.placement.x_m, placed.placement.y_m, placed.placement.yaw_rad],
        "residual_mm": plan.residual_m * 1e3, "expansions": plan.stats.expansions,
        "gait": gait_summary(wb)}, name="demo")
    rep = result.report
    say(f"dry run on the simulated bus ({len(cfg.servo_map.servos)} servos, protocol {cfg.servo_map.bus.protocol}) "
        f"with the robot's body behind it (the physics twin): "
        f"{rep.cycles} cycles at 100 Hz, {'completed' if rep.completed else 'stopped: ' + rep.stopped_reason}, "
        f"re-timed x{result.scaling.stretch:.2f} for the servo limits, {result.limit_violations} limit violations, "
        f"torque {rep.torque_on_exit} at the end")
    assert verdict is not None and result.twin is not None
    say(format_verdict(verdict))
    completed = result.run.completed if result.run is not None else rep.completed
    if not verdict.ok or not completed or result.limit_violations:
        say("FAILED: a robot would not carry this plan out (see above); the pictures and the log show what happened.")
    video, _ = render_twin_video(out_dir / "light_switch_body.gif", result.twin, motion, pf.footsteps)
    say(f"pictures: {walk_png}\n          {views}\n          {search}\n          {video}  (the body's run)")
    say(f"plan: {plan_path}  (blendwalk render {plan_path} draws it again, with an animation)")
    say(f"log: {log_path}")
    say(f"review it: blendwalk review {log_path}")
    return {"views": str(views), "search": str(search), "walk": str(walk_png), "log": str(log_path),
            "plan": str(plan_path), "video": str(video), "verdict": verdict.as_dict(),
            "residual_m": plan.residual_m, "seconds": time.perf_counter() - t0, "violations": result.limit_violations,
            "ok": bool(verdict.ok and completed and result.limit_violations == 0)}
