"""Benchmark: what a body does with the plans, in the physics twin (MuJoCo behind the simulated bus).

    python bench/physics.py --json PATH [--random N] [--seed S] [--jobs J]

Every plan is made as `blendwalk plan` makes it, then dry-run as `blendwalk dry-run` runs it: the
servo mapping's re-timing, the streamer at 100 Hz through dynamixel-sdk, the simulated bus, and
the twin's body (each servo's firmware and motor, see sim/motors.py). Reported per run: fell (and
when), the placement error at the hand-over (position, heading), the hand's error at the stroke
or the pointing miss, unplanned contacts, planned and executed duration, the worst tracking error.

* shipped scenes (light_switch, point_over, pour_table) x robots (bw_humanoid, op3);
* N random whole-body scenes (the generator of bench/whole_body.py: walk to a wall, press its
  switch among posts), bw_humanoid; "succeeded" = did not fall, no unplanned contact, and the hand
  within TOLERANCE of the target at the stroke;
* two control checks of the twin itself: "stand" (the first posture of the light-switch plan held
  5 s: must not fall) and "topple" (both ankles pitch 0.9 rad within a second: must fall).

Random scenes run in J worker processes (default 2: one per core here).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import blendwalk  # noqa: E402, F401  (first: BLAS single-threaded, MuJoCo's offscreen GL)

# isort: split
import numpy as np  # noqa: E402

import planner  # noqa: E402
import sim  # noqa: E402
from blendwalk.action import plan_scene_action  # noqa: E402
from blendwalk.config import load_robot_config, shipped_scene  # noqa: E402
from blendwalk.dryrun import dry_run_plan  # noqa: E402
from blendwalk.limits import joint_drive  # noqa: E402
from blendwalk.physics import BodyVerdict, PlannedMotion  # noqa: E402
from blendwalk.planfile import footstep_rows, gait_summary, walk_speed_m_s  # noqa: E402
from blendwalk.progress import progress_bar  # noqa: E402

SHIPPED = ("light_switch", "point_over", "pour_table")
ROBOTS = ("bw_humanoid", "op3")
# what "hits the target" means for a body (the executable-plans issue's acceptance figures)
TOLERANCE = {"hand_error_m": 0.01, "pointing_error_deg": 2.0}
GAINS_NM_PER_RAD = (14.0, 18.9, 25.0)  # the servos' stiffness around the model's (18.9: the XM430 at P gain 800)
XM430_KP_PER_P_GAIN = 4.1 / 885 / 128 / (2 * math.pi / 4096)  # N·m/rad per unit of Position P Gain (sim/motors.py)
PLACEMENT_FROM = "twin"  # where the closed loop at the hand-over measures the placement (--placement-from)
FEEDFORWARD = True  # the legs' sag fed forward (blendwalk.compliance; --no-feedforward turns it off)
KEYS = ("fell", "fell_at_s", "placement_error_m", "heading_error_deg", "hand_error_m", "pointing_error_deg",
        "unplanned_contacts", "planned_s", "executed_s", "max_tracking_error_rad")


def _row(verdict: BodyVerdict | None, stretch: float | None, why: str = "") -> dict[str, Any]:
    if verdict is None:
        return {**dict.fromkeys(KEYS), "planned": False, "reason": why}
    d = verdict.as_dict()
    row = {k: d[k] for k in KEYS}
    row["unplanned_contacts"] = len(verdict.unplanned_contacts)
    row.update(planned=True, stretch=stretch, target_contacts=len(verdict.target_contacts),
               foot_slip_m=verdict.foot_slip_m, end_placement_error_m=verdict.end_placement_error_m,
               open_loop_drift_m=verdict.open_loop_drift_m, open_loop_heading_deg=verdict.open_loop_heading_deg,
               replanned=verdict.replanned)
    return row


def _hit(verdict: BodyVerdict) -> bool:
    if verdict.pointing_error_deg is not None:
        return verdict.pointing_error_deg <= TOLERANCE["pointing_error_deg"]
    return verdict.hand_error_m is not None and verdict.hand_error_m <= TOLERANCE["hand_error_m"]


def run_scene(scene: planner.Scene, robot_name: str, log: Path) -> tuple[dict[str, Any], BodyVerdict | None]:
    cfg = load_robot_config(robot_name)
    placed = plan_scene_action(scene, cfg.robot, seed=0, drive=joint_drive(cfg))
    if placed is None or not placed.plan.success:
        return _row(None, None, "no placement" if placed is None else placed.plan.reason), None
    wb = placed.whole_body
    motion = PlannedMotion(cfg.robot, scene, wb.t_s, wb.q, wb.root_in_world, wb.handover_t_s)
    result, verdict = dry_run_plan(cfg, motion, footstep_rows(wb.footsteps), log,
                                   {"scene": scene.name, "gait": gait_summary(wb)}, placement_from=PLACEMENT_FROM,
                                   feedforward=FEEDFORWARD)
    assert verdict is not None
    return _row(verdict, result.scaling.stretch), verdict


def _random_worker(job: tuple[int, int, str, bool]) -> dict[str, Any]:
    from whole_body import random_scene

    global FEEDFORWARD
    seed, k, out_dir, FEEDFORWARD = job
    rng = np.random.default_rng(seed)
    scene = None
    for i in range(k + 1):  # the k-th scene of the seeded sequence, as bench/whole_body.py draws them
        scene = random_scene(rng, i)
    assert scene is not None
    row, verdict = run_scene(scene, "bw_humanoid", Path(out_dir) / f"random{k}.mcap")
    row["succeeded"] = bool(verdict is not None and verdict.ok and _hit(verdict))
    return row


def _control(cfg: Any, q: np.ndarray, lean_rad: float, seconds: float, log: Path) -> BodyVerdict:
    robot = cfg.robot
    t = np.linspace(0.0, seconds, int(seconds * 100) + 1)
    qs = np.repeat(q[None], len(t), axis=0)
    for side in ("l", "r"):
        j = robot.joint_names.index(f"{side}_ank_pitch")
        qs[:, j] = q[j] - np.clip(t / 1.0, 0.0, 1.0) * lean_rad
    root = sim.on_the_floor(robot, q, robot.base_pose())
    motion = PlannedMotion(robot, None, t, qs, np.repeat(root[None], len(t), axis=0), 0.0)
    verdict = dry_run_plan(cfg, motion, np.zeros((0, 5)), log, {"check": "control"})[1]
    assert verdict is not None
    return verdict


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--random", type=int, default=30, help="random whole-body scenes (default 30)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the random scenes (default 2)")
    ap.add_argument("--logs", type=Path, default=ROOT / "out" / "bench" / "physics", help="where the MCAP logs go")
    ap.add_argument("--placement-from", choices=("twin", "odometry", "none"), default="twin",
                    help="the closed loop at the hand-over measures the placement from the twin (default), by leg "
                         "odometry, or not at all (open loop)")
    ap.add_argument("--no-feedforward", action="store_true",
                    help="stream the planned angles as they are everywhere (the open-loop rows run both ways anyway)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    global PLACEMENT_FROM, FEEDFORWARD
    PLACEMENT_FROM = args.placement_from
    FEEDFORWARD = not args.no_feedforward
    import mujoco

    t_start = time.perf_counter()
    args.logs.mkdir(parents=True, exist_ok=True)
    out: dict[str, Any] = {"engine": f"mujoco {mujoco.__version__}", "seed": args.seed, "tolerance": TOLERANCE,
                           "feedforward": FEEDFORWARD}
    cfg = load_robot_config("bw_humanoid")
    light = planner.load_scene(shipped_scene("light_switch"))
    first = plan_scene_action(light, cfg.robot, seed=0, drive=joint_drive(cfg))
    assert first is not None and first.plan.success
    q0 = first.whole_body.q[0]
    stand = _control(cfg, q0, 0.0, 5.0, args.logs / "stand.mcap")
    topple = _control(cfg, q0, 0.9, 3.0, args.logs / "topple.mcap")
    out["checks"] = {"stand": {"fell": stand.fell, "fell_at_s": stand.fell_at_s},
                     "topple": {"fell": topple.fell, "fell_at_s": topple.fell_at_s}}
    print(f"checks: stand fell={stand.fell}, topple fell={topple.fell} at {topple.fell_at_s}")
    # the demo's plan file open loop (no re-plan at the hand-over) on softer and stiffer servos than the model
    wb = first.whole_body
    motion = PlannedMotion(cfg.robot, light, wb.t_s, wb.q, wb.root_in_world, wb.handover_t_s)
    gains: dict[str, Any] = {"walk_speed_m_s": walk_speed_m_s(wb)}
    # (and, as the baseline in the same run, without the legs' feed-forward: the planned angles streamed as they are)
    for ff in dict.fromkeys((FEEDFORWARD, False)):
        for kp in GAINS_NM_PER_RAD:
            p_gain = round(kp / XM430_KP_PER_P_GAIN)
            v = dry_run_plan(cfg, motion, footstep_rows(wb.footsteps), args.logs / f"gain_{kp:g}_{ff}.mcap",
                             {"gait": gait_summary(wb)}, placement_from="none", p_gain=p_gain, feedforward=ff)[1]
            assert v is not None
            key = f"kp_{kp:g}" + ("" if ff else "_no_feedforward")
            gains[key] = {"position_p_gain": p_gain, "feedforward": ff, "fell": v.fell, "fell_at_s": v.fell_at_s,
                          "placement_error_m": v.placement_error_m, "heading_error_deg": v.heading_error_deg,
                          "hand_error_m": v.hand_error_m, "unplanned_contacts": len(v.unplanned_contacts)}
            print(f"open loop{'' if ff else ', no feed-forward'}, kp {kp:g} N.m/rad (P gain {p_gain}): fell={v.fell}, "
                  f"drift at the hand-over {(v.placement_error_m or 0) * 1000:.0f} mm / {v.heading_error_deg or 0:.1f} deg, "
                  f"hand {(v.hand_error_m or 0) * 1000:.1f} mm")
    out["gains"] = gains
    scenes: dict[str, dict[str, Any]] = {}
    header = (f"{'scene':<14}{'robot':<13}{'fell':>6}{'at_s':>7}{'drift_mm':>9}{'place_mm':>9}{'head_deg':>9}"
              f"{'hand_mm':>8}{'point_deg':>10}{'contacts':>9}{'plan_s':>7}{'exec_s':>7}{'track_deg':>10}")
    print(header)

    def fmt(v: Any, scale: float = 1.0, digits: int = 1) -> str:
        return "-" if v is None else f"{v * scale:.{digits}f}"

    def show(name: str, robot: str, r: dict[str, Any]) -> None:
        if not r["planned"]:
            print(f"{name:<14}{robot:<13} not planned: {r['reason']}")
            return
        print(f"{name:<14}{robot:<13}{r['fell']!s:>6}{fmt(r['fell_at_s'], 1, 2):>7}{fmt(r['open_loop_drift_m'], 1e3):>9}"
              f"{fmt(r['placement_error_m'], 1e3):>9}"
              f"{fmt(r['heading_error_deg']):>9}{fmt(r['hand_error_m'], 1e3):>8}{fmt(r['pointing_error_deg']):>10}"
              f"{r['unplanned_contacts']:>9}{r['planned_s']:>7.1f}{r['executed_s']:>7.1f}"
              f"{math.degrees(r['max_tracking_error_rad']):>10.1f}")

    for name in SHIPPED:
        scene = planner.load_scene(shipped_scene(name))
        scenes[name] = {}
        for robot in ROBOTS:
            row, _ = run_scene(scene, robot, args.logs / f"{name}_{robot}.mcap")
            scenes[name][robot] = row
            show(name, robot, row)
    out["scenes"] = scenes
    bar = progress_bar("random scenes", args.quiet)
    jobs = [(args.seed, k, str(args.logs), FEEDFORWARD) for k in range(args.random)]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for row in pool.map(_random_worker, jobs):
            rows.append(row)
            bar(len(rows), len(jobs))
    planned = [r for r in rows if r["planned"]]
    out["random"] = {"n": len(rows), "planned": len(planned), "stood": sum(not r["fell"] for r in planned),
                     "succeeded": sum(r["succeeded"] for r in planned), "runs": rows}
    r = out["random"]
    print(f"random: n {r['n']}, planned {r['planned']}, stood {r['stood']}, succeeded {r['succeeded']}")
    out["seconds"] = time.perf_counter() - t_start
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.json} ({out['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
