"""Benchmark: whole-body planning (walk to a placement, then act) on the shipped scenes and random ones.

    python bench/whole_body.py --json PATH [--random N] [--seed S]

Shipped scenes: light_switch, point_over, pour_table, as `blendwalk plan` runs them.
Random scenes (seeded): a wall 0.6-2.0 m away at a bearing within +-60 degrees, turned
up to +-30 degrees from facing the robot, with a light switch on its near face at 0.43 m;
0-3 cylinders (radius 5-10 cm, 0.3-0.6 m tall) standing between. The robot (bw_humanoid)
starts at the origin facing +x and must walk there and press the switch. Times are whole
planning calls (A* over the motion graph, the floor-plan guide, the action planner at
each placement, footsteps, the walking pattern and its checks against the servos' drives,
the re-timing of the stand-up and the action); loading the action database, the motion
graph and choosing the gait (cached, once) is not included. Baseline in the same
process: the same random scenes with the floor-plan guide off (plain straight-line
cost-to-go), to show what the guide buys.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import blendwalk  # noqa: E402, F401  (first: it keeps BLAS single-threaded, see blendwalk/__init__.py)

# isort: split
import numpy as np  # noqa: E402

import planner  # noqa: E402
from blendwalk.action import upper_body_links  # noqa: E402
from blendwalk.config import load_robot_config, shipped_scene  # noqa: E402
from blendwalk.databases import load_action_database  # noqa: E402
from blendwalk.limits import joint_drive  # noqa: E402
from blendwalk.locomotion import gait_for, walking_for  # noqa: E402
from blendwalk.progress import progress_bar  # noqa: E402
from planner.whole_body import WholeBodyParams, plan_whole_body  # noqa: E402

SHIPPED = ("light_switch", "point_over", "pour_table")


def random_scene(rng: np.random.Generator, k: int) -> planner.Scene:
    d = rng.uniform(0.6, 2.0)
    bearing = rng.uniform(-math.pi / 3, math.pi / 3)
    centre = d * np.array([math.cos(bearing), math.sin(bearing)])
    facing = bearing + math.pi + rng.uniform(-0.5, 0.5)  # the wall's normal, toward the robot roughly
    normal = np.array([math.cos(facing), math.sin(facing)])
    rpy = np.array([0.0, 0.0, facing])
    wall_pose = planner.make_transform(np.array([*centre, 0.45]), rpy)
    obstacles: list[planner.Obstacle] = [planner.BoxObstacle("wall", wall_pose, np.array([0.04, 0.8, 0.9]))]
    switch_xy = centre + 0.026 * normal + rng.uniform(-0.2, 0.2) * np.array([-normal[1], normal[0]])
    plate_pose = planner.make_transform(np.array([*(switch_xy - 0.006 * normal), 0.43]), rpy)
    obstacles.append(planner.BoxObstacle("plate", plate_pose, np.array([0.012, 0.05, 0.07])))
    target = np.array([*switch_xy, 0.43])
    for c in range(int(rng.integers(0, 4))):
        along = rng.uniform(0.35, max(d - 0.45, 0.4))
        side = rng.uniform(-0.3, 0.3)
        xy = along * np.array([math.cos(bearing), math.sin(bearing)]) + side * np.array([-math.sin(bearing),
                                                                                        math.cos(bearing)])
        h = rng.uniform(0.3, 0.6)
        obstacles.append(planner.CylinderObstacle(f"post{c}", planner.make_transform(np.array([*xy, h / 2])),
                                                  rng.uniform(0.05, 0.1), h))
    return planner.Scene(f"random{k}", tuple(obstacles), planner.Target("press", target, None, "right"),
                         planner.Placement(0.0, 0.0, 0.0), ROOT / "configs" / "robots" / "bw_humanoid.toml")


class Planner:
    """Everything loaded once per robot and action (as a long-running tool would keep it): the robot with its
    servos' limits and drives, the gait its joints can follow, the walking data, the databases."""

    def __init__(self, robot_name: str = "bw_humanoid") -> None:
        cfg = load_robot_config(robot_name)
        self.robot = cfg.robot
        self.drive = joint_drive(cfg)
        self.gait = gait_for(self.robot, self.drive)
        self.walking = walking_for(self.robot)
        self.dbs: dict[tuple[str, str], planner.ActionDatabase] = {}

    def plan(self, scene: planner.Scene, params: WholeBodyParams) -> tuple[bool, float, int, str]:
        arm = scene.target.arm or "right"
        key = (scene.target.action, arm)
        if key not in self.dbs:
            self.dbs[key] = load_action_database(self.robot, *key)
        t0 = time.perf_counter()
        body = planner.CollisionChecker(self.robot, scene.obstacles, self_collision=False)
        upper = planner.CollisionChecker(self.robot, body.obstacle_set, links=upper_body_links(self.robot))
        w = self.walking
        start = (scene.start.x_m, scene.start.y_m, scene.start.yaw_rad)
        wb = plan_whole_body(self.robot, self.dbs[key], body, upper, scene.target.position_in_world_m, start,
                             w.graph if w else None, w.paths if w else None, w.transforms if w else None,
                             replace(params, gait=self.gait), successors=w.successors if w else None,
                             arm_cycle=w.arm_cycle if w else None, drive=self.drive)
        return wb.success, time.perf_counter() - t0, wb.placements_tried, wb.reason


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--random", type=int, default=100, help="random scenes (default 100)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--no-baseline", action="store_true", help="skip the run without the floor-plan guide")
    args = ap.parse_args()
    runner = Planner("bw_humanoid")
    robot = runner.robot
    params = WholeBodyParams()
    runner.plan(planner.load_scene(shipped_scene("light_switch")), params)  # warm up: compiled kernels, caches
    out: dict[str, object] = {"seed": args.seed, "robot": robot.name, "time_limit_s": params.time_limit_s}
    scenes: dict[str, dict[str, float]] = {}
    print(f"{'scene':<14} {'solved':>6} {'time_s':>7} {'placements':>10}")
    for name in SHIPPED:
        scene = planner.load_scene(shipped_scene(name))
        ok, t, tried, _ = runner.plan(scene, params)
        scenes[name] = {"solved": bool(ok), "time_s": t, "placements": tried}
        print(f"{name:<14} {ok!s:>6} {t:>7.3f} {tried:>10}")
    out["scenes"] = scenes
    variants = [("random", params)] + ([] if args.no_baseline else [("random_no_guide",
                                                                        WholeBodyParams(floor_guide=False))])
    for label, prm in variants:
        rng = np.random.default_rng(args.seed)
        rows = []
        reasons: dict[str, int] = {}
        failures: list[dict[str, object]] = []  # each failed scene's whole reason (what its placements failed on)
        bar = progress_bar(f"{label:<16}", args.quiet)
        for k in range(args.random):
            ok, t, tried, why = runner.plan(random_scene(rng, k), prm)
            rows.append((ok, t, tried))
            if not ok:
                key = why.split(" after ")[0].split(" (")[0]
                reasons[key] = reasons.get(key, 0) + 1
                failures.append({"scene": k, "reason": why})
            bar(k + 1, args.random)
        times = np.array([r[1] for r in rows])
        solved = np.array([r[0] for r in rows])
        out[label] = {"solved_rate": float(solved.mean()), "median_s": float(np.median(times)),
                      "p95_s": float(np.percentile(times, 95)), "median_solved_s": float(np.median(times[solved]))
                      if solved.any() else float("nan"), "mean_placements": float(np.mean([r[2] for r in rows])),
                      "failure_reasons": reasons, "failures": failures, "scenes": args.random}
        r = out[label]
        assert isinstance(r, dict)
        print(f"{label:<16} solved {r['solved_rate']:.2f}  median {r['median_s']:.3f} s  p95 {r['p95_s']:.3f} s  "
              f"median solved {r['median_solved_s']:.3f} s  placements {r['mean_placements']:.1f}  failures {reasons}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
