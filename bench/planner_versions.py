"""Benchmark: this checkout's action planner against the one of another commit, in one process.

    python bench/planner_versions.py --base COMMIT --json PATH [--trials N] [--seed S]

The planner package of COMMIT (``git archive``) is imported a second time under another name
(its imports are relative, so it runs unchanged beside this one) and both plan every trial of
the planner bench (bench/action_planner.py's problems, same seed), in alternating order, so the
machine's noise falls on both alike. Reported: each one's solved rate and mean solved time, the
ratio of their mean times over the trials both solved, and how many plans are identical joint
for joint (a change meant only to be faster should keep them all) with the largest difference.
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import blendwalk  # noqa: E402, F401  (first: it keeps BLAS single-threaded, see blendwalk/__init__.py)

# isort: split
import numpy as np  # noqa: E402
from action_planner import draw_problems, meshes  # noqa: E402

import planner  # noqa: E402
from blendwalk.databases import load_action_database  # noqa: E402
from blendwalk.progress import progress_bar  # noqa: E402
from planner.actions.action_planner import PlannerParams, plan_action  # noqa: E402
from planner.actions.action_spec import action_names, action_spec  # noqa: E402

BASE_PACKAGE = "planner_base"
WARM_TRIALS = 10
WARM_TRIALS_MAX = 200
WARM_SEED_OFFSET = 10_000  # warm-up problems come from their own stream, never the timed ones


def import_base(commit: str, into: Path) -> Any:
    """The planner package at ``commit``, imported as BASE_PACKAGE from ``into``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", commit, "planner"],
                             check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    (into / "planner").rename(into / BASE_PACKAGE)
    sys.path.insert(0, str(into))
    base = importlib.import_module(BASE_PACKAGE)
    spec_module = importlib.import_module(f"{BASE_PACKAGE}.actions.action_spec")
    for name in action_names():  # the actions this checkout registered from their action.toml files
        spec_module.register_action(action_spec(name))
    return base


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the commit to compare against (any name git knows)")
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--budget-ms", type=float, default=50.0, help="time budget per planning call")
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args()

    robot = planner.load_robot(ROOT / "configs" / "robots" / "bw_humanoid.toml")
    db = load_action_database(robot, "point", "right")
    shapes = meshes()
    grids = [planner.MeshObstacle(f"m{i}", np.eye(4), v, f).bake() for i, (v, f) in enumerate(shapes)]
    q_a = robot.home()
    problems = []
    drawn = draw_problems(robot, db, shapes, grids, args.seed)
    while len(problems) < args.trials:
        p = next(drawn)
        if p.checker is not None:
            problems.append(p)
    with tempfile.TemporaryDirectory() as tmp:
        base = import_base(args.base, Path(tmp))
        base_plan = importlib.import_module(f"{BASE_PACKAGE}.actions.action_planner")
        planners = {"this": (plan_action, PlannerParams(time_limit_s=args.budget_ms / 1e3)),
                    "base": (base_plan.plan_action, base_plan.PlannerParams(time_limit_s=args.budget_ms / 1e3))}
        # warm up on problems of another seed until both have solved WARM_TRIALS and failed once (a failing search
        # runs the paths a solved one skips): numba compiles on first use, the base's copy has no cache at all
        warm = draw_problems(robot, db, shapes, grids, args.seed + WARM_SEED_OFFSET)
        solved_warm = {name: 0 for name in planners}
        failed_warm = {name: 0 for name in planners}
        for _ in range(WARM_TRIALS_MAX):
            p = next(warm)
            if p.checker is None:
                continue
            for name, (fn, prm) in planners.items():
                ok = fn(robot, db, p.checker, p.target, q_a=q_a, params=prm, seed=0).success
                solved_warm[name] += ok
                failed_warm[name] += not ok
            if min(solved_warm.values()) >= WARM_TRIALS and min(failed_warm.values()) >= 1:
                break
        rows: dict[str, list[tuple[bool, float]]] = {"this": [], "base": []}
        identical, largest = 0, 0.0
        bar = progress_bar("trials", args.quiet)
        for i, p in enumerate(problems):
            order = ["this", "base"] if i % 2 == 0 else ["base", "this"]
            plans = {}
            for name in order:
                fn, prm = planners[name]
                t0 = time.perf_counter()
                plans[name] = fn(robot, db, p.checker, p.target, q_a=q_a, params=prm, seed=i)
                rows[name].append((bool(plans[name].success), (time.perf_counter() - t0) * 1e3))
            a, b = plans["this"], plans["base"]
            if a.success == b.success and (not a.success or a.q.shape == b.q.shape):
                d = float(np.abs(a.q - b.q).max()) if a.success else 0.0
                identical += d == 0.0
                largest = max(largest, d)
            else:
                largest = float("inf")
            bar(i + 1, len(problems))
        del base
    out: dict[str, Any] = {"base": args.base, "trials": len(problems), "seed": args.seed}
    solved = {k: np.array([s for s, _ in v]) for k, v in rows.items()}
    ms = {k: np.array([t for _, t in v]) for k, v in rows.items()}
    both = solved["this"] & solved["base"]
    for k in rows:
        out[k] = {"solved_rate": float(solved[k].mean()), "mean_solved_ms": float(ms[k][solved[k]].mean())}
    out["ratio_this_to_base"] = float(ms["this"][both].mean() / ms["base"][both].mean())
    out["identical_plans"] = identical
    out["largest_joint_difference_rad"] = largest
    print(f"{'':<6}{'solved':>8}{'mean solved ms':>16}")
    for k in rows:
        print(f"{k:<6}{out[k]['solved_rate']:>8.3f}{out[k]['mean_solved_ms']:>16.3f}")
    print(f"this / base (trials both solved): {out['ratio_this_to_base']:.3f}; identical plans {identical} of "
          f"{len(problems)}, largest joint difference {largest:.3g} rad")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
