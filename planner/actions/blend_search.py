"""The compiled inner loop of the action planner: Algorithm 1's expansions over arrays (numba).

Trees are preallocated arrays: weights W (capacity, E), times T (frames), parent P
(-1 at a root), checked C (the edge to the parent has been checked at full resolution),
failures F (failed expansions, for obstacle-biased sampling) and alive A. Children are
always stored after their parents, so a subtree is dropped in one forward pass.
Collision data come as two tuples (the full checker, and the contact checker used at
times >= t_contact) in the layout of :func:`planner.moving_check.moving_kernel_args`:
the checkers specialised to the joints the search moves.

Per call of :func:`search_kernel` the nodes are also listed per frame (buckets, for the
nearest-node query), and the nodes near an obstacle (alive, with at least
``fail_threshold`` failed expansions) are listed once and re-listed only when that set
changes. The posture check is inlined at its call sites; passing the checkers' ~30 arrays
to a function per posture cost about half the search time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..collision.moving_check import collides_moving

__all__ = ["search_kernel", "sample_weight_time", "seed_rng", "blend_postures", "blend_motion", "collisions_along",
           "chain_samples", "edge_sample_count", "first_blocked_time", "STATUS_FOUND", "STATUS_EXHAUSTED"]

STATUS_EXHAUSTED = 0
STATUS_FOUND = 1

JOINT_CHECK_STEP_RAD = 0.05  # edges are also sampled so that the weight change moves no joint more than this


@njit(cache=True)
def seed_rng(seed):  # pragma: no cover - compiled
    """Seed the compiled code's random generator (separate from NumPy's)."""
    np.random.seed(seed)


@njit(cache=True, inline="always")
def _posture(md, w, t, out):  # pragma: no cover - compiled
    """Frame t of M(w), plus the start offset faded out by t = md[2].

    md = (by_frame (T, E, n_v): the examples' values of the n_v joints that vary across them, start offset (n_q,),
    fade frames, indices of those joints into q (n_v,), values of all joints where they do not vary (n_q,)): only the
    varying joints are blended.
    """
    by_frame = md[0]
    varying = md[3]
    T = by_frame.shape[0]
    tt = min(max(t, 0.0), T - 1.000001)
    i0 = int(math.floor(tt))
    f = tt - i0
    E = by_frame.shape[1]
    const = md[4]
    nq = const.shape[0]
    for j in range(nq):
        out[j] = const[j]
    for e in range(E):
        we = w[e]
        if we == 0.0:
            continue
        a = we * (1.0 - f)
        b = we * f
        row0 = by_frame[i0, e]
        row1 = by_frame[i0 + 1, e]
        for jj in range(varying.shape[0]):
            out[varying[jj]] += a * row0[jj] + b * row1[jj]
    fade_frames = md[2]
    if t < fade_frames:
        u = t / fade_frames
        keep = 1.0 - u * u * (3.0 - 2.0 * u)
        offset = md[1]
        for j in range(nq):
            out[j] += keep * offset[j]


@njit(cache=True, inline="always")
def _ease(u):  # pragma: no cover - compiled
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


@njit(cache=True)
def edge_sample_count(md, wa, ta, wb, tb, step):  # pragma: no cover - compiled
    """Samples of an edge: every ``step`` frames, and so that the change of weights moves no joint more than
    JOINT_CHECK_STEP_RAD between samples (measured at the edge's middle time)."""
    nq = md[4].shape[0]
    q1 = np.empty(nq)
    q2 = np.empty(nq)
    tm = 0.5 * (ta + tb)
    _posture(md, wa, tm, q1)
    _posture(md, wb, tm, q2)
    dq = 0.0
    for j in range(q1.shape[0]):
        dq = max(dq, abs(q2[j] - q1[j]))
    return max(int(math.ceil((tb - ta) / step)), int(math.ceil(dq / JOINT_CHECK_STEP_RAD)))


@njit(cache=True)
def _edge_free(md, wa, ta, wb, tb, step, t_contact, use_contact, cA, cB, poses, scratch, q, w, counters):  # pragma: no cover
    """The eased edge between two nodes (ta < tb) is collision-free at the check resolution (midpoints first):
    sampled in time and in weight change, so a fast change of weights is checked along its way too."""
    n = edge_sample_count(md, wa, ta, wb, tb, step)
    if n <= 1:
        return True
    seen = np.zeros(n, dtype=np.bool_)
    seen[0] = True
    remaining = n - 1
    level = 1
    while remaining > 0:
        for k in range(1, 2 * level, 2):
            i = int(k * n / (2 * level))
            if i <= 0 or i >= n or seen[i]:
                continue
            seen[i] = True
            remaining -= 1
            u = i / n
            s = _ease(u)
            for e in range(w.shape[0]):
                w[e] = wa[e] * (1.0 - s) + wb[e] * s
            t = ta + (tb - ta) * u
            _posture(md, w, t, q)
            counters[5] += 1
            if collides_moving(q, cB if (use_contact and t >= t_contact) else cA, poses, scratch):
                return False
        level *= 2
    return True


@njit(cache=True)
def sample_weight_time(w_goal, used, outside, lo_t, hi_t, p_outside, failed_t, n_failed, p_obstacle, t_delta,
                       weight_power, w_out, p_window=0.0, win_lo=0.0, win_hi=0.0):  # pragma: no cover - compiled
    """The paper's sampler: one example m (biased outside the k used), weight in [0.5, 1], the rest of w_goal
    scaled down uniformly; t uniform in [lo_t, hi_t], near a node that failed to expand (p_obstacle), or within
    t_delta of the frames [win_lo, win_hi] where M(w_g) collides (p_window)."""
    if n_failed > 0 and np.random.random() < p_obstacle:
        t = failed_t[np.random.randint(n_failed)] + np.random.uniform(-t_delta, t_delta)
        t = min(max(t, lo_t), hi_t)
    elif p_window > 0.0 and np.random.random() < p_window:
        t = np.random.uniform(max(win_lo - t_delta, lo_t), min(win_hi + t_delta, hi_t))
    else:
        t = np.random.uniform(lo_t, hi_t)
    if outside.shape[0] > 0 and np.random.random() < p_outside:
        m = outside[np.random.randint(outside.shape[0])]
    else:
        m = used[np.random.randint(used.shape[0])]
    weight = 1.0 - 0.5 * np.random.random() ** weight_power  # in [0.5, 1]; toward 1 for a power above 1
    total = 0.0
    for e in range(w_goal.shape[0]):
        total += w_goal[e] if e != m else 0.0
    for e in range(w_goal.shape[0]):
        w_out[e] = (w_goal[e] * (1.0 - weight) / total) if (e != m and total > 0) else 0.0
    w_out[m] = weight if total > 0 else 1.0
    return t


@njit(cache=True, inline="always")
def _node_distance(T, W, i, t, w, w_metric, best_d):  # pragma: no cover - compiled
    """|dt| (frames) + w_metric x |dw|_1 of node i to (w, t); any value >= best_d once it cannot beat best_d."""
    d = abs(T[i] - t)
    if d >= best_d or w_metric <= 0.0:
        return d
    dw = 0.0
    bound = (best_d - d) / w_metric
    for e in range(w.shape[0]):
        dw += abs(W[i, e] - w[e])
        if dw > bound:
            break
    return d + w_metric * dw


@njit(cache=True, inline="always")
def _nearest(T, W, A, head, nxt, t, w, w_metric, before):  # pragma: no cover - compiled
    """The node nearest to (w, t) strictly on the given side of t (ties: the lower index). Nodes are listed per
    frame (bucket b holds the nodes with b <= T < b + 1: head[b], then nxt[i]); buckets are visited outward from
    t's and the visit stops once |dt| alone cannot beat the best distance found."""
    best = -1
    best_d = 1e300
    nb = head.shape[0]
    b0 = min(max(int(t), 0), nb - 1)
    b = b0
    while 0 <= b < nb:
        gap = (t - (b + 1)) if before else (b - t)  # |dt| of the bucket's nearest possible node
        if b != b0 and gap >= best_d:
            break
        i = head[b]
        while i >= 0:
            if A[i] and ((T[i] < t) if before else (T[i] > t)):
                d = _node_distance(T, W, i, t, w, w_metric, best_d)
                if d < best_d or (d == best_d and i < best):
                    best = i
                    best_d = d
            i = nxt[i]
        b = b - 1 if before else b + 1
    return best


@njit(cache=True, inline="always")
def _bucket_insert(T, head, nxt, i):  # pragma: no cover - compiled
    b = min(max(int(T[i]), 0), head.shape[0] - 1)
    nxt[i] = head[b]
    head[b] = i


@njit(cache=True, inline="always")
def _drop_subtree(P, A, n, j):  # pragma: no cover - compiled
    A[j] = False
    for k in range(j + 1, n):
        if P[k] >= 0 and not A[P[k]]:
            A[k] = False


@njit(cache=True)
def _check_root_path(md, W, T, P, C, A, n, start, forward, step, t_contact, use_contact, cA, cB, poses, scratch, q, w,
                     counters):  # pragma: no cover - compiled
    j = start
    while P[j] >= 0:
        if not C[j]:
            p = P[j]
            counters[1] += 1
            a, b = (p, j) if forward else (j, p)
            ok = _edge_free(md, W[a], T[a], W[b], T[b], step, t_contact, use_contact, cA, cB, poses, scratch, q, w,
                            counters)
            if not ok:
                counters[3] += 1
                _drop_subtree(P, A, n, j)
                return False
            C[j] = True
        j = P[j]
    return True


@njit(cache=True)
def _expand(md, W, T, P, C, F, A, n, i, w_rand, t_rand, t_delta, w_step, t_contact, use_contact, cA, cB, poses,
            scratch, q, w_scratch, probes, counters):  # pragma: no cover - compiled
    span = t_rand - T[i]
    if abs(span) < 1e-9 or n >= T.shape[0]:
        return n
    step = min(t_delta, abs(span))
    t_new = T[i] + (step if span > 0 else -step)
    u = (t_new - T[i]) / span
    if w_step > 0.0:  # weights may move up to w_step (L1) per expansion, whatever the time step
        dist = 0.0
        for e in range(W.shape[1]):
            dist += abs(w_rand[e] - W[i, e])
        if dist > 0.0:
            u = max(u, min(1.0, w_step / dist))
    for e in range(W.shape[1]):
        W[n, e] = W[i, e] + (w_rand[e] - W[i, e]) * u
    counters[0] += 1
    _posture(md, W[n], t_new, q)
    if collides_moving(q, cB if (use_contact and t_new >= t_contact) else cA, poses, scratch):
        F[i] += 1
        return n
    for k in range(probes):  # a few points of its edge too (midpoint first; the full edge waits for a connection)
        level = 1 << int(math.log2(k + 1))  # bisection order: 1/2, 1/4, 3/4, 1/8, 3/8, ...
        u = (2 * (k + 1 - level) + 1) / (2.0 * level)
        sm = _ease(u)
        t_mid = T[i] + (t_new - T[i]) * u
        for e in range(W.shape[1]):
            w_scratch[e] = W[i, e] * (1.0 - sm) + W[n, e] * sm
        counters[0] += 1
        _posture(md, w_scratch, t_mid, q)
        if collides_moving(q, cB if (use_contact and t_mid >= t_contact) else cA, poses, scratch):
            F[i] += 1
            return n
    T[n] = t_new
    P[n] = i
    C[n] = False
    F[n] = 0
    A[n] = True
    return n + 1


@njit(cache=True)
def search_kernel(md, w_goal, used, outside, step, t_delta, w_step, w_metric, lo_t, hi_t, p_outside, p_obstacle,
                  fail_threshold, weight_power, edge_probes, p_window, win_lo, win_hi,
                  n_expansions, t_contact, use_contact, cA, cB, seed,
                  W1, T1, P1, C1, F1, A1, W2, T2, P2, C2, F2, A2, sizes, counters, result):  # pragma: no cover
    """Run up to ``n_expansions`` expansions on the trees (sizes = [n1, n2], updated).

    counters: [node checks (edge probes included), edge checks, connections tried, broken edges, expansions,
    edge samples]. ``edge_probes`` points of a new node's edge are checked before it is inserted. On success
    result = [i1, i2] (the connected nodes) and STATUS_FOUND is returned.
    """
    np.random.seed(seed)
    poses = cA[0].copy()  # the static link poses; collides_moving overwrites only the moving links
    scratch = np.empty((3, 4))
    nq = md[4].shape[0]
    q = np.empty(nq)
    w = np.empty(md[0].shape[1])
    w_rand = np.empty(md[0].shape[1])
    cap = T1.shape[0] + T2.shape[0]
    failed_t = np.empty(cap)
    n1 = sizes[0]
    n2 = sizes[1]
    n_buckets = int(hi_t) + 2
    head1 = np.full(n_buckets + 1, -1, dtype=np.int64)
    head2 = np.full(n_buckets + 1, -1, dtype=np.int64)
    nxt1 = np.full(T1.shape[0], -1, dtype=np.int64)
    nxt2 = np.full(T2.shape[0], -1, dtype=np.int64)
    for i in range(n1):
        _bucket_insert(T1, head1, nxt1, i)
    for i in range(n2):
        _bucket_insert(T2, head2, nxt2, i)
    n_failed = 0
    dirty = True  # the list of nodes near an obstacle (alive, F >= fail_threshold) needs rebuilding
    for _ in range(n_expansions):
        counters[4] += 1
        if dirty:
            n_failed = 0
            for i in range(n1):
                if A1[i] and F1[i] >= fail_threshold:
                    failed_t[n_failed] = T1[i]
                    n_failed += 1
            for i in range(n2):
                if A2[i] and F2[i] >= fail_threshold:
                    failed_t[n_failed] = T2[i]
                    n_failed += 1
            dirty = False
        t_rand = sample_weight_time(w_goal, used, outside, lo_t, hi_t, p_outside, failed_t, n_failed, p_obstacle,
                                    t_delta, weight_power, w_rand, p_window, win_lo, win_hi)
        i1 = _nearest(T1, W1, A1, head1, nxt1, t_rand, w_rand, w_metric, True)
        i2 = _nearest(T2, W2, A2, head2, nxt2, t_rand, w_rand, w_metric, False)
        if i1 < 0 or i2 < 0:
            continue
        counters[2] += 1
        counters[1] += 1
        f1_before = F1[i1]
        f2_before = F2[i2]
        if _edge_free(md, W1[i1], T1[i1], W2[i2], T2[i2], step, t_contact, use_contact, cA, cB, poses, scratch, q, w,
                      counters):
            if _check_root_path(md, W1, T1, P1, C1, A1, n1, i1, True, step, t_contact, use_contact, cA, cB,
                                poses, scratch, q, w, counters) and \
                    _check_root_path(md, W2, T2, P2, C2, A2, n2, i2, False, step, t_contact, use_contact, cA,
                                     cB, poses, scratch, q, w, counters):
                sizes[0] = n1
                sizes[1] = n2
                result[0] = i1
                result[1] = i2
                return STATUS_FOUND
            dirty = True  # a broken edge dropped a subtree
        else:
            F1[i1] += 1
            F2[i2] += 1
        m1 = _expand(md, W1, T1, P1, C1, F1, A1, n1, i1, w_rand, t_rand, t_delta, w_step, t_contact, use_contact, cA,
                     cB, poses, scratch, q, w, edge_probes, counters)
        m2 = _expand(md, W2, T2, P2, C2, F2, A2, n2, i2, w_rand, t_rand, t_delta, w_step, t_contact, use_contact, cA,
                     cB, poses, scratch, q, w, edge_probes, counters)
        if m1 > n1:
            _bucket_insert(T1, head1, nxt1, n1)
        if m2 > n2:
            _bucket_insert(T2, head2, nxt2, n2)
        n1, n2 = m1, m2
        if f1_before < fail_threshold <= F1[i1] or f2_before < fail_threshold <= F2[i2]:
            dirty = True  # a node reached the threshold (F only grows: the only way into the list)
    sizes[0] = n1
    sizes[1] = n2
    return STATUS_EXHAUSTED


@njit(cache=True)
def blend_postures(md, W, T, out):  # pragma: no cover - compiled
    """out[i] = q(W[i], T[i]) (see _posture) for weights (N, E) and fractional frames (N,)."""
    for i in range(W.shape[0]):
        _posture(md, W[i], T[i], out[i])


@njit(cache=True)
def blend_motion(md, w, T, out):  # pragma: no cover - compiled
    """out[i] = q(w, T[i]): one blend's postures at fractional frames (N,)."""
    for i in range(T.shape[0]):
        _posture(md, w, T[i], out[i])


@njit(cache=True)
def collisions_along(Q, T, t_contact, use_contact, cA, cB, first_only, out):  # pragma: no cover - compiled
    """out[i]: posture Q[i] (at frame T[i]) collides (the contact checker cB from t_contact on). Returns the first
    colliding index or -1; with first_only it stops there (later entries of out are left as they were)."""
    poses = cA[0].copy()
    scratch = np.empty((3, 4))
    first = -1
    for i in range(Q.shape[0]):
        out[i] = collides_moving(Q[i], cB if (use_contact and T[i] >= t_contact) else cA, poses, scratch)
        if out[i] and first < 0:
            first = i
            if first_only:
                return first
    return first


@njit(cache=True)
def chain_samples(md, CW, CT, step):  # pragma: no cover - compiled
    """Weights and frames of a node chain's eased edges (weights CW (n, E), frames CT (n,)) at the check
    resolution, both ends included: the samples the edge checks took."""
    n_edges = CW.shape[0] - 1
    counts = np.empty(n_edges, dtype=np.int64)
    total = 1
    for i in range(n_edges):
        counts[i] = max(edge_sample_count(md, CW[i], CT[i], CW[i + 1], CT[i + 1], step), 1)
        total += counts[i]
    W = np.empty((total, CW.shape[1]))
    T = np.empty(total)
    W[0] = CW[0]
    T[0] = CT[0]
    m = 1
    for i in range(n_edges):
        for j in range(1, counts[i] + 1):
            u = j / counts[i]
            s = _ease(u)
            for e in range(CW.shape[1]):
                W[m, e] = CW[i, e] * (1 - s) + CW[i + 1, e] * s
            T[m] = CT[i] + (CT[i + 1] - CT[i]) * u
            m += 1
    return W, T


@njit(cache=True)
def first_blocked_time(md, T, t_contact, use_contact, cA, cB):  # pragma: no cover - compiled
    """Index of the first frame T[i] at which every example's own posture (weight 1 on it, the start offset faded
    in) collides, or -1 when each frame has a free example. At each frame the examples are tried until one is
    free, from the one free at the frame before."""
    E = md[0].shape[1]
    w = np.zeros(E)
    q = np.empty(md[4].shape[0])
    poses = cA[0].copy()
    scratch = np.empty((3, 4))
    free = 0  # the example found free at the previous frame is tried first (it is most often free at the next)
    for i in range(T.shape[0]):
        blocked = True
        for j in range(E):
            e = (free + j) % E
            w[e] = 1.0
            _posture(md, w, T[i], q)
            w[e] = 0.0
            if not collides_moving(q, cB if (use_contact and T[i] >= t_contact) else cA, poses, scratch):
                blocked = False
                free = e
                break
        if blocked:
            return i
    return -1
