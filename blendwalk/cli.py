"""The ``blendwalk`` command line."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .cli_data import add_data_commands
from .cli_robot import add_robot_commands
from .errors import USER_ERRORS, UserError

__all__ = ["build_parser", "main"]

EXIT_USER_ERROR = 2
# `retarget` counts the frames at which an arm joint turns faster than this from the frame before: ten times what the
# shipped servos do (4.8 rad/s, configs/robots/*.urdf), and rare in everyday human motion. The same figure as
# planner.MAX_EXAMPLE_JOINT_SPEED_RAD_S, above which a database leaves a clip out (kept here so that --help need not
# import the planner; a test checks that they agree)
ARM_JUMP_RAD_S = 50.0


def _say(quiet: bool) -> Callable[[str], None]:
    def say(text: str) -> None:
        if not quiet:
            print(text, flush=True)
    return say


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    if args.walks is not None and not Path(args.walks).is_dir():
        raise UserError(f"--walks {args.walks}: no such folder (it holds walking clips, *.bvh)")
    if args.walk_threshold is not None and not 0.0 < args.walk_threshold <= MAX_WALK_THRESHOLD:
        raise UserError(f"--walk-threshold: expected a value in (0, {MAX_WALK_THRESHOLD}], got {args.walk_threshold}")
    done = run_demo(Path(args.out), _say(args.quiet), Path(args.walks) if args.walks else None, args.walk_threshold)
    return 0 if done["ok"] else 1  # the body fell, touched what it should not, or the run did not complete


def cmd_check(args: argparse.Namespace) -> int:
    import planner

    from .config import load_robot_config, shipped_scene

    failed = False
    for item in args.files:
        path = Path(item)
        kind = args.kind
        if kind == "auto":
            kind = "scene" if "scenes" in path.parts or (not path.exists() and item in ("light_switch", "point_over",
                                                                                      "pour_table")) else "robot"
            if path.exists():
                text = path.read_text(encoding="utf-8", errors="replace")
                kind = "robot" if "[robot]" in text else "scene"
        if kind == "robot":
            cfg = load_robot_config(item)
            r = cfg.robot
            print(f"{item}: robot {r.name!r}, {r.tree.n_q} joints, {len(r.capsules)} capsules, arms "
                  f"{', '.join(f'{n} ({len(a.joint_names)} DOF)' for n, a in r.arms.items())}, "
                  f"{'legged' if r.legged else 'no legs'}, {len(cfg.servo_map.servos)} servos on "
                  f"{cfg.servo_map.bus.port} @ {cfg.servo_map.bus.baud_rate} baud, {r.total_mass_kg:.2f} kg: OK")
            _print_limits(cfg)
            if args.port:
                differences = _bus_differences(args.port, cfg.servo_map)
                for line in differences:
                    print(f"  bus: {line}")
                if differences:
                    print(f"{item}: the servos on {args.port} differ from the servo map in {len(differences)} "
                          "way(s)")
                    failed = True
                else:
                    print(f"{item}: the {len(cfg.servo_map.servos)} servos on {args.port} match the servo map")
        else:
            s = planner.load_scene(shipped_scene(item))
            if s.robot_path is not None:  # what the planner would find before searching: say it now
                robot = load_robot_config(s.robot_path).robot
                t = s.target
                body = planner.CollisionChecker(robot, s.obstacles, self_collision=False)
                for field, why in planner.scene_conflicts(robot, body, t.position_in_world_m, t.action,
                                                          (s.start.x_m, s.start.y_m, s.start.yaw_rad)):
                    raise planner.ConfigError(s.source, field, "a scene the robot can act in", why)
            print(f"{item}: scene {s.name!r}, action {s.target.action!r}, {len(s.obstacles)} obstacles "
                  f"({s.triangle_count} triangles): OK")
    return 1 if failed else 0


def _bus_differences(port: str, servo_map: Any) -> list[str]:
    from drivers import DynamixelBus, latency_warning

    from .bus_check import bus_differences

    warning = latency_warning(port)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)

    def open_at(baud: int) -> DynamixelBus:
        return DynamixelBus(port, servo_map.bus.protocol, baud).open()

    with DynamixelBus(port, servo_map.bus.protocol, servo_map.bus.baud_rate,
                      models={s.id: s.model.name for s in servo_map.servos}) as bus:
        return bus_differences(bus, servo_map, open_at)


def _print_limits(cfg: Any) -> None:
    """The servos' limits and where they come from (blendwalk.limits)."""
    from .limits import DUTY_SHARE, derived_limits, velocity_limit_source

    rows = derived_limits(cfg)
    print(f"  limits: a plan uses {DUTY_SHARE:g} of each motor's duty; the servo map's velocity bound is "
          f"{velocity_limit_source(rows[0].model)}")
    print(f"  {'joint':<13}{'model':<12}{'map rad/s':>10}{'holds N.m':>10}{'at load rad/s':>14}{'accel rad/s2':>13}")
    for d in rows:
        spec = cfg.servo_map.by_joint(d.joint)
        above = spec.max_velocity_rad_s > d.max_velocity_rad_s + 1e-3
        flag = "  (the map allows more than the derived bound)" if above else ""
        print(f"  {d.joint:<13}{d.model:<12}{spec.max_velocity_rad_s:>10.2f}{d.holding_torque_nm:>10.2f}"
              f"{d.velocity_at_load_rad_s:>14.2f}{d.acceleration_at_load_rad_s2:>13.0f}{flag}")


def _progress(quiet: bool, label: str) -> Callable[[int, int], None]:
    from .progress import progress_bar

    return progress_bar(label, quiet)


def cmd_examples(args: argparse.Namespace) -> int:
    from .databases import ACTIONS_DIR
    from .examples import ACTION_FAMILIES, write_action_clips
    from .walking import write_walking_clips

    out = Path(args.out) if args.out else ACTIONS_DIR
    say = _say(args.quiet)
    families = (*ACTION_FAMILIES, "walk")
    actions = args.actions or list(families)
    for action in actions:
        if action not in families:
            raise UserError(f"unknown clip family {action!r}; choose from {', '.join(families)}")
        if action == "walk":
            paths = write_walking_clips(out, args.seed, _progress(args.quiet, "walk  "))
        else:
            paths = write_action_clips(out, action, args.seed, _progress(args.quiet, f"{action:<6}"))
        say(f"{action}: {len(paths)} clips in {out / action}")
    return 0


