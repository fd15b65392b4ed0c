"""Benchmark: the blending-space action planner against OMPL's RRT-Connect on random problems.

    python bench/action_planner.py --trials N --seed S --json PATH [--budget-ms B]

Each trial: a target drawn inside the reach of the 36-example pointing database (the
hand of a random convex blend of an example and its neighbours), then one obstacle
drawn from a set of meshes (about 5,000 triangles in all) at a random pose chosen so
that it crosses the inverse-blended motion M(w_g) while q_a (rest) and q_g stay free.
The same trial is also tried with the obstacle at a uniformly random pose to count how
often inverse blending alone would have sufficed.

Ours: ``planner.plan_action`` (N_max = 500, the time budget). Baseline: OMPL RRT-Connect
(``pip install ompl``; bench only) in the acting arm's joint space from q_a to q_g with
the same collision checker and the same time budget; its path is timed uniformly over
the same duration. Metrics (DESIGN.md section 9) over the reach [t_a, t_g].
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import blendwalk  # noqa: E402, F401  (first: it keeps BLAS single-threaded, see blendwalk/__init__.py)

# isort: split
import numpy as np  # noqa: E402

import planner  # noqa: E402
from blendwalk.databases import load_action_database  # noqa: E402
from blendwalk.progress import progress_bar  # noqa: E402
from planner.actions.action_planner import ActionPlan, PlannerParams, plan_action  # noqa: E402
from planner.actions.metrics import motion_quality  # noqa: E402

UPPER_BODY = ["r_upper_arm", "r_forearm", "r_hand", "l_upper_arm", "l_forearm", "l_hand", "head"]
PLACEMENT_ATTEMPTS = 60
WARM_SEED_OFFSET = 10_000  # warm-up problems come from their own stream, never the timed ones
WARM_PROBLEMS = 8  # at least this many, and one where the fallback ran
WARM_PROBLEMS_MAX = 60


def meshes() -> list[tuple[np.ndarray, np.ndarray]]:
    import open3d as o3d

    out = []
    for mesh in (o3d.geometry.TriangleMesh.create_torus(0.045, 0.015, 40, 20),
                 o3d.geometry.TriangleMesh.create_sphere(0.04, 20),
                 o3d.geometry.TriangleMesh.create_box(0.05, 0.09, 0.03).subdivide_midpoint(3),
                 o3d.geometry.TriangleMesh.create_cylinder(0.025, 0.12, 40, 4),
                 o3d.geometry.TriangleMesh.create_cone(0.04, 0.09, 40, 4)):
        v = np.asarray(mesh.vertices)
        out.append((v - 0.5 * (v.min(0) + v.max(0)), np.asarray(mesh.triangles)))
    return out


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])



@dataclass(frozen=True)
class Problem:
    """One trial: the target, its inverse blending, the checker with the obstacle crossing M(w_g) (None when no
    placement was found), and whether inverse blending alone would have sufficed with an obstacle at random."""

    target: np.ndarray
    ib: planner.InverseBlendResult
    checker: planner.CollisionChecker | None
    ib_alone: bool


def draw_problems(robot: planner.Robot, db: planner.ActionDatabase, shapes: list[tuple[np.ndarray, np.ndarray]],
                  grids: list[planner.SdfGrid], seed: int) -> Iterator[Problem]:
    """The bench's trials, drawn from ``seed`` one after the other (the same sequence for every caller)."""
    rng = np.random.default_rng(seed)
    q_a = robot.home()
    eef = robot.arm(db.arm).end_effector_link
    while True:
        near = db.nearest(db.reached_m[rng.integers(db.n_examples)], 4)
        w = np.zeros(db.n_examples)
        w[near] = rng.dirichlet(np.ones(len(near)))
        target = robot.tree.fk(w @ db.stroke_postures)[eef, :3, 3]
        ib = planner.inverse_blend(db, robot, target)
        motion = db.blend(ib.weights)[: db.stroke_frame + 1]
        hand_path = robot.tree.fk_batch(motion)[:, eef, :3, 3]
        # obstacle at random (does inverse blending alone succeed?)
        k = int(rng.integers(len(shapes)))
        pose = np.eye(4)
        pose[:3, :3] = random_rotation(rng)
        pose[:3, 3] = rng.uniform([-0.05, -0.35, 0.0], [0.35, 0.2, 0.5])
        obstacle = planner.MeshObstacle("obstacle", pose, *shapes[k])
        chk = planner.CollisionChecker(robot, planner.ObstacleSet.from_obstacles([obstacle], {0: grids[k]}),
                                       links=UPPER_BODY)
        ib_alone = not chk.collides_batch(motion).any()
        # obstacle crossing the blended motion, q_a and q_g free
        checker = None
        for _ in range(PLACEMENT_ATTEMPTS):
            k = int(rng.integers(len(shapes)))
            frame = int(rng.integers(int(0.25 * len(motion)), int(0.8 * len(motion))))
            pose = np.eye(4)
            pose[:3, :3] = random_rotation(rng)
            pose[:3, 3] = hand_path[frame] + rng.normal(scale=0.02, size=3)
            obstacle = planner.MeshObstacle("obstacle", pose, *shapes[k])
            chk = planner.CollisionChecker(robot, planner.ObstacleSet.from_obstacles([obstacle], {0: grids[k]}),
                                           links=UPPER_BODY)
            hits = chk.collides_batch(motion)
            if hits.any() and not hits[0] and not hits[-1] and not chk.collides(q_a):
                checker = chk
                break
        yield Problem(target, ib, checker, ib_alone)


