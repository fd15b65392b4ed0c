"""Benchmark: inverse blending on the 36-example pointing database of the default robot.

    python bench/inverse_blending.py --targets N --json PATH [--seed S] [--k K]

Targets inside the examples' reach: the hand position of a random convex blend
(Dirichlet weights) of an example and its 3 nearest neighbours. Each call is the whole
``planner.inverse_blend`` (nearest examples, initial weights, the compiled solver).
Baseline in the same process: the same targets solved with SciPy's SLSQP on the same
objective (weights on the simplex), to show what the compiled solver buys.
Also times loading the cached database (target: well under 100 ms).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import planner  # noqa: E402
from blendwalk.databases import load_action_database  # noqa: E402


def slsqp(db: planner.ActionDatabase, robot: planner.Robot, target: np.ndarray, k: int) -> float:
    used = db.nearest(target, k)
    Qg = db.stroke_postures[used]
    eef = robot.arm(db.arm).end_effector_link
    d = np.linalg.norm(db.reached_m[used] - target, axis=1)
    w0 = 1 / (d + 1e-6)
    w0 /= w0.sum()

    def f(w: np.ndarray) -> float:
        return float(np.sum((robot.tree.fk(w @ Qg)[eef, :3, 3] - target) ** 2))

    res = minimize(f, w0, method="SLSQP", bounds=[(0, 1)] * len(used),
                   constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1}], options={"ftol": 1e-14, "maxiter": 200})
    return float(np.sqrt(f(res.x)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--targets", type=int, default=1000)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--k", type=int, default=planner.actions.inverse_blending.DEFAULT_K)
    ap.add_argument("--baseline-targets", type=int, default=100, help="targets for the SLSQP baseline (slow)")
    args = ap.parse_args()

    robot = planner.load_robot(ROOT / "configs" / "robots" / "bw_humanoid.toml")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        db = load_action_database(robot, "point", "right", cache_dir=Path(tmp))
        build_s = time.perf_counter() - t0
        loads = []
        for _ in range(5):
            t0 = time.perf_counter()
            load_action_database(robot, "point", "right", cache_dir=Path(tmp))
            loads.append(time.perf_counter() - t0)
    rng = np.random.default_rng(args.seed)
    eef = robot.arm("right").end_effector_link
    targets = []
    for _ in range(args.targets):
        near = db.nearest(db.reached_m[rng.integers(db.n_examples)], 4)
        w = np.zeros(db.n_examples)
        w[near] = rng.dirichlet(np.ones(len(near)))
        targets.append(robot.tree.fk(w @ db.stroke_postures)[eef, :3, 3])
    planner.inverse_blend(db, robot, targets[0], k=args.k)  # compile
    times, residuals = [], []
    for t in targets:
        t0 = time.perf_counter()
        res = planner.inverse_blend(db, robot, t, k=args.k)
        times.append(time.perf_counter() - t0)
        residuals.append(res.residual_m)
    times_ms = np.array(times) * 1e3
    residuals_a = np.array(residuals)
    base_times, base_res = [], []
    for t in targets[: args.baseline_targets]:
        t0 = time.perf_counter()
        base_res.append(slsqp(db, robot, t, args.k))
        base_times.append(time.perf_counter() - t0)
    out = {
        "n": args.targets, "k": args.k, "seed": args.seed,
        "median_ms": float(np.median(times_ms)), "p95_ms": float(np.percentile(times_ms, 95)),
        "hit_rate": float(np.mean(residuals_a <= 0.001)),
        "median_residual_mm": float(np.median(residuals_a) * 1e3),
        "baseline_slsqp_median_ms": float(np.median(base_times) * 1e3),
        "baseline_slsqp_hit_rate": float(np.mean(np.array(base_res) <= 0.001)),
        "speedup_vs_slsqp": float(np.median(base_times) * 1e3 / np.median(times_ms)),
        "db_build_s": build_s, "db_cached_load_ms": float(np.median(loads) * 1e3),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"inverse blending: 36-example pointing database, bw_humanoid right arm, {args.targets} targets, k={args.k}")
    print(f"{'metric':<28}{'value':>12}")
    for key, v in out.items():
        print(f"{key:<28}{v:>12.4f}" if isinstance(v, float) else f"{key:<28}{v:>12}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
