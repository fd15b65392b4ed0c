"""A joint-space path between two postures (RRT-Connect), for the action planner's last resort.

The blending space has dead ends: at some frames no convex blend of the examples is
collision-free (``bench/blend_space_ceiling.py`` measures how often). When the search in
the blending space fails, the action planner can fall back on joint space for the
colliding window of M(w_g): it keeps the blended motion before and after the window and
plans between the two postures at its ends with this module. The motion is then less humanlike inside the
window, and the plan says so (``ActionPlan.fallback``).

The planner is RRT-Connect (Kuffner and LaValle 2000) over the joints the action moves,
within their limits, with the action search's specialised collision check
(planner.moving_check); every straight segment is checked so that no joint moves more
than ``check_step_rad`` between checked postures. The path is then shortened by random
shortcuts. Everything is compiled (numba) and deterministic under a seed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..collision.moving_check import collides_moving

__all__ = ["joint_path", "resample_by_arc_length", "STEP_RAD", "CHECK_STEP_RAD", "MAX_NODES", "SHORTCUTS"]

STEP_RAD = 0.5  # largest step (Euclidean, over the moving joints) by which a tree grows
CHECK_STEP_RAD = 0.05  # no joint moves more than this between the checked postures of a segment
MAX_NODES = 2000  # per tree
SHORTCUTS = 60  # random shortcut attempts on the path found

_TRAPPED = 0
_ADVANCED = 1
_REACHED = 2


@njit(cache=True)
def _segment_free(xa, xb, q, joints, c, poses, scratch, check_step):  # pragma: no cover - compiled
    """The straight segment xa -> xb (moving joints only; xa is known to be free) is free at the resolution."""
    d = 0.0
    for k in range(joints.shape[0]):
        d = max(d, abs(xb[k] - xa[k]))
    n = max(int(math.ceil(d / check_step)), 1)
    for s in range(1, n + 1):
        u = s / n
        for k in range(joints.shape[0]):
            q[joints[k]] = xa[k] + (xb[k] - xa[k]) * u
        if collides_moving(q, c, poses, scratch):
            return False
    return True


@njit(cache=True)
def _nearest(X, n, x):  # pragma: no cover - compiled
    best = 0
    best_d = 1e300
    for i in range(n):
        d = 0.0
        for k in range(X.shape[1]):
            e = X[i, k] - x[k]
            d += e * e
        if d < best_d:
            best_d = d
            best = i
    return best


@njit(cache=True)
def _extend(X, P, n, x, step, q, joints, c, poses, scratch, check_step, x_new):  # pragma: no cover - compiled
    """Grow the tree (X, P, n nodes) from its node nearest x by at most ``step`` toward x: (status, new size)."""
    if n >= X.shape[0]:
        return _TRAPPED, n
    i = _nearest(X, n, x)
    d = 0.0
    for k in range(X.shape[1]):
        d += (x[k] - X[i, k]) ** 2
    d = math.sqrt(d)
    reached = d <= step
    for k in range(X.shape[1]):
        x_new[k] = x[k] if reached else X[i, k] + (x[k] - X[i, k]) * (step / d)
    if not _segment_free(X[i], x_new, q, joints, c, poses, scratch, check_step):
        return _TRAPPED, n
    X[n] = x_new
    P[n] = i
    return (_REACHED if reached else _ADVANCED), n + 1



@njit(cache=True)
def _grow_and_connect(Xa, Pa, na, Xb, Pb, nb, x_rand, step, q, joints, c, poses, scratch, check_step, x_new, x_con,
                      counters):  # pragma: no cover - compiled
    """Grow tree a toward x_rand, then tree b toward a's new node until it gets there or is blocked:
    (the trees met, na, nb)."""
    status, na2 = _extend(Xa, Pa, na, x_rand, step, q, joints, c, poses, scratch, check_step, x_new)
    counters[2] += 1
    if status == _TRAPPED:
        return False, na, nb
    status = _ADVANCED
    while status == _ADVANCED:
        status, nb = _extend(Xb, Pb, nb, Xa[na2 - 1], step, q, joints, c, poses, scratch, check_step, x_con)
        counters[2] += 1
    return status == _REACHED, na2, nb

@njit(cache=True)
def _root_path(X, P, i):  # pragma: no cover - compiled
    m = 0
    j = i
    while j >= 0:
        m += 1
        j = P[j]
    out = np.empty((m, X.shape[1]))
    j = i
    for r in range(m):
        out[r] = X[j]
        j = P[j]
    return out  # from node i to the root


@njit(cache=True)
def rrt_connect(x_start, x_goal, lower, upper, q_ref, joints, c, step, check_step, max_nodes, max_iterations,
                shortcuts, seed, counters):  # pragma: no cover - compiled
    """A free path (m, len(joints)) from x_start to x_goal (both free), or an empty array when none was found
    within ``max_iterations``. counters: [iterations, tree nodes, segments checked]."""
    np.random.seed(seed)
    nj = joints.shape[0]
    poses = c[0].copy()
    scratch = np.empty((3, 4))
    q = q_ref.copy()
    Xs = np.empty((max_nodes, nj))
    Ps = np.empty(max_nodes, dtype=np.int64)
    Xg = np.empty((max_nodes, nj))
    Pg = np.empty(max_nodes, dtype=np.int64)
    Xs[0] = x_start
    Ps[0] = -1
    Xg[0] = x_goal
    Pg[0] = -1
    ns = 1
    ng = 1
    x_rand = np.empty(nj)
    x_new = np.empty(nj)
    x_con = np.empty(nj)
    from_start = True  # the tree grown toward the sample this iteration
    found_s = -1
    found_g = -1
    counters[2] += 1
    if _segment_free(x_start, x_goal, q, joints, c, poses, scratch, check_step):
        out = np.empty((2, nj))
        out[0] = x_start
        out[1] = x_goal
        return out
    for _ in range(max_iterations):
        counters[0] += 1
        for k in range(nj):
            x_rand[k] = lower[k] + (upper[k] - lower[k]) * np.random.random()
        if from_start:
            reached, ns, ng = _grow_and_connect(Xs, Ps, ns, Xg, Pg, ng, x_rand, step, q, joints, c, poses, scratch,
                                                check_step, x_new, x_con, counters)
        else:
            reached, ng, ns = _grow_and_connect(Xg, Pg, ng, Xs, Ps, ns, x_rand, step, q, joints, c, poses, scratch,
                                                check_step, x_new, x_con, counters)
        if reached:  # the last node of each tree is the meeting point
            found_s, found_g = ns - 1, ng - 1
            break
        from_start = not from_start
    counters[1] = ns + ng
    if found_s < 0:
        return np.empty((0, nj))
    a = _root_path(Xs, Ps, found_s)[::-1]  # start .. meeting point
    b = _root_path(Xg, Pg, found_g)  # meeting point .. goal (the meeting point is in both)
    path = np.empty((a.shape[0] + b.shape[0] - 1, nj))
    path[: a.shape[0]] = a
    path[a.shape[0]:] = b[1:]
    # shortcuts: join two random waypoints directly when the segment is free
    m = path.shape[0]
    for _ in range(shortcuts):
        if m <= 2:
            break
        i = np.random.randint(m)
        j = np.random.randint(m)
        if i > j:
            i, j = j, i
        if j - i < 2:
            continue
        counters[2] += 1
        if _segment_free(path[i], path[j], q, joints, c, poses, scratch, check_step):
            path = np.concatenate((path[: i + 1], path[j:]))
            m = path.shape[0]
    return path


def joint_path(c: tuple, joints: np.ndarray, lower: np.ndarray, upper: np.ndarray,  # type: ignore[type-arg]
               q_ref: np.ndarray, q_start: np.ndarray, q_goal: np.ndarray, seed: int = 0,
               max_iterations: int = 1000) -> tuple[np.ndarray | None, np.ndarray]:
    """A collision-free joint path from q_start to q_goal (full postures, both free) moving only ``joints``
    (the others keep q_ref's values), as full postures (m, n_q); None when RRT-Connect found none. Also returns
    the counters [iterations, tree nodes, segments checked]."""
    joints = np.asarray(joints, dtype=np.int64)
    counters = np.zeros(3, dtype=np.int64)
    path = rrt_connect(np.ascontiguousarray(q_start[joints], dtype=np.float64),
                       np.ascontiguousarray(q_goal[joints], dtype=np.float64),
                       np.ascontiguousarray(lower[joints], dtype=np.float64),
                       np.ascontiguousarray(upper[joints], dtype=np.float64),
                       np.ascontiguousarray(q_ref, dtype=np.float64), joints, c, STEP_RAD, CHECK_STEP_RAD, MAX_NODES,
                       int(max_iterations), SHORTCUTS, int(seed), counters)
    if len(path) == 0:
        return None, counters
    out = np.tile(np.asarray(q_ref, dtype=np.float64), (len(path), 1))
    out[:, joints] = path
    return out, counters


def resample_by_arc_length(path: np.ndarray, n: int) -> np.ndarray:
    """``n`` postures evenly spaced along a polyline of postures (m, n_q), both ends included."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if n < 2 or s[-1] <= 0.0:
        return np.repeat(path[:1], max(n, 1), axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, path[:, j]) for j in range(path.shape[1])], axis=1)