def cmd_database(args: argparse.Namespace) -> int:
    import numpy as np

    import planner

    from .config import load_robot_config
    from .databases import DEFAULT_SKELETON_MAP, load_action_database
    from .render import render_database

    robot = load_robot_config(args.robot).robot
    db = load_action_database(robot, args.action, args.arm, Path(args.clips) if args.clips else None,
                              skeleton_map=Path(args.map) if args.map else (None if args.clips else
                                                                            DEFAULT_SKELETON_MAP),
                              progress=_progress(args.quiet, "retarget"))
    say = _say(args.quiet)
    say(f"{db.action} database for {robot.name} ({db.arm} arm): {db.n_examples} examples, {db.n_frames} frames, "
        f"stroke at frame {db.stroke_frame}")
    if db.left_out:
        n_out = len(db.left_out)
        say(f"{n_out} clip{'s' if n_out > 1 else ''} left out: retargeted onto {robot.name}, some joint turns faster than "
            f"{planner.MAX_EXAMPLE_JOINT_SPEED_RAD_S:g} rad/s between two frames (the arm swapping between its "
            "inverse-kinematics branches where its joint limits leave no other way; `blendwalk retarget` shows "
            f"where): {', '.join(db.left_out)}")
    if args.png:
        # a target inside the examples' reach: the hand of an even blend of one example and its 3 neighbours
        near = db.nearest(db.reached_m[db.n_examples // 2], 4)
        even = np.zeros(db.n_examples)
        even[near] = 1.0 / len(near)
        centre = robot.tree.fk(even @ db.stroke_postures)[robot.arm(db.arm).end_effector_link, :3, 3]
        result = planner.inverse_blend(db, robot, centre)
        q = result.weights @ db.stroke_postures
        png = render_database(Path(args.png), robot, db, highlight=[int(i) for i in result.used], target=centre,
                              blended_q=q)
        say(f"inverse blending to {np.round(centre, 3).tolist()} m (root frame): residual "
            f"{result.residual_m * 1000:.2f} mm; picture: {png}")
    return 0


def cmd_retarget(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from retarget import read_bvh, retarget_arms
    from retarget.human_to_robot import fit_skeleton, retarget_legs

    from .config import load_robot_config
    from .skeletons import skeleton_map_for

    robot = load_robot_config(args.robot).robot
    report: dict[str, dict[str, Any]] = {}
    for item in args.files:
        path = Path(item)
        if not path.is_file():
            raise UserError(f"{path}: no such BVH file")
        motion = read_bvh(path)
        smap = skeleton_map_for(motion, Path(args.map) if args.map else None)  # recognised when no --map
        fit = fit_skeleton(motion, smap)
        q, arms = retarget_arms(motion, smap, robot)
        row = {f"{name}_arm_mean_mm": r.mean_deviation_m * 1e3 for name, r in arms.items()}
        row.update({f"{name}_arm_max_mm": float(r.residual_m.max() * 1e3) for name, r in arms.items()})
        jump_rad = ARM_JUMP_RAD_S * motion.frame_time_s
        row.update({f"{name}_arm_jumps": len(r.jump_frames(jump_rad)) for name, r in arms.items()})
        if robot.legged and smap.legs:
            q_legs, legs = retarget_legs(motion, smap, robot, q_start=None)
            leg_joints = sorted(j for leg in robot.legs.values() for j in leg.q_indices)
            q[:, leg_joints] = q_legs[:, leg_joints]  # arms and legs together
            row.update({f"{name}_leg_mean_mm": r.mean_deviation_m * 1e3 for name, r in legs.items()})
        row["frames"] = motion.n_frames
        report[path.name] = {**row, "map": smap.name, "up_axis": fit.up_axis, "unit_m": fit.unit_m,
                             "unit": fit.unit}
        if args.out:
            out = Path(args.out) / f"{path.stem}.npz"
            out.parent.mkdir(parents=True, exist_ok=True)
            np.savez(out, q=q, joint_names=np.array(robot.joint_names), frame_time_s=motion.frame_time_s)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    keys = sorted({k for row in report.values() for k in row if k.endswith("_mm")})
    jumps = sorted({k for row in report.values() for k in row if k.endswith("_jumps")})
    print(f"{'clip':<28}{'frames':>8}{'up':>4}{'unit':>20}" + "".join(f"{k:>20}" for k in keys + jumps))
    for name, row in report.items():
        print(f"{name:<28}{int(row['frames']):>8}{row['up_axis']:>4}{row['unit']:>20}"
              + "".join(f"{row.get(k, float('nan')):>20.2f}" for k in keys)
              + "".join(f"{int(row.get(k, 0)):>20d}" for k in jumps))
    print("deviation: distance between the robot's hand (or ankle) and the human's path scaled to the robot's limbs")
    print(f"jumps: frames at which an arm joint turns faster than {ARM_JUMP_RAD_S:g} rad/s from the frame before (the "
          "arm switching between its inverse-kinematics branches where its joint limits leave no other way, or a "
          "jump in the clip itself, as CMU's T-pose first frame); a database leaves such a clip out")
    return 0


def sim_bus_for(servo_map, wire_timing: bool = False, body=None, baud_rate=None):  # type: ignore[no-untyped-def]
    """A simulated bus holding the servos of a servo map, at their IDs and models (driving ``body`` if given), set to
    ``baud_rate`` (default: the servo map's)."""
    import sim

    baud = servo_map.bus.baud_rate if baud_rate is None else int(baud_rate)
    for spec in servo_map.servos:
        if baud not in spec.model.baud_rates:
            raise UserError(f"--baud {baud}: a {spec.model.name} cannot be set to it; choose one of "
                            + ", ".join(str(b) for b in spec.model.baud_rates))
    return sim.SimBus([(s.id, s.model.name) for s in servo_map.servos], servo_map.bus.protocol,
                      baud, wire_timing=wire_timing, body=body)


def _backdrive_from(path: Path, cfg: Any) -> Callable[[float], dict[int, float]]:
    """A recorded clip played by a simulated person on the released servos (ticks by servo ID over time)."""
    import numpy as np

    from .record import load_recorded_clip

    clip = load_recorded_clip(path)
    if clip.robot != cfg.robot.name:
        raise UserError(f"{path}: recorded on {clip.robot!r}, the simulated robot is {cfg.robot.name!r}")
    cols = {s.id: (clip.joint_names.index(s.joint), s) for s in cfg.servo_map.servos if s.joint in clip.joint_names}

    def at(t: float) -> dict[int, float]:
        out = {}
        for dxl_id, (c, spec) in cols.items():
            angle = float(np.interp(t, clip.times_s, clip.q_rad[:, c]))
            out[dxl_id] = float(spec.rad_to_tick(angle))
        return out

    return at


def cmd_sim_serve(args: argparse.Namespace) -> int:
    import signal

    import sim

    from .config import load_robot_config
    from .fault_flags import faults_from_args

    cfg = load_robot_config(args.robot)
    twin = None
    if args.physics:
        if args.backdrive:
            raise UserError("--backdrive moves released servos by hand: it does not go with --physics")
        twin = _serve_twin(cfg, args.scene)
    simbus = sim_bus_for(cfg.servo_map, args.wire_timing, body=twin, baud_rate=args.baud)
    faults = faults_from_args(args, cfg.servo_map)
    if faults is not None:
        simbus.faults = faults
    if args.backdrive:
        simbus.backdrive = _backdrive_from(Path(args.backdrive), cfg)
    server = sim.PtyServer(simbus).start()
    ids = ", ".join(str(s.id) for s in cfg.servo_map.servos)
    body = " with its body (physics twin, real time; held until the torque comes on)" if twin is not None else ""
    print(f"simulated {cfg.robot.name} bus ({len(cfg.servo_map.servos)} servos, IDs {ids}, protocol "
          f"{cfg.servo_map.bus.protocol}, {simbus.baud_rate} baud){body} on:", flush=True)
    print(server.device, flush=True)
    stop = {"now": False}

    def handler(signum: int, frame: object) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, handler)
    try:
        while not stop["now"]:
            signal.pause()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        if twin is not None:
            print(_body_summary(twin), flush=True)
    return 0


def _serve_twin(cfg: Any, scene_arg: str | None) -> Any:
    """The robot's body standing in its rest posture at the scene's start (or the origin)."""
    import planner
    import sim

    from .config import shipped_scene

    scene = planner.load_scene(shipped_scene(scene_arg)) if scene_arg else None
    robot = cfg.robot
    q0 = robot.home()
    start = scene.start if scene is not None else planner.Placement(0.0, 0.0, 0.0)
    root = sim.on_the_floor(robot, q0, robot.base_pose(start.x_m, start.y_m, start.yaw_rad))
    motors = {s.joint: sim.motor_spec(s.model.name) for s in cfg.servo_map.servos}
    servos = [sim.TwinServo(s.id, s.joint, s.model.name, s.zero_offset_ticks, s.direction)
              for s in cfg.servo_map.servos]
    return sim.PhysicsTwin(sim.build_body(robot, motors, scene), servos, q0, root, held_until_torque=True)


def _body_summary(twin: Any) -> str:
    import math

    from .physics import FALL_HEIGHT_SHARE, FALL_TILT_DEG

    tr = twin.trace.arrays()
    if len(tr["t_s"]) == 0:
        return "the body never moved (no servo's torque came on)"
    roots = tr["root_in_world"]
    tilt = [math.degrees(math.acos(max(-1.0, min(1.0, float(T[2, 2]))))) for T in roots]
    down = [k for k, T in enumerate(roots) if T[2, 3] < FALL_HEIGHT_SHARE * roots[0][2, 3] or tilt[k] > FALL_TILT_DEG]
    fell = f"FELL {tr['t_s'][down[0]]:.2f} s after the torque came on" if down else "stood"
    return f"the body {fell}; {len(twin.trace.contacts)} contact(s) with the scene besides the feet on the floor"


def cmd_scan(args: argparse.Namespace) -> int:
    from drivers import DynamixelBus, latency_warning

    warning = latency_warning(args.port)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    with DynamixelBus(args.port, args.protocol, args.baud) as bus:
        found = bus.scan(range(args.first, args.last + 1))
    if not found:
        print(f"no servo answered on {args.port} at {args.baud} baud (protocol {args.protocol}), IDs "
              f"{args.first}..{args.last}")
        return 1
    for info in found.values():
        print(f"ID {info.id:3d}: {info.model or 'unknown model'} (model number {info.model_number})")
    return 0


def cmd_action(args: argparse.Namespace) -> int:
    import json

    from .render import render_plan_problem, render_scene

    _, scene, cfg, placed = _plan_scene(args.scene, args.robot, args.seed, joint_fallback=not args.no_joint_fallback)
    robot = cfg.robot
    plan = placed.plan
    summary = _plan_summary(scene, robot.name, placed)
    if args.png:
        png = Path(args.png)
        render_plan_problem(png, robot, placed.base_pose, scene, plan, placed.database)
        summary["picture"] = str(png.resolve())
        if plan.success:
            hand = robot.tree.fk_batch(plan.q[: plan.stroke_index + 1], placed.base_pose)[
                :, robot.arm(placed.database.arm).end_effector_link, :3, 3]
            views = png.with_name(png.stem + "_views.png")
            render_scene(views, robot, plan.q[plan.stroke_index], placed.base_pose, scene, hand_path=hand,
                         title=f"{scene.name}: planned {scene.target.action} at the stroke", arm=placed.database.arm)
            summary["views"] = str(views.resolve())
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        state = "planned" if plan.success else f"FAILED ({plan.reason})"
        print(f"{scene.name}: {scene.target.action} {state} from x={summary['placement'][0]:.3f} m, "
              f"y={summary['placement'][1]:.3f} m ({placed.tried} placements tried); inverse blending residual "
              f"{summary['residual_mm']:.2f} mm, {summary['initial_colliding_samples']} colliding samples before "
              f"planning, {plan.stats.expansions} expansions, {summary['ms']:.1f} ms")
        for key in ("picture", "views"):
            if key in summary:
                print(f"{key}: {summary[key]}")
    return 0 if plan.success else 1


def _plan_scene(scene_arg: str, robot_arg: str | None, seed: int, quiet: bool = False,  # type: ignore[no-untyped-def]
                joint_fallback: bool = True, time_limit_s: float | None = None, max_expansions: int | None = None,
                clips: str | None = None, skeleton_map: str | None = None, walks: str | None = None,
                walk_threshold: float | None = None, max_placements: int | None = None):
    import planner
    from planner.whole_body import WholeBodyParams

    from .action import plan_scene_action
    from .config import load_robot_config, shipped_scene

    if clips is not None and Path(clips).is_dir():  # actions defined beside your clips, which the scene may name
        from .action_files import register_actions_in

        register_actions_in(Path(clips))
    scene_path = shipped_scene(scene_arg)
    scene = planner.load_scene(scene_path)
    robot_path = robot_arg or scene.robot_path or "bw_humanoid"
    cfg = load_robot_config(robot_path)
    progress = (lambda msg: print(f"  {msg}", file=sys.stderr)) if sys.stderr.isatty() and not quiet else None
    from .databases import DEFAULT_SKELETON_MAP
    from .locomotion import DEFAULT_THRESHOLD, cached_graph, dropped_clips

    smap_path = Path(skeleton_map) if skeleton_map else None  # None: each clip's convention recognised
    threshold = DEFAULT_THRESHOLD if walk_threshold is None else walk_threshold
    if not 0.0 < threshold <= MAX_WALK_THRESHOLD:
        raise UserError(f"--walk-threshold: expected a mean squared distance in (0, {MAX_WALK_THRESHOLD}] leg "
                        f"lengths², got {threshold}")
    if walks is not None and not Path(walks).is_dir():
        raise UserError(f"--walks {walks}: no such folder (it holds walking clips, *.bvh)")
    if cfg.robot.legged:  # builds the motion graph with a progress bar when the cache is cold
        from .progress import progress_bar

        graph = cached_graph(Path(walks) if walks else None, smap_path if walks else DEFAULT_SKELETON_MAP, threshold,
                             progress=progress_bar("motion graph", quiet))
        if walks is not None and not quiet:
            dropped = dropped_clips(graph)
            print(f"walking set {walks}: {len(graph.clips) - len(dropped)} of {len(graph.clips)} clips in the motion "
                  f"graph ({len(graph.kept)} segments)" + ("; dropped " + "; ".join(dropped) if dropped else ""),
                  file=sys.stderr)
    from .databases import DEFAULT_SKELETON_MAP
    from .limits import joint_drive

    if clips is not None and not Path(clips).is_dir():
        raise UserError(f"--clips {clips}: no such folder (it holds <action>/*.bvh, e.g. point/point_00.bvh)")
    placed = plan_scene_action(scene, cfg.robot, seed=seed, progress=progress,
                               params=_budgets(WholeBodyParams(joint_fallback=joint_fallback), time_limit_s,
                                               max_expansions, max_placements), drive=joint_drive(cfg),
                               clips=Path(clips) if clips else None, skeleton_map=smap_path,
                               walks=Path(walks) if walks else None, walk_threshold=threshold)
    return scene_path, scene, cfg, placed


MAX_WALK_THRESHOLD = 1.0


def _walk_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--walks", metavar="DIR", help="your own walking clips (BVH, any frame rate: resampled to 30 Hz; "
                                                  "joints named by --map) for the motion graph, instead of the "
                                                  "shipped ones; the clips it could not join are named")
    p.add_argument("--walk-threshold", type=float, metavar="D",
                   help="the motion graph's transition threshold, a mean squared distance in leg lengths² (default "
                        "0.008, for the generated walks; recorded walks vary more: try 0.02-0.03)")


MAX_TIME_LIMIT_S = 600.0
MAX_EXPANSIONS = 1_000_000
MAX_PLACEMENTS = 100_000


def _budgets(params: Any, time_limit_s: float | None, max_expansions: int | None,
             max_placements: int | None = None) -> Any:
    """The planner's parameters with the budgets asked for on the command line (checked here: a bad one is a
    user mistake, exit 2)."""
    from dataclasses import replace

    if time_limit_s is not None:
        if not (0.1 <= time_limit_s <= MAX_TIME_LIMIT_S):
            raise UserError(f"--time-limit must be between 0.1 and {MAX_TIME_LIMIT_S:g} s, got {time_limit_s:g}")
        params = replace(params, time_limit_s=time_limit_s)
    if max_expansions is not None:
        if not (1 <= max_expansions <= MAX_EXPANSIONS):
            raise UserError(f"--max-expansions must be between 1 and {MAX_EXPANSIONS}, got {max_expansions}")
        params = replace(params, max_expansions=max_expansions)
    if max_placements is not None:
        if not (1 <= max_placements <= MAX_PLACEMENTS):
            raise UserError(f"--max-placements must be between 1 and {MAX_PLACEMENTS}, got {max_placements}")
        params = replace(params, max_placements=max_placements)
    return params


def _plan_summary(scene: Any, robot_name: str, placed: Any) -> dict[str, Any]:
    from .planfile import cruise_speed_m_s, gait_summary, walk_speed_m_s

    plan = placed.plan
    wb = placed.whole_body
    return {"scene": scene.name, "robot": robot_name, "action": scene.target.action, "arm": placed.database.arm,
            "success": plan.success,
            "reason": plan.reason, "placement": [placed.placement.x_m, placed.placement.y_m, placed.placement.yaw_rad],
            "placements_tried": placed.tried, "residual_mm": plan.residual_m * 1e3,
            "initial_colliding_samples": int(plan.initial_collisions.sum()), "expansions": plan.stats.expansions,
            "joint_fallback": plan.fallback, "fallback_reason": plan.fallback_reason, "ms": plan.stats.ms_total,
            "duration_s": float(wb.t_s[-1]) if wb.success else 0.0,
            "walk": {"steps": max(len(wb.footsteps) - 2, 0), "handover_s": wb.handover_t_s,
                     "graph_expansions": int(wb.stats.get("expansions", 0)),
                     "zmp_margin_min_mm": _zmp_margin_mm(placed), "upper_body_only": wb.upper_body_only,
                     "speed_m_s": walk_speed_m_s(wb), "cruise_speed_m_s": cruise_speed_m_s(wb)},
            "gait": gait_summary(wb), "retiming": dict(wb.retiming),
            "approach_error_deg": wb.approach_error_deg,
            "whole_body_ms": wb.stats.get("ms_total", 0.0)}


def _zmp_margin_mm(placed: Any) -> float | None:
    wb = placed.whole_body
    if wb.walk is None:
        return None
    import planner

    robot = placed.checker.robot
    rects = [planner.sole_rectangle(robot, "left"), planner.sole_rectangle(robot, "right")]
    margins = planner.zmp_support_margins(wb.walk.zmp_xy_m, wb.walk.feet_in_world, wb.walk.support, rects)
    return float(margins.min() * 1e3)


def cmd_plan(args: argparse.Namespace) -> int:
    import json

    from .config import CONFIG_DIR
    from .planfile import plan_file_of, save_plan

    scene_path, scene, cfg, placed = _plan_scene(args.scene, args.robot, args.seed, args.quiet or args.json,
                                                 time_limit_s=args.time_limit, max_expansions=args.max_expansions,
                                                 joint_fallback=not args.no_joint_fallback, clips=args.clips,
                                                 skeleton_map=args.map, walks=args.walks,
                                                 walk_threshold=args.walk_threshold,
                                                 max_placements=args.max_placements)
    plan = placed.plan
    summary = _plan_summary(scene, cfg.robot.name, placed)
    if plan.success:
        robot_path = cfg.robot.source or (CONFIG_DIR / "robots" / "bw_humanoid.toml")
        out = save_plan(Path(args.out), plan_file_of(str(Path(robot_path).resolve()), str(Path(scene_path).resolve()),
                                                     cfg.robot.joint_names, placed, summary))
        summary["plan_file"] = str(out.resolve())
    if args.json:
        print(json.dumps(summary, indent=2))
    elif plan.success:
        walk = summary["walk"]
        how = ("in place (no legs)" if walk["upper_body_only"] else
               f"after {walk['steps']} steps ({walk['handover_s']:.1f} s; {walk['speed_m_s']:.3f} m/s, "
               f"{walk['cruise_speed_m_s'] or 0.0:.3f} m/s between the first and last landing; ZMP margin >= "
               f"{walk['zmp_margin_min_mm']:.0f} mm)" if walk["steps"] else "from the start placement")
        print(f"{scene.name}: {scene.target.action} with the {summary['arm']} arm planned {how}; "
              f"{summary['duration_s']:.2f} s in all, residual "
              f"{summary['residual_mm']:.2f} mm, {plan.stats.expansions} action expansions, "
              f"{summary['placements_tried']} placements tried, {summary['whole_body_ms']:.0f} ms"
              + (f", the hand's approach {summary['approach_error_deg']:.1f} deg off the target's direction"
                 if summary["approach_error_deg"] is not None else "")
              + f"; plan: {summary['plan_file']}")
        if plan.fallback:
            print(f"note: no motion in the blending space ({plan.fallback_reason}); the colliding part was planned in "
                  f"joint space instead, so it looks less like the examples")
    else:
        print(f"{scene.name}: planning failed: {plan.reason}", file=sys.stderr)
    return 0 if plan.success else 1


def _motion_of_plan_file(pf: Any, cfg: Any) -> Any:
    import planner

    from .action import acted_with
    from .physics import PlannedMotion

    robot = cfg.robot
    scene = planner.load_scene(pf.scene) if pf.scene and Path(pf.scene).is_file() else None
    if scene is not None and scene.target.arm is None and pf.summary.get("arm") in robot.arms:
        scene = acted_with(scene, str(pf.summary["arm"]))  # the arm the planner chose (the scene named none)
    x, y, yaw = pf.summary.get("placement", [scene.start.x_m, scene.start.y_m, scene.start.yaw_rad] if scene
                               else [0.0, 0.0, 0.0])
    return PlannedMotion(robot, scene, pf.times_s, pf.q_in_order(robot.joint_names),
                         pf.base_poses(robot.base_pose(float(x), float(y), float(yaw))), pf.handover_t_s)


def cmd_dry_run(args: argparse.Namespace) -> int:
    from .action import acted_with
    from .config import load_robot_config
    from .dryrun import dry_run_plan
    from .fault_flags import faults_from_args
    from .physics import PlannedMotion, format_verdict
    from .planfile import footstep_rows, gait_summary, load_plan, require_plan_fits

    source = Path(args.source)
    if source.suffix == ".npz":
        pf = load_plan(source)
        cfg = load_robot_config(args.robot or pf.robot)
        require_plan_fits(source, pf.joint_names, pf.times_s, cfg)
        motion = _motion_of_plan_file(pf, cfg)
        label, steps, summary = pf.summary.get("scene", source.stem), pf.footsteps, dict(pf.summary)
    else:
        _, scene, cfg, placed = _plan_scene(args.source, args.robot, args.seed, walks=args.walks,
                                            walk_threshold=args.walk_threshold, skeleton_map=args.map)
        if not placed.plan.success:
            raise UserError(f"planning {scene.name!r} failed: {placed.plan.reason}")
        wb = placed.whole_body
        motion = PlannedMotion(cfg.robot, acted_with(scene, placed.database.arm), wb.t_s, wb.q, wb.root_in_world,
                               wb.handover_t_s)
        label, steps, summary = scene.name, footstep_rows(wb.footsteps), {"scene": scene.name, "gait": gait_summary(wb)}
    summary.update({"source": str(source), "robot": cfg.robot.name})
    log_path = Path(args.log) if args.log else Path("out") / f"{label}_dryrun.mcap"
    placement = "none" if args.open_loop else args.placement_from
    if placement == "twin" and args.no_physics:
        placement = "none"
    faults = faults_from_args(args, cfg.servo_map)
    result, verdict = dry_run_plan(cfg, motion, steps, log_path, summary, args.rate, physics=not args.no_physics,
                                   placement_from=placement, faults=faults, feedforward=not args.no_feedforward)
    rep = result.report
    completed = result.run.completed if result.run is not None else rep.completed
    reports = [r for _, r, _ in result.run.phases] if result.run is not None else [rep]
    retries = sum(r.retries for r in reports)
    faulted = sum(r.exchange_faults for r in reports)
    missed_reads = sum(sum(r.missed_reads.values()) for r in reports)
    why = (result.run.skipped if result.run is not None and result.run.skipped else rep.stopped_reason)
    print(f"dry run of {label} on the simulated bus: {rep.cycles} cycles at {args.rate:g} Hz, "
          f"{'completed' if completed else 'stopped: ' + why}, re-timed x{result.scaling.stretch:.2f}, "
          f"{result.limit_violations} limit violations, {rep.missed_cycles} missed cycles, {retries} retried "
          f"exchanges ({faulted} status packets missed or corrupt, {missed_reads} state reads missed), torque "
          f"{rep.torque_on_exit}; log: {log_path.resolve()}")
    if verdict is not None and result.twin is not None:
        print(format_verdict(verdict))
        if args.video:
            from .video import render_twin_video

            video, speed = render_twin_video(Path(args.video), result.twin, motion, steps)
            print(f"video: {video.resolve()}" + (f" (played {speed:.1f}x faster than the run)" if speed > 1 else ""))
    elif args.video:
        raise UserError("--video shows the physics twin's run: leave out --no-physics")
    body_ok = verdict is None or verdict.ok
    return 0 if completed and result.limit_violations == 0 and body_ok else 1


def check_bus_matches(found: dict, servo_map) -> list[str]:  # type: ignore[no-untyped-def,type-arg]
    """What differs between the servos found on the bus and the servo map (empty when they match)."""
    problems = []
    for spec in servo_map.servos:
        info = found.get(spec.id)
        if info is None:
            problems.append(f"servo {spec.id} ({spec.joint}, {spec.model.name}) does not answer")
        elif info.model and info.model != spec.model.name:
            problems.append(f"servo {spec.id} ({spec.joint}) is a {info.model}, the servo map says {spec.model.name}")
    return problems


@contextlib.contextmanager
def _checked_bus(port: str, servo_map: Any, robot_name: str) -> Iterator[Any]:
    """The bus on ``port`` at the servo map's settings, after warning about the USB latency timer; raises
    ServoMismatch naming the differences when the servos found do not match the map. Closed on exit."""
    from drivers import DynamixelBus, ServoMismatch, latency_warning

    warning = latency_warning(port)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    with DynamixelBus(port, servo_map.bus.protocol, servo_map.bus.baud_rate,
                      models={s.id: s.model.name for s in servo_map.servos}) as bus:
        problems = check_bus_matches(bus.scan([s.id for s in servo_map.servos]), servo_map)
        if problems:
            raise ServoMismatch(f"the servos on {port} do not match the servo map of {robot_name}: "
                                + "; ".join(problems))
        yield bus


def _confirmed(question: str, refusal: str) -> bool:
    """Ask on the terminal; without one, refuse (a UserError saying to pass --yes)."""
    if not sys.stdin.isatty():
        raise UserError(f"{refusal}: run in a terminal or pass --yes")
    return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")


def _parse_placement(text: str) -> Any:
    """'X,Y,YAW_DEG' (metres, degrees) as a planner.Placement."""
    import math

    import planner

    parts = text.replace(" ", "").split(",")
    try:
        x, y, yaw = (float(v) for v in parts)
    except ValueError:
        raise UserError(f"--given-placement: expected X,Y,YAW_DEG (metres and degrees), got {text!r}") from None
    if not all(math.isfinite(v) and abs(v) < 1e4 for v in (x, y, yaw)):
        raise UserError(f"--given-placement: expected finite values within 10 km and 10,000 deg, got {text!r}")
    return planner.Placement(x, y, math.radians(yaw))


def cmd_execute(args: argparse.Namespace) -> int:
    from drivers import MonotonicClock, StreamHooks

    from .config import load_robot_config
    from .dryrun import plan_message, stream_to_bus
    from .execution import action_context, run_phases
    from .log import TrajectoryLog, write_footsteps
    from .placement import GivenPlacement, odometry_for_plan
    from .planfile import load_plan, require_plan_fits

    pf = load_plan(Path(args.plan))
    cfg = load_robot_config(args.robot or pf.robot)
    require_plan_fits(args.plan, pf.joint_names, pf.times_s, cfg)
    smap = cfg.servo_map
    port = args.port or smap.bus.port
    motion = _motion_of_plan_file(pf, cfg)
    if not (0.0 < args.speed_scale <= 1.0 and math.isfinite(args.speed_scale)):
        raise UserError(f"--speed-scale: expected a share of the plan's speed in (0, 1], got {args.speed_scale}")
    if args.speed_scale < 1.0:
        t0_s = float(motion.times_s[0])
        motion = dataclasses.replace(motion, times_s=t0_s + (motion.times_s - t0_s) / args.speed_scale,
                                     handover_t_s=t0_s + (motion.handover_t_s - t0_s) / args.speed_scale)
        if cfg.robot.legged and len(pf.footsteps):
            print(f"warning: the walk runs at {args.speed_scale:g} of its speed and is not balanced so: hold the "
                  "robot or put it on a stand", file=sys.stderr)
    source: Any = None
    odometry = None
    if args.placement_from == "given":
        if not args.given_placement:
            raise UserError("--placement-from given needs --given-placement X,Y,YAW_DEG (where the robot will stand)")
        source = GivenPlacement(_parse_placement(args.given_placement))
    elif args.placement_from == "odometry":
        gait = pf.summary.get("gait") if isinstance(pf.summary.get("gait"), dict) else None
        odometry = source = odometry_for_plan(cfg, pf.footsteps, gait)
    context = None
    if source is not None and motion.scene is not None:
        from planner.locomotion.walking_pattern import Gait

        gait = pf.summary.get("gait")
        context = action_context(cfg, motion.scene, Gait(**gait) if isinstance(gait, dict) else None)
    hooks = StreamHooks(on_state=odometry.on_state, on_event=odometry.on_event) if odometry is not None else None
    with _checked_bus(port, smap, cfg.robot.name) as bus:
        if not args.yes and not _confirmed(
                f"move {len(smap.servos)} servos on {port} through {pf.summary.get('scene', 'the plan')} "
                f"({float(pf.times_s[-1] - pf.times_s[0]):.1f} s)?", "refusing to move the robot without confirmation"):
            print("not moving")
            return 1
        log_path = Path(args.log) if args.log else Path("out") / f"{Path(args.plan).stem}_execute.mcap"
        clock = MonotonicClock()
        t0 = clock.now()
        with TrajectoryLog(log_path) as log:
            log.write("/plan", plan_message(pf.summary, motion), log.stamp(0.0))
            write_footsteps(log, pf.footsteps)

            def stream(b: Any, trajectory: Any, lg: Any, on_exit: str, extra: Any) -> Any:
                return stream_to_bus(b, trajectory, smap, lg, clock, args.rate, on_exit, extra, t0=t0)

            run = run_phases(bus, cfg, motion, log, stream, source, context, hooks, pf.footsteps,
                             feedforward=not args.no_feedforward)
    report = run.report
    cycles = sum(r.cycles for _, r, _ in run.phases)
    missed = sum(r.missed_cycles for _, r, _ in run.phases)
    print(f"executed on {port}: {len(run.phases)} phase(s), {cycles} cycles at {args.rate:g} Hz, "
          f"{'completed' if run.completed else 'stopped: ' + (run.skipped or report.stopped_reason)}, re-timed "
          f"x{run.stretch:.2f}, {missed} missed cycles, torque {report.torque_on_exit}; log: {log_path.resolve()}")
    if run.replan_note:
        print(f"after the walk: {run.replan_note}")
    return 0 if run.completed else 1


def cmd_record(args: argparse.Namespace) -> int:
    import time as _time

    import planner
    from drivers import MonotonicClock

    from .config import load_robot_config
    from .databases import ACTIONS_DIR, load_action_database
    from .progress import progress_bar
    from .record import MIN_HAND_TRAVEL_M, ROBOT_CLIP_SUFFIX, hand_travel_m, record_clip, save_recorded_clip

    if args.action not in planner.action_names():
        raise UserError(f"unknown action {args.action!r}; choose one of {', '.join(planner.action_names())}")
    cfg = load_robot_config(args.robot)
    robot, smap = cfg.robot, cfg.servo_map
    if args.arm not in robot.arms:
        raise UserError(f"robot {robot.name!r} has no arm {args.arm!r}; it has: {', '.join(robot.arms)}")
    joints = [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints \
        else list(robot.arm(args.arm).joint_names)
    port = args.port or smap.bus.port
    name = args.name or f"taught_{_time.strftime('%Y%m%d_%H%M%S')}"
    folder = Path(args.out) if args.out else ACTIONS_DIR
    target = folder / args.action / f"{name}{ROBOT_CLIP_SUFFIX}"
    if target.exists() and not args.force:
        raise UserError(f"{target} exists; choose another --name or pass --force")
    with _checked_bus(port, smap, robot.name) as bus:
        if not args.yes and not _confirmed(f"release {', '.join(joints)} (hold the arm!) and record {args.seconds:g} s?",
                                           "refusing to release torque without confirmation"):
            print("not recording")
            return 1
        bar = progress_bar("recording", args.quiet)
        n = int(round(args.seconds * args.rate)) + 1
        clip = record_clip(bus, smap, robot, joints, args.seconds, args.rate, MonotonicClock(),
                           on_sample=lambda k, _t: bar(k + 1, n))
    travel = hand_travel_m(robot, clip, args.arm)
    if travel < MIN_HAND_TRAVEL_M:
        raise UserError(f"the {args.arm} hand moved {travel * 1000:.0f} mm in {args.seconds:g} s (less than "
                        f"{MIN_HAND_TRAVEL_M * 1000:.0f} mm): nothing was taught, nothing saved")
    save_recorded_clip(target, clip)
    db = load_action_database(robot, args.action, args.arm, folder=folder if args.out else None)
    print(f"recorded {len(clip.times_s)} samples at {args.rate:g} Hz (hand moved {travel * 1000:.0f} mm) to "
          f"{target.resolve()}; the {args.action} database now has {db.n_examples} examples")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    import numpy as np

    import planner

    from .config import load_robot_config
    from .planfile import load_plan, require_plan_fits
    from .render import render_animation, render_scene, render_whole_body

    pf = load_plan(Path(args.plan))
    cfg = load_robot_config(args.robot or pf.robot)
    robot = cfg.robot
    require_plan_fits(args.plan, pf.joint_names, pf.times_s, cfg)
    scene = planner.load_scene(pf.scene)
    x, y, yaw = pf.summary.get("placement", [0.0, 0.0, 0.0])
    bases = pf.base_poses(robot.base_pose(float(x), float(y), float(yaw)))
    q = pf.q_in_order(robot.joint_names)
    out = Path(args.out) if args.out else Path(args.plan).with_suffix("")
    arm = str(pf.summary.get("arm") or scene.target.arm or next(iter(robot.arms)))
    eef = robot.arm(arm).end_effector_link
    act = pf.times_s >= pf.handover_t_s - 1e-9
    hand = np.stack([robot.tree.fk(qk, bk)[eef, :3, 3] for qk, bk in zip(q[act], bases[act], strict=True)])
    stroke_a = int(np.argmin(np.linalg.norm(hand - scene.target.position_in_world_m, axis=1)))
    stroke = int(np.nonzero(act)[0][stroke_a])
    views = render_scene(out.with_name(out.name + "_views.png"), robot, q[stroke], bases[stroke], scene,
                         hand_path=hand[: stroke_a + 1], title=f"{scene.name}: the plan at its stroke", arm=arm)
    print(f"views: {views.resolve()}")
    if len(pf.footsteps) or robot.legged:
        walk_png = render_whole_body(out.with_name(out.name + "_walk.png"), robot, scene, pf)
        print(f"walk: {walk_png.resolve()}")
    if not args.no_gif:
        gif = render_animation(out.with_name(out.name + ".gif"), robot, q, bases, scene)
        print(f"animation: {gif.resolve()}")
    return 0


BENCHMARKS = ("collision", "inverse_blending", "action_planner", "bus", "motion_graph", "whole_body")


def cmd_bench(args: argparse.Namespace) -> int:
    import runpy

    from .config import CONFIG_DIR

    if args.name not in BENCHMARKS:
        raise UserError(f"unknown benchmark {args.name!r}; choose one of {', '.join(BENCHMARKS)}")
    script = CONFIG_DIR.parent / "bench" / f"{args.name}.py"
    if not script.is_file():
        raise UserError(f"{script}: the benchmark scripts come with a checkout of the repository")
    json_path = args.json or f"out/bench/{args.name}.json"
    saved = sys.argv
    sys.argv = [str(script), "--json", json_path, *args.options]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = saved
    return 0


def cmd_review(args: argparse.Namespace) -> int:
    import json

    from .review import format_summary, review_log

    log = Path(args.log)
    summary = review_log(log, Path(args.out) if args.out else log.parent)
    print(json.dumps(summary.as_dict(), indent=2) if args.json else format_summary(summary))
    return 0 if summary.ok else 1


def build_parser() -> argparse.ArgumentParser:
    from .fault_flags import add_fault_arguments

    parser = argparse.ArgumentParser(
        prog="blendwalk",
        description="Plan humanlike actions (point, reach, press, pour) for Dynamixel humanoids among obstacles.",
        epilog="examples:\n  blendwalk demo                      # the light-switch demo on the embedded data\n"
               "  blendwalk database point --png out/point_db.png\n"
               "  blendwalk check configs/robots/op3.toml configs/scenes/pour_table.toml\n\n"
               "Run 'blendwalk COMMAND --help' for the options of a command.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"blendwalk {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("demo", help="run the demo on the embedded default data",
                       description="Plan the light-switch scene (paper Fig. 1) for the default robot: walk to the "
                                   "wall, press the switch behind the plant; dry-run it on the simulated bus with "
                                   "the robot's body behind it (the physics twin), print what the body did, write "
                                   "pictures, a GIF of the body's run and an MCAP log. Exit code 1 when the body "
                                   "falls, touches what it should not, or the run does not complete.",
                       epilog="example:\n  blendwalk demo --out out/demo",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/demo", help="folder for the pictures and logs (default: out/demo)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    _walk_arguments(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("check", help="validate robot and scene files",
                       description="Load robot TOMLs (with their URDF and servo map) and scene TOMLs; report the first "
                                   "problem of each as 'file: field: expected ... (got ...)'.",
                       epilog="examples:\n  blendwalk check configs/robots/bw_humanoid.toml\n"
                              "  blendwalk check light_switch point_over --kind scene",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", help="robot or scene TOML files (shipped scenes and robots by bare name)")
    p.add_argument("--kind", choices=("auto", "robot", "scene"), default="auto", help="what the files are (default: guess)")
    p.add_argument("--port", help="also compare each robot's servo map with the servos on this bus (IDs, models, "
                                  "operating mode, firmware position and velocity limits, baud rate), naming every "
                                  "difference with its fix")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("examples", help="regenerate the example clips (BVH) of the embedded default data",
                       description="Write the generated example clips of each action to configs/actions/<action>/ "
                                   "(deterministic under --seed).",
                       epilog="examples:\n  blendwalk examples\n  blendwalk examples point --out /tmp/clips --seed 7",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("actions", nargs="*", help="families to generate (default: all of point, reach, press, pour, walk)")
    p.add_argument("--out", help="folder to write into (default: configs/actions)")
    p.add_argument("--seed", type=int, default=2011, help="random seed (default 2011)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=cmd_examples)

    p = sub.add_parser("plan", help="plan a scene and write a plan file",
                       description="Plan the scene as a whole: a legged robot walks (motion graph unrolled by A*, "
                                   "footsteps within its step limits, legs from ZMP preview control) to a placement "
                                   "from which the action planner reaches the target; a robot on a stand acts from "
                                   "where it is. The whole-body joint trajectory (all joints, radians, 100 Hz), the "
                                   "root poses and the footsteps go to a plan file. Placements tried are shown on "
                                   "a terminal.",
                       epilog="example:\n  blendwalk plan light_switch --out out/light_switch.npz --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="scene TOML or shipped name")
    p.add_argument("--robot", help="robot TOML or shipped name (default: the scene's)")
    p.add_argument("--out", default="out/plan.npz", help="plan file to write (default out/plan.npz)")
    p.add_argument("--seed", type=int, default=0, help="planner seed (default 0)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-joint-fallback", action="store_true",
                   help="only motions from the blending space: fail where it has no path, instead of planning the "
                        "colliding part in joint space (less humanlike; the summary says when that happened)")
    p.add_argument("--time-limit", type=float, metavar="S",
                   help="a wall-clock guard in seconds (default 30): the search ends on its work budgets, "
                        "--max-placements and --max-expansions, so that a plan does not depend on the machine's load")
    p.add_argument("--max-expansions", type=int, metavar="N", help="walk-search expansions at most (default 20000)")
    p.add_argument("--max-placements", type=int, metavar="N",
                   help="placements handed to the action planner at most (default 200)")
    p.add_argument("--clips", metavar="DIR", help="your own example clips: a folder holding <action>/*.bvh (e.g. "
                                                  "from 'blendwalk segment'; default: configs/actions)")
    p.add_argument("--map", help="skeleton map TOML naming those clips' joints (default: recognised among "
                                  "configs/retarget/: cmu, cmu_asf, daz, mixamo)")
    _walk_arguments(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("dry-run", help="stream a plan (or a scene, planned first) to the simulated bus, with a log",
                       description="The same driver code as 'execute', against the byte-level simulated bus built "
                                   "from the robot's servo map, in simulated time, with the robot's body behind it: "
                                   "a physics twin (MuJoCo) in which each servo's firmware and motor drive the "
                                   "robot on a floor among the scene's obstacles. It says whether the body fell, "
                                   "where it stood at the hand-over, how far the hand was from the target at the "
                                   "stroke, and every contact with the scene. Every command, state, event and the "
                                   "body's link poses go to an MCAP log (open it in Foxglove). Exit code 1 when the "
                                   "run stopped, broke a limit, fell or touched what it should not.",
                       epilog="examples:\n  blendwalk dry-run out/light_switch.npz --log out/run.mcap\n"
                              "  blendwalk dry-run point_over --video out/point_over.mp4\n"
                              "  blendwalk dry-run out/plan.npz --no-physics     # the bus only, no body\n"
                              "  blendwalk dry-run out/plan.npz --overload 14@2.5   # a servo overloads mid-walk",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", help="a plan file (.npz) or a scene")
    p.add_argument("--robot", help="robot TOML or shipped name (default: the plan's or the scene's)")
    p.add_argument("--log", help="MCAP log to write (default out/<scene>_dryrun.mcap)")
    p.add_argument("--rate", type=float, default=100.0, help="streaming rate in Hz (default 100)")
    p.add_argument("--seed", type=int, default=0, help="planner seed when a scene is given (default 0)")
    p.add_argument("--no-physics", action="store_true",
                   help="servos only, no body: skip the physics twin (faster; says nothing about falls or contacts)")
    p.add_argument("--placement-from", choices=("twin", "odometry"), default="twin",
                   help="after the walk, where the robot stands is measured from the physics twin (default) or by "
                        "leg odometry from the servos' present positions (what a real robot has), and the action "
                        "is re-planned from there")
    p.add_argument("--open-loop", action="store_true",
                   help="do not re-plan the action after the walk: the plan file as it is")
    p.add_argument("--no-feedforward", action="store_true",
                   help="stream the planned angles as they are: do not feed the leg servos' sag under the motion's "
                        "load forward (whole-body inverse dynamics over each servo's reported P gain, see "
                        "blendwalk/compliance.py); the walk then lands its steps short")
    p.add_argument("--video", metavar="PATH", help="render the body's run to a video (.mp4 or .gif)")
    add_fault_arguments(p)
    p.add_argument("--map", help="skeleton map TOML naming the --walks clips' joints (default: recognised among "
                                  "configs/retarget/: cmu, cmu_asf, daz, mixamo)")
    _walk_arguments(p)
    p.set_defaults(func=cmd_dry_run)

    p = sub.add_parser("bench", help="run a benchmark (JSON out, a table printed)",
                       description="Run one of the scripts in bench/: " + ", ".join(BENCHMARKS) + ". Options after "
                                   "the name go to the script (see 'python bench/NAME.py --help').",
                       epilog="examples:\n  blendwalk bench collision\n"
                              "  blendwalk bench inverse_blending --json out/ib.json --targets 500",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", help="one of " + ", ".join(BENCHMARKS))
    p.add_argument("--json", help="where the results go (default out/bench/NAME.json)")
    p.add_argument("options", nargs=argparse.REMAINDER, help="options passed to the benchmark")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("record", help="kinesthetic teaching: release joints, record a taught example, rebuild the "
                                      "database",
                       description="Switch the chosen joints' servos to torque off, record every servo's present "
                                   "position at a fixed rate while a person moves the arm through the action, hold "
                                   "the arm where it was left, save the clip as NAME.robot.npz beside the action's "
                                   "examples and rebuild the action database with it. Refuses when the servos on "
                                   "the port do not match the servo map, asks before releasing unless --yes, and "
                                   "saves nothing when the hand did not move.",
                       epilog="example:\n  blendwalk record press --port /dev/ttyUSB0 --arm right --seconds 4 "
                              "--name press_switch_01",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", help="the action taught: " + ", ".join(("point", "reach", "press", "pour")))
    p.add_argument("--port", help="serial device (default: the servo map's)")
    p.add_argument("--robot", default="bw_humanoid", help="robot TOML or shipped name (default bw_humanoid)")
    p.add_argument("--arm", default="right", help="the acting arm (default right)")
    p.add_argument("--joints", help="comma-separated joints to release (default: the arm's joints)")
    p.add_argument("--seconds", type=float, default=4.0, help="recording length (default 4)")
    p.add_argument("--rate", type=float, default=50.0, help="samples per second (default 50)")
    p.add_argument("--name", help="clip name (default taught_DATE_TIME)")
    p.add_argument("--out", help="actions folder to add to (default configs/actions)")
    p.add_argument("--force", action="store_true", help="overwrite a clip of the same name")
    p.add_argument("--yes", action="store_true", help="do not ask before releasing torque")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("render", help="pictures of a plan file: front, side, top and perspective views, and a GIF",
                       description="Draw the robot at the plan's stroke with the obstacles, the target and the hand "
                                   "path (four views in one PNG), and an animated GIF of the whole motion.",
                       epilog="example:\n  blendwalk render out/light_switch.npz --out out/light_switch",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plan", help="a plan file written by 'blendwalk plan'")
    p.add_argument("--robot", help="robot TOML or shipped name (default: the plan's)")
    p.add_argument("--out", help="path prefix of the pictures (default: the plan's path without .npz)")
    p.add_argument("--no-gif", action="store_true", help="skip the animation")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("execute", help="stream a plan to the real servos (asks first)",
                       description="Check that the servos on the port match the servo map (IDs and models), ask for "
                                   "confirmation, then stream the plan at a fixed rate with the safety limits and the "
                                   "bus watchdog, logging every command, state and event. A plan with a walk runs "
                                   "in two phases: after the walk the robot's placement is measured (leg odometry by "
                                   "default) and the action re-planned from there.",
                       epilog="examples:\n  blendwalk execute out/light_switch.npz --port /dev/ttyUSB0\n"
                              "  blendwalk execute out/plan.npz --port /dev/pts/3 --yes   # against 'sim serve'",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plan", help="a plan file written by 'blendwalk plan'")
    p.add_argument("--robot", help="robot TOML or shipped name (default: the plan's)")
    p.add_argument("--port", help="serial port (default: the servo map's)")
    p.add_argument("--log", help="MCAP log to write (default out/<plan>_execute.mcap)")
    p.add_argument("--rate", type=float, default=100.0, help="streaming rate in Hz (default 100)")
    p.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    p.add_argument("--placement-from", choices=("odometry", "given", "none"), default="odometry",
                   help="after the walk, where the robot stands comes from leg odometry over the servos' present "
                        "positions (default), from --given-placement (motion capture, a fiducial), or nowhere (the "
                        "action runs as planned); the action is re-planned from there")
    p.add_argument("--given-placement", metavar="X,Y,YAW_DEG", help="the robot's placement after the walk, measured "
                                                                     "outside (metres, degrees)")
    p.add_argument("--no-feedforward", action="store_true",
                   help="stream the planned angles as they are: do not feed the leg servos' sag under the motion's "
                        "load forward (whole-body inverse dynamics over each servo's reported P gain, see "
                        "blendwalk/compliance.py); the walk then lands its steps short")
    p.add_argument("--speed-scale", type=float, default=1.0, metavar="S",
                   help="run the plan at this share of its speed, 0 < S <= 1 (default 1), for the first runs of a "
                        "new robot; a slowed walk is not balanced: hold the robot or put it on a stand")
    p.set_defaults(func=cmd_execute)

    p = sub.add_parser("action", help="plan a scene's upper-body action and draw the search (paper Figs. 5, 8)",
                       description="Place the robot in front of the target, plan the action in the blending space "
                                   "of its database and draw the initial blend, the two trees and the solution.",
                       epilog="examples:\n  blendwalk action point_over --png out/point_over.png\n"
                              "  blendwalk action light_switch --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="scene TOML or shipped name (light_switch, point_over, pour_table)")
    p.add_argument("--robot", help="robot TOML or shipped name (default: the scene's)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the planner (default 0)")
    p.add_argument("--png", help="write the picture of the search here")
    p.add_argument("--no-joint-fallback", action="store_true",
                   help="only motions from the blending space: fail where it has no path, instead of planning the "
                        "colliding part in joint space (less humanlike; the summary says when that happened)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_action)

    p = sub.add_parser("review", help="plots and a summary of a trajectory log",
                       description="Commanded against measured per joint, tracking error, speed against the limit, "
                                   "the bus-event timeline; a summary table (max tracking error per joint, limit "
                                   "violations, missed cycles). Exit code 1 when a limit was violated.",
                       epilog="example:\n  blendwalk review out/demo/light_switch_dryrun.mcap --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="an MCAP log written by the demo, dry-run or execute")
    p.add_argument("--out", help="folder for the PNG plots (default: beside the log)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_review)

    add_robot_commands(sub)
    add_data_commands(sub)

    p = sub.add_parser("sim", help="the simulated Dynamixel bus",
                       description="Serve a simulated bus for a robot's servo map on a pseudo-terminal, so that any "
                                   "program (dynamixel-sdk, Dynamixel Wizard...) can open it.",
                       epilog="examples:\n  blendwalk sim serve --robot op3     # prints /dev/pts/N; Ctrl-C stops\n"
                              "  blendwalk sim serve --physics --scene light_switch   # a body behind the bus\n"
                              "  blendwalk sim serve --backdrive out/taught.robot.npz   # for 'blendwalk record'",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    sim_sub = p.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)
    q = sim_sub.add_parser("serve", help="serve the simulated bus on a pty until stopped")
    q.add_argument("--robot", default="bw_humanoid", help="robot TOML or shipped name (default bw_humanoid)")
    q.add_argument("--wire-timing", action="store_true", help="delay replies by their time on the wire")
    q.add_argument("--baud", type=int, help="the servos' bit rate (default: the servo map's); they answer only a "
                                            "host at this rate, e.g. 57600 for ROBOTIS's SDK examples")
    q.add_argument("--physics", action="store_true",
                   help="put the robot's body behind the bus (the physics twin, in real time): 'execute' against "
                        "the pty then drives a body that can fall; the body is held until the torque comes on, "
                        "and what it did is printed when the server stops")
    q.add_argument("--scene", help="with --physics: the scene (obstacles, start placement) the body stands in")
    q.add_argument("--backdrive", metavar="CLIP.robot.npz",
                   help="a simulated person moves released (torque-off) servos along this recorded clip, from the "
                        "moment each is released: try 'blendwalk record' without a robot")
    add_fault_arguments(q)
    q.set_defaults(func=cmd_sim_serve)

    p = sub.add_parser("scan", help="list the servos on a port",
                       description="Ping every ID on a port and print the servos found with their models.",
                       epilog="examples:\n  blendwalk scan --port /dev/ttyUSB0 --baud 1000000\n"
                              "  blendwalk scan --port /dev/pts/3 --last 30",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", required=True, help="device path (or pyserial URL)")
    p.add_argument("--baud", type=int, default=1_000_000, help="baud rate (default 1000000)")
    p.add_argument("--protocol", type=float, default=2.0, choices=(1.0, 2.0), help="protocol (default 2.0)")
    p.add_argument("--first", type=int, default=0, help="first ID (default 0)")
    p.add_argument("--last", type=int, default=252, help="last ID (default 252)")
    p.set_defaults(func=cmd_scan)

    p = sub.add_parser("retarget", help="retarget BVH clips onto a robot and report how closely it follows",
                       description="Map the arms (and legs, for a legged robot) of BVH clips onto a robot; print the "
                                   "mean and max deviation of the robot's hands from the human's hand paths scaled "
                                   "to the robot's limbs, and each arm's jumps: frames at which an arm joint turns "
                                   f"faster than {ARM_JUMP_RAD_S:g} rad/s (the arm changing inverse-kinematics branch "
                                   "where its limits leave no other way; a database leaves such a clip out).",
                       epilog="example:\n  blendwalk retarget ../shared/mocap/cmu_amc2bvh/14_24.bvh --robot op3",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", help="BVH files")
    p.add_argument("--robot", default="bw_humanoid", help="robot TOML or shipped name (default bw_humanoid)")
    p.add_argument("--map", help="skeleton map TOML (default: each clip's convention recognised among "
                                 "configs/retarget/: cmu, cmu_asf, daz, mixamo)")
    p.add_argument("--out", help="write the joint trajectories (npz) into this folder")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_retarget)

    p = sub.add_parser("database", help="build (or load from cache) an action database; draw its hand paths",
                       description="Retarget an action's example clips onto a robot, time-align them and cache the "
                                   "database; with --png draw the hand paths with the robot (like the paper's Fig. 4).",
                       epilog="example:\n  blendwalk database point --robot bw_humanoid --png out/point_db.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", help="point, reach, press or pour")
    p.add_argument("--robot", default="bw_humanoid", help="robot TOML or shipped name (default bw_humanoid)")
    p.add_argument("--arm", default="right", help="the acting arm (default right)")
    p.add_argument("--clips", help="folder holding <action>/*.bvh (default: configs/actions)")
    p.add_argument("--map", help="skeleton map TOML naming the clips' joints (default: with --clips each clip's "
                                 "convention is recognised among configs/retarget/: cmu, cmu_asf, daz, mixamo; the "
                                 "up axis and the unit are found in each clip)")
    p.add_argument("--png", help="write the hand-path picture here")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=cmd_database)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USER_ERROR
    try:
        return int(args.func(args))
    except USER_ERRORS as exc:
        print(f"blendwalk: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("blendwalk: interrupted", file=sys.stderr)
        return 130


__all__ += ["UserError"]