def rrt_connect(robot: planner.Robot, checker: planner.CollisionChecker, q_a: np.ndarray, q_g: np.ndarray,
                arm_idx: list[int], budget_s: float) -> tuple[np.ndarray | None, float]:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_WARN)  # (its per-call progress lines would bury the table)

    n = len(arm_idx)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i, j in enumerate(arm_idx):
        bounds.setLow(i, float(robot.tree.lower[j]))
        bounds.setHigh(i, float(robot.tree.upper[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    base_q = q_a.copy()

    def valid(state) -> bool:  # type: ignore[no-untyped-def]
        q = base_q.copy()
        for i, j in enumerate(arm_idx):
            q[j] = state[i]
        return not checker.collides(q)

    ss.setStateValidityChecker(valid)
    ss.getSpaceInformation().setStateValidityCheckingResolution(0.01)
    start, goal = space.allocState(), space.allocState()
    for i, j in enumerate(arm_idx):
        start[i], goal[i] = float(q_a[j]), float(q_g[j])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    t0 = time.perf_counter()
    solved = ss.solve(budget_s)
    elapsed = time.perf_counter() - t0
    if not solved or not ss.haveExactSolutionPath():
        return None, elapsed
    path = ss.getSolutionPath()
    pts = np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])
    return pts, elapsed


def resample_path(points: np.ndarray, n: int) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, points[:, i]) for i in range(points.shape[1])], axis=1)


def run_ours(robot: planner.Robot, db: planner.ActionDatabase, checker: planner.CollisionChecker, target: np.ndarray,
             q_a: np.ndarray, params: PlannerParams, trial: int, dt: float) -> tuple[dict[str, float], ActionPlan]:
    t0 = time.perf_counter()
    plan = plan_action(robot, db, checker, target, q_a=q_a, params=params, seed=trial)
    ms = (time.perf_counter() - t0) * 1e3
    row: dict[str, float] = {"solved": float(plan.success), "ms": ms, "fallback": float(plan.fallback),
                             "ms_ib": plan.stats.ms_inverse_blending, "ms_initial": plan.stats.ms_initial_check,
                             "ms_search": plan.stats.ms_search, "ms_output": plan.stats.ms_output,
                             "ms_fallback": plan.stats.ms_fallback,
                             "expansions": plan.stats.expansions, "node_checks": plan.stats.node_checks,
                             "edge_samples": plan.stats.edge_samples, "connections": plan.stats.connections_tried}
    if plan.success:
        reach = plan.q[: plan.stroke_index + 1]
        mq = motion_quality(robot, db, reach, dt, plan.hand_goal_m)
        row.update(precision_mm=mq.precision_mm, example_distance=mq.example_distance_mean, ldlj=mq.ldlj,
                   corr=mq.velocity_profile_corr)
    return row, plan


