"""Benchmark: how many of the action-planner bench's problems the blending space can solve at all.

    python bench/blend_space_ceiling.py --trials N --seed S --json PATH

The same trials as ``bench/action_planner.py`` (same seed, same sequence). Each failure of
``plan_action`` (N_max = 500) is examined in the space the planner searches, postures
q(w, t) = frame t of M(w) with convex weights w and time running forward:

* **blocked** (the planner stopped early: every example collides on its own at some frame):
  ``--blends`` random convex weight vectors (Dirichlet with concentrations 0.1, 0.3 and 1,
  and mixes of two examples) are checked at each such frame; the failure is *confirmed*
  when at some frame none of them is free;
* **no connection** within N_max: a dense search of the same space, independent of the
  planner's sampling. Time is cut into layers at the check resolution; each layer holds
  the same ~2,100 weight vectors (w_g, the 36 examples, every pair of examples mixed
  1:3, 1:1 and 3:1, w_g mixed with each example, 100 Dirichlet(0.3) draws); a node is
  reached when it is free and the edge from a reached node of the previous layer whose
  weights differ by at most ``--l1`` (L1) is free, checked as the planner checks edges.
  The problem counts as solvable when w_g is reached at t_g.

The dense search is a discretisation, so "not found" is evidence, not proof. As a check
of its reach it is also run on ``--check-solved`` problems the planner did solve with a
search. The estimate of the ceiling is (solved + failures the dense search solves) / trials.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import blendwalk  # noqa: E402, F401  (first: it keeps BLAS single-threaded, see blendwalk/__init__.py)

# isort: split
import numpy as np  # noqa: E402
from action_planner import draw_problems, meshes  # noqa: E402
from numba import njit  # noqa: E402
from scipy.spatial.distance import cdist  # noqa: E402

import planner  # noqa: E402
from blendwalk.databases import load_action_database  # noqa: E402
from blendwalk.progress import progress_bar  # noqa: E402
from planner.actions.action_planner import PlannerParams, plan_action  # noqa: E402
from planner.actions.blend_search import _edge_free, _posture  # noqa: E402  (the planner's own posture and edge check)
from planner.collision.moving_check import collides_moving  # noqa: E402

DIRICHLET_NODES = 100
MIX_SHARES = (0.25, 0.5, 0.75)


@njit(cache=True)
def _free_count(md, W, t, cA):  # pragma: no cover - compiled
    poses = cA[0].copy()
    scratch = np.empty((3, 4))
    q = np.empty(md[4].shape[0])
    n = 0
    for i in range(W.shape[0]):
        _posture(md, W[i], t, q)
        if not collides_moving(q, cA, poses, scratch):
            n += 1
    return n


@njit(cache=True)
def _reach_layers(md, S, times, nbr_ptr, nbr_idx, step, cA, start):  # pragma: no cover - compiled
    """reach[l, i]: node S[i] at times[l] is reachable from (S[start], times[0]) through free nodes and edges."""
    K = S.shape[0]
    L = times.shape[0]
    poses = cA[0].copy()
    scratch = np.empty((3, 4))
    q = np.empty(md[4].shape[0])
    w = np.empty(S.shape[1])
    counters = np.zeros(6, np.int64)
    free = np.zeros((L, K), np.bool_)
    for layer in range(L):
        for i in range(K):
            _posture(md, S[i], times[layer], q)
            free[layer, i] = not collides_moving(q, cA, poses, scratch)
    reach = np.zeros((L, K), np.bool_)
    reach[0, start] = free[0, start]
    for layer in range(L - 1):
        for i in range(K):
            if not reach[layer, i]:
                continue
            for jj in range(nbr_ptr[i], nbr_ptr[i + 1]):
                j = nbr_idx[jj]
                if reach[layer + 1, j] or not free[layer + 1, j]:
                    continue
                if _edge_free(md, S[i], times[layer], S[j], times[layer + 1], step, 1e300, False, cA, cA, poses,
                              scratch, q, w, counters):
                    reach[layer + 1, j] = True
    return reach


def dense_nodes(n_examples: int, w_goal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    eye = np.eye(n_examples)
    nodes = [w_goal, *eye]
    for a, b in itertools.combinations(range(n_examples), 2):
        nodes += [u * eye[a] + (1 - u) * eye[b] for u in MIX_SHARES]
    nodes += [u * w_goal + (1 - u) * eye[e] for e in range(n_examples) for u in MIX_SHARES]
    nodes += list(rng.dirichlet(np.full(n_examples, 0.3), DIRICHLET_NODES))
    return np.ascontiguousarray(nodes)


def dense_search(plan: planner.ActionPlan, l1: float, rng: np.random.Generator) -> bool:
    s = plan.tree_source
    assert s is not None
    S = dense_nodes(s.db.n_examples, s.w_goal, rng)
    near = cdist(S, S, "cityblock") <= l1
    ptr = np.concatenate([[0], np.cumsum(near.sum(axis=1))]).astype(np.int64)
    idx = np.nonzero(near)[1].astype(np.int64)
    times = np.linspace(0.0, s.t_goal, int(round(s.t_goal / s.step)) + 1)
    cA, _ = s.kernels()
    reach = _reach_layers(s.motion_data(), S, times, ptr, idx, s.step, cA, 0)
    return bool(reach[-1, 0])


def blocked_confirmed(plan: planner.ActionPlan, n_blends: int, rng: np.random.Generator) -> bool:
    """At some colliding frame of M(w_g) where every example collides, none of n_blends random blends is free."""
    s = plan.tree_source
    assert s is not None
    E = s.db.n_examples
    T = np.linspace(0.0, s.t_goal, len(plan.initial_collisions))
    cA, _ = s.kernels()
    per = n_blends // 4
    for t in T[plan.initial_collisions]:
        if s.blocked_time(np.array([t])) < 0:
            continue
        a, b, u = rng.integers(E, size=per), rng.integers(E, size=per), rng.random(per)
        pairs = np.eye(E)[a] * u[:, None] + np.eye(E)[b] * (1 - u[:, None])
        W = np.concatenate([rng.dirichlet(np.full(E, c), per) for c in (0.1, 0.3, 1.0)] + [pairs])
        if _free_count(s.motion_data(), np.ascontiguousarray(W), float(t), cA) == 0:
            return True
    return False


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--blends", type=int, default=12000, help="random blends tried at a blocked frame")
    ap.add_argument("--l1", type=float, default=1.1, help="largest weight change (L1) between layers")
    ap.add_argument("--check-solved", type=int, default=30, help="solved problems the dense search is also run on")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--examples", type=Path, default=None,
                    help="a folder of example clips (<folder>/point/*.bvh) instead of the shipped ones")
    args = ap.parse_args()

    robot = planner.load_robot(ROOT / "configs" / "robots" / "bw_humanoid.toml")
    db = load_action_database(robot, "point", "right", folder=args.examples)
    shapes = meshes()
    grids = [planner.MeshObstacle(f"m{i}", np.eye(4), v, f).bake() for i, (v, f) in enumerate(shapes)]
    rng = np.random.default_rng(0)
    params = PlannerParams()
    counts = {"trials": 0, "solved": 0, "solved_with_search": 0, "blocked": 0, "blocked_confirmed": 0,
              "no_connection": 0, "no_connection_dense_solved": 0, "other_failures": 0,
              "solved_checked": 0, "solved_checked_dense_solved": 0}
    bar = progress_bar("trials", args.quiet)
    t0 = time.perf_counter()
    problems = draw_problems(robot, db, shapes, grids, args.seed)
    for trial in range(args.trials):
        problem = next(problems)
        bar(trial + 1, args.trials)
        if problem.checker is None:
            continue
        counts["trials"] += 1
        plan = plan_action(robot, db, problem.checker, problem.target, q_a=robot.home(), params=params, seed=trial)
        if plan.success:
            counts["solved"] += 1
            if plan.stats.expansions > 0:
                counts["solved_with_search"] += 1
                if counts["solved_checked"] < args.check_solved:
                    counts["solved_checked"] += 1
                    counts["solved_checked_dense_solved"] += dense_search(plan, args.l1, rng)
        elif "every one of" in plan.reason:
            counts["blocked"] += 1
            counts["blocked_confirmed"] += blocked_confirmed(plan, args.blends, rng)
        elif "N_max" in plan.reason:
            counts["no_connection"] += 1
            counts["no_connection_dense_solved"] += dense_search(plan, args.l1, rng)
        else:
            counts["other_failures"] += 1
    n = max(counts["trials"], 1)
    out = {"seed": args.seed, "trials_drawn": args.trials, "blends": args.blends, "l1": args.l1, **counts,
           "solved_rate": counts["solved"] / n,
           "ceiling_estimate": (counts["solved"] + counts["no_connection_dense_solved"]) / n,
           "seconds": time.perf_counter() - t0}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"blending-space ceiling: {counts['trials']} trials (seed {args.seed}), N_max {params.n_max}")
    rows = [("solved by plan_action", counts["solved"], n),
            ("blocked (stopped early)", counts["blocked"], n),
            ("  no free blend among the random ones", counts["blocked_confirmed"], counts["blocked"]),
            ("no connection within N_max", counts["no_connection"], n),
            ("  solved by the dense search", counts["no_connection_dense_solved"], counts["no_connection"]),
            ("other failures", counts["other_failures"], n),
            ("solved with a search, dense search also", counts["solved_checked_dense_solved"],
             counts["solved_checked"])]
    for name, k, of in rows:
        print(f"{name:<44}{k:>7} of {of:<7}{k / max(of, 1):>8.1%}")
    print(f"{'ceiling estimate':<44}{out['ceiling_estimate']:>24.1%}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
