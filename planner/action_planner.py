"""The action planner: a bidirectional search in the blending space of weights and time (paper Section IV).

Given the body's posture when the action starts (``q_a``), the target and an action
database:

1. **Start** — inverse blending gives ``w_g``; if ``M(w_g)`` is collision-free over
   [t_a, t_g] at the check resolution, it is the answer.
2. **Seeding** — otherwise ``M(w_g)`` is split at its invalid frames; a few frames
   equally spaced in time on the valid piece from t_a seed tree T1, on the valid piece
   to t_g tree T2 (only when ``q_g = M(w_g)(t_g)`` is valid).
3. **Sampling** — t_rand in [t_a + dt_a, t_g - dt_b] (biased toward nodes that failed
   to expand: obstacle proximity, within +-t_delta); w_rand puts a weight in [0.5, 1]
   on one example m (biased toward examples outside the k of inverse blending) and
   scales the others of w_g down uniformly.
4. **Expansion** — the nodes of T1 and T2 closest in time with t1 < t_rand < t2; try to
   connect them, otherwise grow both toward (w_rand, t_rand) by t_delta; a node is
   inserted only if its posture is collision-free.
5. **Lazy edges** — edges are checked at full resolution only once the trees connect;
   an invalid edge breaks the connection (the subtree behind it is dropped) and the
   search goes on, for at most N_max expansions.
6. **Solution** — the node chain, with ease-in/ease-out interpolation of the weights
   between adjacent nodes, sampled at the output rate (the same samples that were
   checked).
7. **Extensions** — the end effector's velocity profile re-timed toward the example
   most similar in duration; gaze: the head's pan and tilt track the target.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np

from .action_db import ActionDatabase
from .collision import CollisionChecker
from .inverse_blending import DEFAULT_K, inverse_blend
from .robot import Robot

__all__ = ["PlannerParams", "Node", "PlanStats", "ActionPlan", "plan_action", "ease", "ACTION_TOLERANCE_M",
           "pointing_goal", "contact_checker", "CONTACT_ACTIONS"]

# Target precision by action (m): a press must land on the button; a point is judged by direction.
ACTION_TOLERANCE_M = {"point": 0.002, "reach": 0.002, "press": 0.002, "pour": 0.003}
# Actions whose hand touches what the target sits on, and how near the target an obstacle must be to count.
CONTACT_ACTIONS = ("press", "reach")
CONTACT_RADIUS_M = 0.02


def ease(u: np.ndarray | float) -> np.ndarray:
    """Ease-in/ease-out (smoothstep) on [0, 1]."""
    v = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return v * v * (3.0 - 2.0 * v)


@dataclass(frozen=True)
class PlannerParams:
    k: int = DEFAULT_K
    n_max: int = 500
    t_delta_share: float = 0.12  # t_delta as a share of [t_a, t_g]
    dt_a_share: float = 0.08  # sampling margins at both ends (share of [t_a, t_g])
    dt_b_share: float = 0.08
    seeds_per_piece: int = 3
    outside_k_bias: float = 0.7  # probability of sampling an example outside the k of inverse blending
    obstacle_bias: float = 0.3  # probability of sampling time near nodes that failed to expand
    failed_node_threshold: int = 2  # failed expansions before a node counts as close to an obstacle
    samples_per_frame: int = 2  # check and output resolution: samples per database frame
    margin_m: float = 0.0  # extra clearance demanded by the fast checker
    contact_window_share: float = 0.2  # contact actions: the hand may touch the target's obstacle this close to t_g
    hold_s: float = 0.3  # at the stroke before the return
    retime: bool = True
    gaze: bool = True


@dataclass
class Node:
    w: np.ndarray
    t: float  # in database frames
    parent: int  # -1 for a root
    edge_checked: bool  # the edge to the parent has been checked at full resolution
    seed: bool = False
    failures: int = 0
    alive: bool = True


@dataclass
class PlanStats:
    expansions: int = 0
    node_checks: int = 0
    edge_checks: int = 0
    connections_tried: int = 0
    broken_edges: int = 0
    ms_inverse_blending: float = 0.0
    ms_initial_check: float = 0.0
    ms_search: float = 0.0
    ms_output: float = 0.0

    @property
    def ms_total(self) -> float:
        return self.ms_inverse_blending + self.ms_initial_check + self.ms_search + self.ms_output


@dataclass
class ActionPlan:
    success: bool
    reason: str
    times_s: np.ndarray  # output samples
    q: np.ndarray  # (samples, n_q) radians
    stroke_index: int  # sample at t_g
    chain: list[tuple[np.ndarray, float]]  # (weights, time in s) of the solution nodes
    stats: PlanStats
    weights_goal: np.ndarray
    residual_m: float
    initial_motion: np.ndarray  # M(w_g) over [t_a, t_g] at the check resolution
    initial_collisions: np.ndarray  # bool per sample of initial_motion
    trees: tuple[list[Node], list[Node]] = field(default_factory=lambda: ([], []))
    retimed: bool = False
    used_examples: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    sample_weights: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # weights of every planned sample
    hand_goal_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # where the end effector goes at t_g


def _bisection_order(n: int) -> np.ndarray:
    """0..n-1 in the order middle, quarters, eighths... (cached)."""
    cached = _BISECTION.get(n)
    if cached is None:
        order: list[int] = []
        seen: set[int] = set()
        level = 1
        while len(order) < n:
            for k in range(1, 2 * level, 2):
                i = min(int(k * n / (2 * level)), n - 1)
                if i not in seen:
                    seen.add(i)
                    order.append(i)
            level *= 2
            if level > 4 * n:
                order += [i for i in range(n) if i not in seen]
                break
        cached = np.array(order, dtype=np.int64)
        _BISECTION[n] = cached
    return cached


_BISECTION: dict[int, np.ndarray] = {}


class _Search:
    def __init__(self, db: ActionDatabase, checker: CollisionChecker, params: PlannerParams, rng: np.random.Generator,
                 stats: PlanStats, t_goal: float, used: np.ndarray, w_goal: np.ndarray,
                 contact_checker: CollisionChecker | None = None) -> None:
        self.db, self.checker, self.p, self.rng, self.stats = db, checker, params, rng, stats
        self.contact_checker = contact_checker
        self.t_contact = (1.0 - params.contact_window_share) * t_goal
        self.t_goal = t_goal
        self.used = used
        self.outside = np.setdiff1d(np.arange(db.n_examples), used)
        self.w_goal = w_goal
        self.step = 1.0 / params.samples_per_frame
        self.t_delta = max(params.t_delta_share * t_goal, 2 * self.step)
        self.T1: list[Node] = []
        self.T2: list[Node] = []
        self.edge_cache: dict[tuple[int, int, int], bool] = {}

    # -- postures -----------------------------------------------------------------------------
    def postures(self, w: np.ndarray, t: np.ndarray) -> np.ndarray:
        """q(w_i, t_i) for weights (N, E) and fractional frames (N,)."""
        t = np.clip(t, 0.0, self.db.n_frames - 1.000001)
        i0 = np.floor(t).astype(np.int64)
        f = (t - i0)[:, None]
        m = self.db.motions
        a = np.einsum("ne,neq->nq", w, m[:, i0].transpose(1, 0, 2))
        b = np.einsum("ne,neq->nq", w, m[:, i0 + 1].transpose(1, 0, 2))
        return a * (1 - f) + b * f

    def collides(self, Q: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Fast collision check of postures at times T (the contact checker near the stroke)."""
        if self.contact_checker is None:
            return self.checker.collides_batch(Q, self.p.margin_m)
        late = T >= self.t_contact
        out = np.zeros(len(T), dtype=bool)
        if (~late).any():
            out[~late] = self.checker.collides_batch(Q[~late], self.p.margin_m)
        if late.any():
            out[late] = self.contact_checker.collides_batch(Q[late], self.p.margin_m)
        return out

    def valid(self, w: np.ndarray, t: float) -> bool:
        self.stats.node_checks += 1
        q = self.postures(w[None], np.array([t]))[0]
        c = self.contact_checker if self.contact_checker is not None and t >= self.t_contact else self.checker
        return not c.collides(q, self.p.margin_m)

    def edge_samples(self, wa: np.ndarray, ta: float, wb: np.ndarray, tb: float, with_ends: bool = False,
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Samples of the eased edge between two nodes (ta < tb) at the check resolution."""
        n = max(int(np.ceil((tb - ta) / self.step)), 1)
        u = np.linspace(0.0, 1.0, n + 1)
        if not with_ends:
            u = u[1:-1]
        s = ease(u)[:, None]
        return wa[None] * (1 - s) + wb[None] * s, ta + (tb - ta) * u

    def edge_valid(self, wa: np.ndarray, ta: float, wb: np.ndarray, tb: float) -> bool:
        W, T = self.edge_samples(wa, ta, wb, tb)
        if len(T) == 0:
            return True
        self.stats.edge_checks += 1
        order = _bisection_order(len(T))  # midpoints first: a blocked edge is found in a few checks
        Q, T = self.postures(W[order], T[order]), T[order]
        if self.contact_checker is None:
            return self.checker.first_collision(Q, self.p.margin_m) < 0
        late = T >= self.t_contact
        return (self.checker.first_collision(Q[~late], self.p.margin_m) < 0
                and self.contact_checker.first_collision(Q[late], self.p.margin_m) < 0)

    # -- sampling -----------------------------------------------------------------------------
    def sample(self) -> tuple[np.ndarray, float]:
        p, rng = self.p, self.rng
        lo = p.dt_a_share * self.t_goal
        hi = (1.0 - p.dt_b_share) * self.t_goal
        failed = [n.t for n in self.T1 + self.T2 if n.alive and n.failures >= p.failed_node_threshold]
        if failed and rng.random() < p.obstacle_bias:
            t = float(np.clip(rng.choice(failed) + rng.uniform(-self.t_delta, self.t_delta), lo, hi))
        else:
            t = float(rng.uniform(lo, hi))
        if self.outside.size and rng.random() < p.outside_k_bias:
            m = int(rng.choice(self.outside))
        else:
            m = int(rng.choice(self.used))
        weight = rng.uniform(0.5, 1.0)
        rest = self.w_goal.copy()
        rest[m] = 0.0
        total = rest.sum()
        w = rest * ((1.0 - weight) / total) if total > 0 else np.zeros_like(rest)
        w[m] += weight if total > 0 else 1.0
        return w, t

    # -- trees -------------------------------------------------------------------------------------
    def seed(self, first_invalid: int, last_invalid: int, n_samples: int) -> None:
        """Seed T1 on [0, first_invalid) and T2 on (last_invalid, end] (sample indices of M(w_g))."""
        k = self.p.seeds_per_piece
        idx1 = np.unique(np.linspace(0, max(first_invalid - 1, 0), k).round().astype(int))
        # T2's root is the goal sample: seeds from t_g backward
        idx2 = np.unique(np.linspace(n_samples - 1, min(last_invalid + 1, n_samples - 1), k).round().astype(int))[::-1]
        for j, i in enumerate(idx1):
            self.T1.append(Node(self.w_goal.copy(), float(i * self.step), j - 1, True, seed=True))
        for j, i in enumerate(idx2):
            self.T2.append(Node(self.w_goal.copy(), float(i * self.step), j - 1, True, seed=True))

    @staticmethod
    def nearest(tree: list[Node], t: float, before: bool) -> int:
        best, best_d = -1, np.inf
        for i, n in enumerate(tree):
            if not n.alive or (before and n.t >= t) or (not before and n.t <= t):
                continue
            d = abs(n.t - t)
            if d < best_d:
                best, best_d = i, d
        return best

    def expand(self, tree: list[Node], i: int, w_rand: np.ndarray, t_rand: float, forward: bool) -> None:
        n = tree[i]
        span = t_rand - n.t
        if abs(span) < 1e-9:
            return
        t_new = n.t + np.sign(span) * min(self.t_delta, abs(span))
        u = (t_new - n.t) / span
        w_new = n.w + (w_rand - n.w) * u
        if self.valid(w_new, t_new):
            tree.append(Node(w_new, float(t_new), i, False))
        else:
            n.failures += 1

    def path(self, tree: list[Node], i: int) -> list[int]:
        out = []
        while i >= 0:
            out.append(i)
            i = tree[i].parent
        return out  # from the node to its root

    def drop_subtree(self, tree: list[Node], i: int) -> None:
        tree[i].alive = False
        changed = True
        while changed:
            changed = False
            for n in tree:
                if n.alive and n.parent >= 0 and not tree[n.parent].alive:
                    n.alive = False
                    changed = True

    def try_connect(self, i1: int, i2: int) -> list[tuple[np.ndarray, float]] | None:
        """Check the connecting edge and every unchecked edge on both root paths (lazily, now)."""
        self.stats.connections_tried += 1
        a, b = self.T1[i1], self.T2[i2]
        if not self.edge_valid(a.w, a.t, b.w, b.t):
            a.failures += 1
            b.failures += 1
            return None
        for tree, start, forward in ((self.T1, i1, True), (self.T2, i2, False)):
            for j in self.path(tree, start):
                n = tree[j]
                if n.parent < 0 or n.edge_checked:
                    continue
                par = tree[n.parent]
                ta, wa, tb, wb = (par.t, par.w, n.t, n.w) if forward else (n.t, n.w, par.t, par.w)
                if not self.edge_valid(wa, ta, wb, tb):
                    self.stats.broken_edges += 1
                    self.drop_subtree(tree, j)
                    return None
                n.edge_checked = True
        chain1 = [(self.T1[j].w, self.T1[j].t) for j in reversed(self.path(self.T1, i1))]
        chain2 = [(self.T2[j].w, self.T2[j].t) for j in self.path(self.T2, i2)]
        return chain1 + chain2

    def run(self) -> list[tuple[np.ndarray, float]] | None:
        for _ in range(self.p.n_max):
            self.stats.expansions += 1
            w_rand, t_rand = self.sample()
            i1 = self.nearest(self.T1, t_rand, before=True)
            i2 = self.nearest(self.T2, t_rand, before=False)
            if i1 < 0 or i2 < 0:
                continue
            chain = self.try_connect(i1, i2)
            if chain is not None:
                return chain
            self.expand(self.T1, i1, w_rand, t_rand, True)
            self.expand(self.T2, i2, w_rand, t_rand, False)
        return None


def _chain_samples(search: _Search, chain: list[tuple[np.ndarray, float]]) -> tuple[np.ndarray, np.ndarray]:
    Ws, Ts = [chain[0][0][None]], [np.array([chain[0][1]])]
    for (wa, ta), (wb, tb) in itertools.pairwise(chain):
        W, T = search.edge_samples(wa, ta, wb, tb, with_ends=True)
        Ws.append(W[1:])
        Ts.append(T[1:])
    return np.concatenate(Ws), np.concatenate(Ts)


def _retime(robot: Robot, db: ActionDatabase, q: np.ndarray, weights: np.ndarray, eef: int) -> np.ndarray:
    """Resample ``q`` so that the end effector's arc-length progress follows the example closest in duration."""
    duration = float(weights @ db.durations_s)
    ref = int(np.argmin(np.abs(db.durations_s - duration)))
    ref_path = robot.tree.fk_batch(db.motions[ref, : db.stroke_frame + 1])[:, eef, :3, 3]
    ref_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref_path, axis=0), axis=1))])
    sol_path = robot.tree.fk_batch(q)[:, eef, :3, 3]
    sol_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(sol_path, axis=0), axis=1))])
    if ref_s[-1] <= 0 or sol_s[-1] <= 0:
        return q
    tau = np.linspace(0.0, 1.0, len(q))
    progress = np.interp(tau, np.linspace(0.0, 1.0, len(ref_s)), ref_s / ref_s[-1])
    sigma = np.interp(progress * sol_s[-1], sol_s, np.arange(len(q)))
    i0 = np.clip(np.floor(sigma).astype(int), 0, len(q) - 2)
    f = (sigma - i0)[:, None]
    return q[i0] * (1 - f) + q[i0 + 1] * f