def summarise(rows: list[dict[str, float]], trials: int) -> dict[str, float]:
    solved = [r for r in rows if r["solved"]]
    failed = [r for r in rows if not r["solved"]]

    def mean(key: str, rs: list[dict[str, float]]) -> float:
        vals = [r[key] for r in rs if np.isfinite(r.get(key, np.nan))]
        return float(np.mean(vals)) if vals else float("nan")

    phases = {f"mean_{k}": mean(k, rows) for k in ("ms_ib", "ms_initial", "ms_search", "ms_output", "ms_fallback",
                                                       "expansions", "node_checks", "edge_samples", "connections")
              if any(k in r for r in rows)}
    return {**{"solved_rate": len(solved) / max(trials, 1), "mean_solved_ms": mean("ms", solved),
            "median_solved_ms": float(np.median([r["ms"] for r in solved])) if solved else float("nan"),
            "mean_failed_ms": mean("ms", failed), "precision_mm": mean("precision_mm", solved),
            "example_distance_mean": mean("example_distance", solved), "ldlj_mean": mean("ldlj", solved),
            "velocity_profile_corr": mean("corr", solved), "fallback_rate": mean("fallback", rows)}, **phases}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--budget-ms", type=float, default=50.0, help="time budget per planning call (both planners)")
    ap.add_argument("--no-rrt", action="store_true", help="skip the OMPL baseline")
    ap.add_argument("--no-fallback", action="store_true", help="skip ours with the joint-space fallback")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--examples", type=Path, default=None,
                    help="a folder of example clips (<folder>/point/*.bvh) instead of the shipped ones")
    ap.add_argument("--n-max", type=int, default=500, help="N_max, the expansion limit (default 500, the paper's)")
    args = ap.parse_args()

    robot = planner.load_robot(ROOT / "configs" / "robots" / "bw_humanoid.toml")
    db = load_action_database(robot, "point", "right", folder=args.examples)
    arm = robot.arm("right")
    arm_idx = list(arm.q_indices)
    eef = arm.end_effector_link
    shapes = meshes()
    probes = [planner.MeshObstacle(f"m{i}", np.eye(4), v, f) for i, (v, f) in enumerate(shapes)]
    grids = [p.bake() for p in probes]
    triangles = sum(len(f) for _, f in shapes)
    q_a = robot.home()
    params = PlannerParams(time_limit_s=args.budget_ms / 1e3, n_max=args.n_max)
    budget_s = args.budget_ms / 1e3
    dt = db.frame_time_s / params.samples_per_frame
    # warm up (compile or load the compiled kernels) on a problem that needs the search
    warm_target = db.reached_m[0]
    warm_path = robot.tree.fk_batch(db.blend(planner.inverse_blend(db, robot, warm_target).weights))[:, eef, :3, 3]
    warm = planner.SphereObstacle("warm", planner.make_transform(warm_path[db.stroke_frame // 2]), 0.03)
    plan_action(robot, db, planner.CollisionChecker(robot, [warm], links=UPPER_BODY), warm_target, seed=0,
                params=PlannerParams(n_max=20))
    fallback_params = replace(params, joint_fallback=True)
    # and on problems like the trials' (mesh obstacles, search, fallback) from another seed, until every path has
    # run: numba compiles a kernel per argument type on first use, and a cold cache must not land in the figures
    t_warm = time.perf_counter()
    warm_problems = draw_problems(robot, db, shapes, grids, args.seed + WARM_SEED_OFFSET)
    warmed = fell_back = 0
    while warmed < WARM_PROBLEMS or not fell_back:
        problem = next(warm_problems)
        if problem.checker is None:
            continue
        warmed += 1
        plan = run_ours(robot, db, problem.checker, problem.target, q_a, params, -1, dt)[1]
        if not plan.success:
            fell_back += run_ours(robot, db, problem.checker, problem.target, q_a, fallback_params, -1, dt)[1].success
        if warmed >= WARM_PROBLEMS_MAX:
            break
    warm_up_s = time.perf_counter() - t_warm
    bar = progress_bar("trials", args.quiet)
    ours_rows, rrt_rows, fallback_rows = [], [], []
    reasons: dict[str, int] = {}
    ib_alone = 0
    placed = 0
    problems = draw_problems(robot, db, shapes, grids, args.seed)
    for trial in range(args.trials):
        problem = next(problems)
        ib_alone += problem.ib_alone
        checker, target, ib = problem.checker, problem.target, problem.ib
        if checker is None:
            bar(trial + 1, args.trials)
            continue
        placed += 1
        row, plan = run_ours(robot, db, checker, target, q_a, params, trial, dt)
        ours_rows.append(row)
        if not plan.success:
            why = re.sub(r"[0-9.]+ s\b", "# s", plan.reason.split(" after ")[0].split(" (")[0])
            reasons[why] = reasons.get(why, 0) + 1
        if not args.no_fallback:
            # with the fallback on, a call whose blending search succeeds is the very same call: its row is reused
            rep_row = row if plan.success else run_ours(robot, db, checker, target, q_a, fallback_params, trial, dt)[0]
            fallback_rows.append(rep_row)
        if not args.no_rrt:
            q_g = ib.weights @ db.stroke_postures
            q_start = q_a.copy()
            q_goal = q_start.copy()
            q_goal[arm_idx] = q_g[arm_idx]
            pts, elapsed = rrt_connect(robot, checker, q_start, q_goal, arm_idx, budget_s)
            rrow: dict[str, float] = {"solved": float(pts is not None), "ms": elapsed * 1e3}
            if pts is not None:
                n = db.stroke_frame * params.samples_per_frame + 1
                reach = np.tile(q_start, (n, 1))
                reach[:, arm_idx] = resample_path(pts, n)
                mq = motion_quality(robot, db, reach, dt, robot.tree.fk(q_goal)[eef, :3, 3])
                rrow.update(precision_mm=mq.precision_mm, example_distance=mq.example_distance_mean, ldlj=mq.ldlj,
                            corr=mq.velocity_profile_corr)
            rrt_rows.append(rrow)
        bar(trial + 1, args.trials)
    out = {"trials": placed, "trials_drawn": args.trials, "seed": args.seed, "budget_ms": args.budget_ms,
           "warm_up_s": warm_up_s, "warm_up_problems": warmed,
           "triangles": triangles, "inverse_blending_alone_rate": ib_alone / max(args.trials, 1),
           "ours": summarise(ours_rows, placed), "ours_failure_reasons": reasons,
           "rrtconnect": summarise(rrt_rows, placed) if rrt_rows else {},
           "ours_fallback": summarise(fallback_rows, placed) if fallback_rows else {},
           "ours_fallback_only": summarise([r for r in fallback_rows if r.get("fallback")],
                                                  sum(1 for r in fallback_rows if r.get("fallback")))
           if fallback_rows else {}}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"action planner: {placed} trials (seed {args.seed}), one mesh obstacle of {triangles} triangles in all, "
          f"budget {args.budget_ms:g} ms; inverse blending alone with a random obstacle: "
          f"{out['inverse_blending_alone_rate']:.1%}")
    columns = [c for c in ("ours", "rrtconnect", "ours_fallback", "ours_fallback_only") if out[c]]
    names = {"ours_fallback": "ours+fallback", "ours_fallback_only": "fallback only"}
    print(f"{'metric':<24}" + "".join(f"{names.get(c, c):>16}" for c in columns))
    for key in out["ours"]:
        cells = [out[c].get(key) for c in columns]
        print(f"{key:<24}" + "".join(f"{v:>16.3f}" if isinstance(v, float) else f"{'':>16}" for v in cells))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
