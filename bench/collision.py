"""Benchmark: collision checks of the default robot's arm against a ~5,000-triangle scene.

    python bench/collision.py --json out/bench/collision.json [--configs N] [--seed S]

Measures, per configuration (median over repeats):
  * ``single_config_us``: one ``CollisionChecker.collides(q)`` call (FK + arm capsules
    against the scene + the arm's self-collision pairs) from Python;
  * ``batched_config_us``: ``collides_batch(Q)`` over N configurations, divided by N;
  * ``fk_single_us``: one forward-kinematics call of the whole robot;
  * ``exact_config_us``: the exact checker (open3d distance queries), batched, per configuration.
The exact checker is the baseline in the same process: the ratios say what the
compiled, grid-based path buys.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import planner  # noqa: E402


def scene_meshes() -> list[planner.Obstacle]:
    """A torus, a sphere and a box-shaped shelf in front of the robot: about 5,000 triangles."""
    import open3d as o3d

    torus = o3d.geometry.TriangleMesh.create_torus(torus_radius=0.06, tube_radius=0.02, radial_resolution=60,
                                                   tubular_resolution=24)
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.05, resolution=18)
    shelf = o3d.geometry.TriangleMesh.create_box(0.08, 0.3, 0.02).subdivide_midpoint(3)
    placed = [(torus, (0.14, -0.10, 0.36), (0.0, 1.2, 0.0)), (sphere, (0.16, 0.05, 0.30), (0.0, 0.0, 0.0)),
              (shelf, (0.10, -0.25, 0.22), (0.0, 0.0, 0.0))]
    out: list[planner.Obstacle] = []
    for i, (mesh, xyz, rpy) in enumerate(placed):
        out.append(planner.MeshObstacle(f"mesh{i}", planner.make_transform(np.array(xyz), np.array(rpy)),
                                        np.asarray(mesh.vertices), np.asarray(mesh.triangles)))
    return out


def median_us(fn, repeats: int, per: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / per * 1e6)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, required=True, help="where to write the results")
    ap.add_argument("--configs", type=int, default=2000, help="configurations per batch (default 2000)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    robot = planner.load_robot(ROOT / "configs" / "robots" / "bw_humanoid.toml")
    obstacles = scene_meshes()
    triangles = sum(o.triangle_count for o in obstacles)
    t0 = time.perf_counter()
    arm = robot.arm("right")
    arm_links = ["r_upper_arm", "r_forearm", "r_hand"]
    checker = planner.CollisionChecker(robot, obstacles, robot.base_pose(), links=arm_links)
    bake_s = time.perf_counter() - t0

    rng = np.random.default_rng(args.seed)
    Q = np.tile(robot.home(), (args.configs, 1))
    idx = list(arm.q_indices)
    Q[:, idx] = rng.uniform(robot.tree.lower[idx], robot.tree.upper[idx], size=(args.configs, len(idx)))
    colliding = checker.collides_batch(Q)  # also compiles
    checker.collides(Q[0])
    robot.tree.fk(Q[0])

    n_single = min(args.configs, 1000)

    def singles() -> None:
        for k in range(n_single):
            checker.collides(Q[k])

    def fks() -> None:
        for k in range(n_single):
            robot.tree.fk(Q[k])

    n_exact = 100
    results = {
        "single_config_us": median_us(singles, 7, n_single),
        "batched_config_us": median_us(lambda: checker.collides_batch(Q), 7, args.configs),
        "fk_single_us": median_us(fks, 7, n_single),
        "exact_config_us": median_us(lambda: checker.exact_clearance(Q[:n_exact]), 3, n_exact),
    }
    exact = checker.exact_collides(Q[:500])
    results.update({
        "exact_over_batched": results["exact_config_us"] / results["batched_config_us"],
        "triangles": triangles,
        "configs": args.configs,
        "colliding_share": float(colliding.mean()),
        "fast_misses_exact": int(np.sum(exact & ~colliding[:500])),
        "fast_false_alarms_share": float(np.mean(~exact & colliding[:500])),
        "grid_bake_s": bake_s,
        "seed": args.seed,
        "machine": f"{platform.machine()}, {platform.python_version()}",
    })
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2))
    print(f"collision benchmark: bw_humanoid right arm vs {triangles} triangles, {args.configs} configurations")
    print(f"{'metric':<26}{'value':>14}")
    for key in ("single_config_us", "batched_config_us", "fk_single_us", "exact_config_us", "exact_over_batched",
                "colliding_share", "fast_misses_exact", "fast_false_alarms_share", "grid_bake_s"):
        v = results[key]
        print(f"{key:<26}{v:>14.3f}" if isinstance(v, float) else f"{key:<26}{v:>14}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