def _gaze(robot: Robot, q: np.ndarray, target_in_root: np.ndarray) -> np.ndarray:
    """Head pan and tilt turn toward the target, eased in over the first third of the motion."""
    head = robot.head
    if head is None:
        return q
    tree = robot.tree
    out = q.copy()
    eye = tree.fk(q[0])[head.camera_link, :3, 3]
    d = target_in_root - eye
    pan = float(np.arctan2(d[1], d[0]))
    tilt = float(np.arctan2(-d[2], np.hypot(d[0], d[1])))
    s = ease(np.linspace(0.0, 3.0, len(q)))
    for qi, angle in ((head.pan_q_index, pan), (head.tilt_q_index, tilt)):
        angle = float(np.clip(angle, tree.lower[qi], tree.upper[qi]))
        out[:, qi] = q[:, qi] * (1 - s) + angle * s
    return out


def pointing_goal(robot: Robot, db: ActionDatabase, target: np.ndarray) -> np.ndarray:
    """Where the fingertip goes to point at ``target``: on the ray from the shoulder, at the examples' reach."""
    arm = robot.arm(db.arm)
    centre = robot.tree.tree_joint_names.index(arm.joint_names[1]) + 1  # where the shoulder axes meet
    shoulder = robot.tree.fk(robot.home())[centre, :3, 3]
    reach = float(np.median(np.linalg.norm(db.reached_m - shoulder, axis=1)))
    d = target - shoulder
    dist = float(np.linalg.norm(d))
    return target.copy() if dist <= reach or dist < 1e-9 else shoulder + d * (reach / dist)


