"""Benchmark: can the hand tilt toward a cup when it pours? (issue 15, item 2)

    python bench/pour_tilt.py --json PATH [--robots bw_humanoid op3] [--starts N]

Neither shipped robot has a wrist: whatever the hand holds turns with the forearm. The tilt of a pour is measured
as the forearm's direction (elbow to fingertip) below horizontal at the stroke: positive when the hand points down,
into the cup; negative when it points up (a jug tipped back toward the body).

For each robot:

* **examples** -- the tilt of every shipped pour example at its stroke, retargeted onto the robot (the database the
  planner blends);
* **pour_table** -- the shipped scene planned with ``blendwalk plan`` (its plan file is kept beside the JSON), and
  the tilt at its stroke, with the target's height above the shoulder;
* **reachable** -- the largest tilt found among arm postures within the joint limits with the fingertip held at a
  grid of points in front of the shoulder (SLSQP from ``--starts`` random starts per point, the tilt maximised
  subject to the fingertip on the point: a local search, so a lower bound of the true largest), and the arm joints
  of that posture at a limit: there, the limit is what stops a deeper tilt.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import blendwalk  # noqa: E402, F401  (first: it keeps BLAS single-threaded, see blendwalk/__init__.py)

# isort: split
import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

import planner  # noqa: E402
from blendwalk.databases import load_action_database  # noqa: E402

ROBOTS_DIR = ROOT / "configs" / "robots"
# fingertip offsets from the shoulder's centre (m, body frame: forward, left, up) at which the reachable tilt is found
FORWARD_M = (0.10, 0.15, 0.20)
UP_M = (-0.10, -0.05, 0.0, 0.05)
AT_LIMIT_RAD = 1e-3
REACHED_M = 1e-3


def forearm_tilt_deg(robot: planner.Robot, arm: str, poses: np.ndarray) -> float:
    """Degrees below horizontal of the elbow -> fingertip direction, for link poses of one posture."""
    spec = robot.arm(arm)
    elbow = robot.tree.tree_joint_names.index(spec.joint_names[-1]) + 1
    d = poses[spec.end_effector_link, :3, 3] - poses[elbow, :3, 3]
    return float(np.degrees(np.arcsin(-d[2] / np.linalg.norm(d))))


def example_tilts(robot: planner.Robot, arm: str) -> list[float]:
    db = load_action_database(robot, "pour", arm)
    return [forearm_tilt_deg(robot, arm, robot.tree.fk(q)) for q in db.stroke_postures]


def reachable_tilt(robot: planner.Robot, arm: str, offset_m: np.ndarray, starts: int, seed: int) -> dict:  # type: ignore[type-arg]
    tree, spec = robot.tree, robot.arm(arm)
    idx = list(spec.q_indices)
    lo, hi = tree.lower[idx], tree.upper[idx]
    home = robot.home()
    goal = tree.fk(home)[robot.shoulder_centre_link(arm), :3, 3] + offset_m

    def poses(x: np.ndarray) -> np.ndarray:
        q = home.copy()
        q[idx] = x
        return tree.fk(q)

    rng = np.random.default_rng(seed)
    best: tuple[float, np.ndarray] | None = None
    for _ in range(starts):
        r = minimize(lambda x: -forearm_tilt_deg(robot, arm, poses(x)), rng.uniform(lo, hi), method="SLSQP",
                     bounds=list(zip(lo, hi, strict=True)), options={"maxiter": 200},
                     constraints=[{"type": "eq", "fun": lambda x: poses(x)[spec.end_effector_link, :3, 3] - goal}])
        reached = poses(r.x)
        if np.linalg.norm(reached[spec.end_effector_link, :3, 3] - goal) > REACHED_M:
            continue
        tilt = forearm_tilt_deg(robot, arm, reached)
        if best is None or tilt > best[0]:
            best = (tilt, r.x)
    if best is None:
        return {"offset_m": offset_m.tolist(), "reached": False}
    names = list(spec.joint_names)
    at_limit = [n for n, v, a, b in zip(names, best[1], lo, hi, strict=True)
                if v <= a + AT_LIMIT_RAD or v >= b - AT_LIMIT_RAD]
    return {"offset_m": offset_m.tolist(), "reached": True, "max_tilt_deg": best[0],
            "q_arm_rad": dict(zip(names, best[1].tolist(), strict=True)), "at_limit": at_limit}


def pour_table_tilt(robot_name: str, folder: Path) -> dict:  # type: ignore[type-arg]
    """Plan the shipped pour_table with ``blendwalk plan`` and measure the plan file's stroke (the frame whose
    fingertip is nearest the target)."""
    from blendwalk.cli import main as blendwalk_main
    from blendwalk.config import shipped_scene

    plan_file = folder / f"pour_table-{robot_name}.npz"
    code = blendwalk_main(["plan", "pour_table", "--robot", robot_name, "--out", str(plan_file), "--quiet"])
    if code != 0:
        return {"success": False}
    target = planner.load_scene(shipped_scene("pour_table")).target.position_in_world_m
    z = np.load(plan_file)
    robot = planner.load_robot(ROBOTS_DIR / f"{robot_name}.toml")
    tip = robot.arm("right").end_effector_link
    poses = [robot.tree.fk(q, root) for q, root in zip(z["q_rad"], z["root_in_world"], strict=True)]
    stroke = min(poses, key=lambda P: float(np.linalg.norm(P[tip, :3, 3] - target)))
    return {"success": True, "tilt_deg": forearm_tilt_deg(robot, "right", stroke),
            "hand_to_target_m": float(np.linalg.norm(stroke[tip, :3, 3] - target)),
            "target_above_shoulder_m": float(target[2] - stroke[robot.shoulder_centre_link("right"), 2, 3])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=["bw_humanoid", "op3"])
    ap.add_argument("--starts", type=int, default=40, help="SLSQP starts per point (default 40)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "bench" / "pour_tilt.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    out: dict = {"robots": {}}  # type: ignore[type-arg]
    for name in args.robots:
        robot = planner.load_robot(ROBOTS_DIR / f"{name}.toml")
        tilts = example_tilts(robot, "right")
        grid = [reachable_tilt(robot, "right", np.array([f, 0.0, u]), args.starts, args.seed)
                for f in FORWARD_M for u in UP_M]
        table = pour_table_tilt(name, args.json.parent)
        summary = {"min": min(tilts), "median": float(np.median(tilts)), "max": max(tilts),
                   "pointing_down": sum(t > 0 for t in tilts), "n": len(tilts)}
        out["robots"][name] = {"pour_table": table, "example_tilt_deg": summary, "reachable": grid}
        print(f"{name}: {summary['n']} pour examples, forearm tilt at the stroke {summary['min']:.1f} to "
              f"{summary['max']:.1f} deg (median {summary['median']:.1f}; {summary['pointing_down']} point down)")
        if table["success"]:
            print(f"  pour_table planned: forearm tilt {table['tilt_deg']:.1f} deg at the stroke, the target "
                  f"{table['target_above_shoulder_m'] * 100:+.1f} cm from the shoulder's height")
        else:
            print("  pour_table: not planned")
        print(f"  {'forward_m':>9} {'up_m':>6} {'max_tilt_deg':>12}  joints at a limit")
        for g in grid:
            f, _, u = g["offset_m"]
            tilt = f"{g['max_tilt_deg']:12.1f}" if g["reached"] else f"{'unreached':>12}"
            print(f"  {f:9.2f} {u:6.2f} {tilt}  {', '.join(g.get('at_limit', [])) or '-'}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.json} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