def contact_checker(robot: Robot, db: ActionDatabase, checker: CollisionChecker, target: np.ndarray,
                    ) -> CollisionChecker | None:
    """A checker that lets the hand touch the obstacles the target sits on (within CONTACT_RADIUS_M)."""
    target_w = checker.base_pose[:3, :3] @ target + checker.base_pose[:3, 3]
    near = [k for k, o in enumerate(checker.obstacle_set.obstacles)
            if float(o.signed_distance(target_w[None])[0]) < CONTACT_RADIUS_M]
    if not near:
        return None
    tree = robot.tree
    hand = tree.parent_of_link(robot.arm(db.arm).end_effector_link)
    bearing = {int(c) for c in robot.capsules.link}
    while hand > 0 and hand not in bearing:
        hand = tree.parent_of_link(hand)
    return checker.with_contact([tree.link_names[hand]], near)


def plan_action(robot: Robot, db: ActionDatabase, checker: CollisionChecker, target_in_root_m: np.ndarray,
                q_a: np.ndarray | None = None, params: PlannerParams | None = None, seed: int = 0) -> ActionPlan:
    """Plan the action of ``db`` to ``target_in_root_m`` (robot root frame) among the checker's obstacles."""
    p = params or PlannerParams()
    rng = np.random.default_rng(seed)
    stats = PlanStats()
    tree = robot.tree
    eef = robot.arm(db.arm).end_effector_link
    target = np.asarray(target_in_root_m, dtype=float)
    t0 = time.perf_counter()
    hand_goal = pointing_goal(robot, db, target) if db.action == "point" else target
    ib = inverse_blend(db, robot, hand_goal, k=p.k, tolerance_m=ACTION_TOLERANCE_M.get(db.action, 0.002) / 2)
    stats.ms_inverse_blending = (time.perf_counter() - t0) * 1e3
    frame_dt = db.frame_time_s
    empty = np.zeros((0, tree.n_q))

    def failure(reason: str, initial: np.ndarray = empty, collisions: np.ndarray | None = None,
                search: _Search | None = None) -> ActionPlan:
        return ActionPlan(False, reason, np.zeros(0), empty, -1, [], stats, ib.weights, ib.residual_m, initial,
                          np.zeros(len(initial), bool) if collisions is None else collisions,
                          (search.T1, search.T2) if search else ([], []), used_examples=ib.used, hand_goal_m=hand_goal)

    if not ib.success:
        return failure(f"inverse blending: {ib.reason} (residual {ib.residual_m * 1000:.1f} mm)")
    t1 = time.perf_counter()
    t_goal = float(db.stroke_frame)
    contact = contact_checker(robot, db, checker, target) if db.action in CONTACT_ACTIONS else None
    search = _Search(db, checker, p, rng, stats, t_goal, ib.used, ib.weights, contact)
    n_samples = int(round(t_goal * p.samples_per_frame)) + 1
    T = np.linspace(0.0, t_goal, n_samples)
    initial = search.postures(np.tile(ib.weights, (n_samples, 1)), T)
    collisions = search.collides(initial, T)
    stats.ms_initial_check = (time.perf_counter() - t1) * 1e3
    if not collisions.any():
        chain = [(ib.weights, 0.0), (ib.weights, t_goal)]
    else:
        if collisions[-1]:
            return failure("the goal posture q_g = M(w_g)(t_g) collides", initial, collisions)
        if collisions[0]:
            return failure("the start posture collides", initial, collisions)
        bad = np.nonzero(collisions)[0]
        t2 = time.perf_counter()
        search.seed(int(bad[0]), int(bad[-1]), n_samples)
        found = search.run()
        stats.ms_search = (time.perf_counter() - t2) * 1e3
        if found is None:
            return failure(f"no connection within N_max = {p.n_max} expansions", initial, collisions, search)
        chain = found
    t3 = time.perf_counter()
    W, Tc = _chain_samples(search, chain)
    planned = search.postures(W, Tc)

    def finish(motion: np.ndarray, use_gaze: bool) -> np.ndarray:
        if use_gaze:
            motion = _gaze(robot, motion, target)
        if q_a is not None:  # blend from the body's actual posture into the planned motion
            offset = np.asarray(q_a, dtype=float) - motion[0]
            fade = 1.0 - ease(np.linspace(0.0, 2.5, len(motion)))
            motion = motion + offset[None] * fade[:, None]
        return np.clip(motion, tree.lower, tree.upper)

    # the post-processing passes are kept only when the result stays collision-free
    options = []
    if p.retime:
        options.append((_retime(robot, db, planned, ib.weights, eef), True, p.gaze))
    options += [(planned, False, p.gaze), (planned, False, False)]
    reach = None
    retimed = False
    out_t = np.linspace(0.0, t_goal, len(planned))
    for motion, is_retimed, use_gaze in options:
        candidate = finish(motion, use_gaze)
        if not search.collides(candidate, out_t).any():
            reach, retimed = candidate, is_retimed
            break
    if reach is None:
        stats.ms_output = (time.perf_counter() - t3) * 1e3
        return failure("blending from q_a into the planned motion collides", initial, collisions, search)
    hold = np.repeat(reach[-1:], max(int(round(p.hold_s / (frame_dt / p.samples_per_frame))), 1), axis=0)
    q = np.concatenate([reach, hold, reach[::-1]])
    dt = frame_dt / p.samples_per_frame
    stats.ms_output = (time.perf_counter() - t3) * 1e3
    return ActionPlan(True, "", np.arange(len(q)) * dt, q, len(reach) - 1, [(w, t * frame_dt) for w, t in chain], stats,
                      ib.weights, ib.residual_m, initial, collisions, (search.T1, search.T2), retimed, ib.used, W,
                      hand_goal)
