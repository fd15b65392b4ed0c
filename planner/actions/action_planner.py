"""The action planner: a bidirectional search in the blending space of weights and time (paper Section IV).

Given the body's posture when the action starts (``q_a``), the target and an action
database:

1. **Start** — inverse blending gives ``w_g``; if ``M(w_g)`` is collision-free over
   [t_a, t_g] at the check resolution, it is the answer.
2. **Seeding** — otherwise ``M(w_g)`` is split at its invalid frames; a few frames
   equally spaced in time on the valid piece from t_a seed tree T1, on the valid piece
   to t_g tree T2 (only when ``q_g = M(w_g)(t_g)`` is valid). A search that has not
   connected after BLOCKED_CHECK_AFTER expansions stops when at some invalid frame every
   example's own posture collides too (then no blend is expected to pass there, and the
   planner says so: ``stop_when_blocked``).
3. **Sampling** — t_rand in [t_a + dt_a, t_g - dt_b] (biased toward nodes that failed
   to expand: obstacle proximity, within +-t_delta; and toward M(w_g)'s colliding frames,
   ``window_bias``); w_rand puts a weight in [0.5, 1]
   on one example m (biased toward examples outside the k of inverse blending) and
   scales the others of w_g down uniformly. The weight is drawn mostly near 1
   (``weight_power``): samples close to single examples, whose own motions are the
   detours the blending space offers (500 trials: 85 % solved with a uniform weight,
   about 89 % with this bias).
   Postures are checked by the checker specialised to the joints the search moves
   (planner.moving_check), all inside one compiled loop.
4. **Expansion** — the nodes of T1 and T2 closest in time with t1 < t_rand < t2; try to
   connect them, otherwise grow both toward (w_rand, t_rand) by t_delta; a node is
   inserted only if its posture is collision-free, and (``edge_probes``) three points of
   its edge to the parent too: fewer subtrees are dropped later for a broken edge.
5. **Lazy edges** — edges are checked at full resolution only once the trees connect;
   an invalid edge breaks the connection (the subtree behind it is dropped) and the
   search goes on, for at most N_max expansions.
6. **Solution** — the node chain, with ease-in/ease-out interpolation of the weights
   between adjacent nodes, sampled at the output rate (the same samples that were
   checked).
7. **Extensions** — the end effector's velocity profile re-timed toward the example
   most similar in duration; gaze: the head's pan and tilt track the target.
8. **Joint-space fallback** (not in the paper; off unless ``joint_fallback``) — when the
   search fails (blocked, or no connection within N_max), M(w_g) is kept outside its
   colliding window and the window is planned in joint space by RRT-Connect
   (planner.joint_rrt); the plan says ``fallback`` and why. On the bench about 10 % of
   the problems have no path in the blending space at all (bench/blend_space_ceiling.py).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..collision.collision import CollisionChecker
from ..collision.moving_check import link_positions, moving_joints, moving_kernel_args
from ..model.kinematics import KinematicTree
from ..model.memo import IdentityCache
from ..model.robot import Robot
from .action_db import ActionDatabase
from .action_spec import action_spec
from .blend_search import (
    STATUS_EXHAUSTED,
    STATUS_FOUND,
    blend_motion,
    blend_postures,
    chain_samples,
    collisions_along,
    first_blocked_time,
    search_kernel,
)
from .inverse_blending import DEFAULT_K, InverseBlendResult, inverse_blend
from .joint_rrt import joint_path, resample_by_arc_length

__all__ = ["PlannerParams", "BLOCKED_CHECK_AFTER", "Node", "PlanStats", "ActionPlan", "plan_action", "ease",
           "pointing_goal", "pointing_gap_deg", "contact_checker", "POINTING_REACH_SHARES", "shoulder_and_reach",
           "BODY_FORWARD"]

# Target precision by action (m): a press must land on the button; a point is judged by direction.
# Actions whose hand touches what the target sits on, and how near the target an obstacle must be to count.
CONTACT_RADIUS_M = 0.02
BODY_FORWARD = np.array([1.0, 0.0, 0.0])  # the robot's root frame faces +x


def ease(u: np.ndarray | float) -> np.ndarray:
    """Ease-in/ease-out (smoothstep) on [0, 1]."""
    v = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return v * v * (3.0 - 2.0 * v)


RETIME_TIME_SHARE = 0.3  # see _retime
SMOOTHING_SAMPLES = 2.5  # sigma of the output smoothing, in output samples (see _smooth)
START_FADE_SHARE = 0.4  # the offset from q_a to the blended motion fades out over this share of [t_a, t_g]


@dataclass(frozen=True)
class PlannerParams:
    k: int = DEFAULT_K
    n_max: int = 500
    t_delta_share: float = 0.12  # t_delta as a share of [t_a, t_g]
    w_step: float = 0.0  # > 0: weights may move this far (L1) per expansion; 0: in proportion to the time step
    w_metric_frames: float = 10.0  # nearest node: |dt| (frames) + this x |dw|_1; 0: nearest in time only (the paper)
    dt_a_share: float = 0.02  # sampling margins at both ends (share of [t_a, t_g]); see BENCHMARKS.md for 0.08
    dt_b_share: float = 0.02
    seeds_per_piece: int = 3
    outside_k_bias: float = 0.7  # probability of sampling an example outside the k of inverse blending
    obstacle_bias: float = 0.5  # probability of sampling time near nodes that failed to expand
    failed_node_threshold: int = 4  # failed expansions before a node counts as close to an obstacle
    # the weight on the sampled example is 1 - 0.5 u^weight_power (u uniform in [0, 1]): in [0.5, 1] as in the
    # paper, uniform for a power of 1, mostly near 1 (samples close to one example) for larger powers
    weight_power: float = 8.0
    # stop a search that has not connected after BLOCKED_CHECK_AFTER expansions when at some frame where M(w_g)
    # collides every example's own posture collides too (then no blend is expected to pass there; on 500 bench
    # problems none of those was solved even at N_max 3,000)
    stop_when_blocked: bool = True
    # a new node is inserted only when its posture and these points of its edge to the parent (1/2, 1/4, 3/4, ...)
    # are free; the edge at full resolution is still checked only once the trees connect (0: the node only, the
    # paper). 1,500 trials: 86.7 -> 87.2 % solved, 871 -> 621 postures checked a call
    edge_probes: int = 3
    # probability of sampling t_rand within t_delta of the frames where M(w_g) collides (where the trees must
    # meet); 1,500 trials: 87.1 -> 87.5 % solved, 12 % fewer postures checked
    window_bias: float = 0.5
    samples_per_frame: int = 2  # check and output resolution: samples per database frame
    margin_m: float = 0.0  # extra clearance demanded by the fast checker
    contact_window_share: float = 0.2  # contact actions: the hand may touch the target's obstacle this close to t_g
    hold_s: float = 0.3  # at the stroke before the return
    retime: bool = True
    gaze: bool = True
    time_limit_s: float = float("inf")  # wall-clock budget of the search (on top of N_max)
    # last resort when the blending search fails (blocked, or no connection within N_max): keep M(w_g) outside its
    # colliding window and plan the window in joint space (planner.joint_rrt); the plan says ``fallback``
    joint_fallback: bool = False
    fallback_max_iterations: int = 1000  # RRT-Connect iterations per attempt (two: the window, then the reach)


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
    edge_samples: int = 0  # postures checked along edges
    ms_inverse_blending: float = 0.0
    ms_initial_check: float = 0.0
    ms_search: float = 0.0
    ms_output: float = 0.0
    ms_fallback: float = 0.0  # the joint-space fallback (when the blending search failed and joint_fallback is on)
    fallback_iterations: int = 0
    fallback_segments: int = 0  # straight joint-space segments checked by the fallback

    @property
    def ms_total(self) -> float:
        return self.ms_inverse_blending + self.ms_initial_check + self.ms_search + self.ms_fallback + self.ms_output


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
    tree_source: _Search | None = None  # the search whose trees :attr:`trees` lists (built when first asked for)
    retimed: bool = False
    used_examples: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    sample_weights: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # weights of every planned sample
    hand_goal_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # where the end effector goes at t_g
    # the blending search failed (fallback_reason says why) and the colliding window of M(w_g) was re-planned in joint
    # space: the motion is the blend outside the window only (sample_weights there are w_g's)
    fallback: bool = False
    fallback_reason: str = ""
    search_failed: bool = False  # the blending search itself failed (blocked, or no connection), as ``reason`` says

    @property
    def fallback_applies(self) -> bool:
        """A failure of the blending search itself: the joint-space fallback's case."""
        return not self.success and self.search_failed and not self.fallback

    @property
    def trees(self) -> tuple[list[Node], list[Node]]:
        """T1 and T2 as node lists (for pictures and inspection; built on demand, they cost as much as a search)."""
        return self.tree_source.trees() if self.tree_source is not None else ([], [])


_CHUNK = 100  # expansions per compiled call (the time limit is checked between calls)
# expansions before a search that has not connected asks whether every example is blocked (stop_when_blocked); on
# the planner bench 90 % of the solved searches connect within 81
BLOCKED_CHECK_AFTER = 100


_LAYOUTS: IdentityCache[tuple[np.ndarray, np.ndarray, np.ndarray]] = IdentityCache()
_REF_ARCS: IdentityCache[np.ndarray] = IdentityCache(1024)
_SHOULDERS: IdentityCache[tuple[np.ndarray, float]] = IdentityCache()
_EYES: IdentityCache[np.ndarray] = IdentityCache()  # the camera's position by start posture (see _gaze)


def _motion_layout(motions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The examples frame-major, only the joints that vary across them (T, E, n_v), those joints' indices into q,
    and every joint's value where it does not (kept per motions array: a database is loaded once and planned with
    many times)."""

    def build() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        spread = np.ptp(motions, axis=(0, 1))
        varying = np.nonzero(spread > 0.0)[0].astype(np.int64)
        const = np.ascontiguousarray(np.where(spread > 0.0, 0.0, motions[0, 0]))
        return np.ascontiguousarray(motions.transpose(1, 0, 2)[:, :, varying]), varying, const

    return _LAYOUTS.get((motions,), None, build)


_ABOVE: IdentityCache[np.ndarray | None] = IdentityCache()


def _joints_above(tree: KinematicTree, fk_joints: np.ndarray, link: int) -> np.ndarray | None:
    """Those of ``fk_joints`` (tree order) above ``link`` in the tree; None when the link is not among their children
    (kept per tree, joint set and link)."""

    def build() -> np.ndarray | None:
        if link - 1 not in set(fk_joints.tolist()):
            return None
        return np.array([j for j in fk_joints if tree.is_below(link, int(j) + 1)], dtype=np.int64)  # (child j + 1)

    return _ABOVE.get((tree,), (fk_joints.tobytes(), link), build)


class _Search:
    """State of one bidirectional search: the trees (as arrays, for the compiled loop), postures, checks."""

    def __init__(self, db: ActionDatabase, checker: CollisionChecker, params: PlannerParams, stats: PlanStats,
                 t_goal: float, used: np.ndarray, w_goal: np.ndarray, contact_checker: CollisionChecker | None = None,
                 seed: int = 0, start_offset: np.ndarray | None = None,
                 kernel_cache: dict[bytes, tuple[tuple, tuple]] | None = None) -> None:  # type: ignore[type-arg]
        self.db, self.checker, self.p, self.stats = db, checker, params, stats
        self.contact_checker = contact_checker
        self.seed_value = seed
        self.t_contact = (1.0 - params.contact_window_share) * t_goal
        self.t_goal = t_goal
        self.used = np.asarray(used, dtype=np.int64)
        outside = np.ones(db.n_examples, dtype=bool)
        outside[self.used] = False
        self.outside = np.nonzero(outside)[0]
        self.w_goal = w_goal
        self.step = 1.0 / params.samples_per_frame
        self.t_delta = max(params.t_delta_share * t_goal, 2 * self.step)
        self.timed_out = False
        self.by_frame, self._varying, self._const = _motion_layout(db.motions)  # (T, E, n_v)
        # the motion starts from the body's posture q_a: q_a - M(w_g)(t_a), faded out by START_FADE_SHARE of the reach
        self.start_offset = np.zeros(db.motions.shape[2]) if start_offset is None else np.asarray(start_offset, float)
        self.fade_frames = START_FADE_SHARE * t_goal
        self._md: tuple | None = None  # type: ignore[type-arg]
        self._q_ref: np.ndarray | None = None
        self.moving = moving_joints(self._varying, self.start_offset)  # the joints the search's postures move
        # the specialised checkers by moving joints; searches of one plan with the same checkers may share them
        self._kernels: dict[bytes, tuple[tuple, tuple]] = {} if kernel_cache is None else kernel_cache  # type: ignore[type-arg]
        self.arrays: list[tuple[np.ndarray, ...]] = []
        self.sizes = np.zeros(2, dtype=np.int64)
        self.n_seeds = (0, 0)
        self.window = (0.0, 0.0)  # frames from M(w_g)'s first to its last colliding sample (set by seed)

    # -- postures and checks -------------------------------------------------------------------
    def postures(self, w: np.ndarray, t: np.ndarray) -> np.ndarray:
        """q(w_i, t_i) for weights (N, E) and fractional frames (N,) (the start offset faded in)."""
        out = np.empty((len(t), self.db.motions.shape[2]))
        blend_postures(self.motion_data(), np.ascontiguousarray(w, dtype=np.float64),
                       np.ascontiguousarray(t, dtype=np.float64), out)
        return out

    def motion(self, w: np.ndarray, t: np.ndarray) -> np.ndarray:
        """q(w, t_i) for one weight vector at fractional frames (N,): M(w) over t (the start offset faded in)."""
        out = np.empty((len(t), self.db.motions.shape[2]))
        blend_motion(self.motion_data(), np.ascontiguousarray(w, dtype=np.float64),
                     np.ascontiguousarray(t, dtype=np.float64), out)
        return out

    def reference_posture(self) -> np.ndarray:
        """A posture of the search: every joint that no search posture moves has its value here."""
        if self._q_ref is None:
            self._q_ref = self.postures(self.w_goal[None], np.zeros(1))[0]
        return self._q_ref

    def kernels(self, moving: np.ndarray | None = None) -> tuple[tuple, tuple]:  # type: ignore[type-arg]
        """The checkers (full, contact) specialised to the joints ``moving`` (default: those the search moves)."""
        moving = self.moving if moving is None else moving
        q_ref, m = self.reference_posture(), self.p.margin_m
        static = q_ref.copy()
        static[moving] = 0.0  # (the checkers depend on the reference posture's other joints only)
        key = np.asarray(moving, dtype=np.int64).tobytes() + static.tobytes()
        hit = self._kernels.get(key)
        if hit is None:
            cA = moving_kernel_args(self.checker, q_ref, moving, m)
            cB = moving_kernel_args(self.contact_checker, q_ref, moving, m) if self.contact_checker else cA
            hit = self._kernels[key] = (cA, cB)
        return hit

    def collides(self, Q: np.ndarray, T: np.ndarray, first_only: bool = False) -> np.ndarray:
        """Fast collision check of postures at frames T (the contact checker near the stroke); with first_only the
        entries after the first collision are left False."""
        Q = np.ascontiguousarray(Q, dtype=np.float64)
        moves = (Q != self.reference_posture()).any(axis=0)
        moves[self.moving] = True
        cA, cB = self.kernels(np.nonzero(moves)[0])
        out = np.zeros(len(Q), dtype=np.bool_)
        collisions_along(Q, np.ascontiguousarray(T, dtype=np.float64), self.t_contact,
                         self.contact_checker is not None, cA, cB, first_only, out)
        return out

    def link_path(self, Q: np.ndarray, link: int) -> np.ndarray:
        """Positions (N, 3) of ``link`` in the world (the checker's frame) along postures of the search."""
        cA = self.kernels()[0]
        tree = self.checker.robot.tree
        above = _joints_above(tree, cA[29], link)  # (every moving joint, the check's folded fixed ones too)
        if above is not None:  # a moving link: only the moving joints above it are recomputed
            chain = cA[:1] + (above,) + cA[2:]
            out = np.empty((len(Q), 3))
            link_positions(np.ascontiguousarray(Q, dtype=np.float64), chain, link, out)
            return out
        return tree.fk_batch(Q, self.checker.base_pose)[:, link, :3, 3]

    def blocked_time(self, T: np.ndarray) -> int:
        """Index of the first frame of T at which every example's own posture collides (-1: none is blocked)."""
        cA, cB = self.kernels()
        return int(first_blocked_time(self.motion_data(), np.ascontiguousarray(T, dtype=np.float64), self.t_contact,
                                      self.contact_checker is not None, cA, cB))

    def motion_data(self) -> tuple:  # type: ignore[type-arg]
        """The blended motions as the compiled code reads them (see planner.blend_search._posture)."""
        if self._md is None:
            self._md = (self.by_frame, self.start_offset, float(self.fade_frames), self._varying, self._const)
        return self._md

    def chain_samples(self, CW: np.ndarray, CT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weights and frames of a node chain's eased edges at the check resolution, both ends included (the
        samples the edge checks took)."""
        return chain_samples(self.motion_data(), np.ascontiguousarray(CW, dtype=np.float64),
                             np.ascontiguousarray(CT, dtype=np.float64), self.step)

    # -- trees -------------------------------------------------------------------------------------
    def seed(self, first_invalid: int, last_invalid: int, n_samples: int) -> None:
        """Seed T1 on [0, first_invalid) and T2 on (last_invalid, end] (sample indices of M(w_g))."""
        k = self.p.seeds_per_piece
        idx1 = _spread(0, max(first_invalid - 1, 0), k)
        # T2's root is the goal sample: seeds from t_g backward
        idx2 = _spread(n_samples - 1, min(last_invalid + 1, n_samples - 1), k)[::-1]
        E = self.db.n_examples
        self.arrays = []
        for idx in (idx1, idx2):
            # an expansion adds at most one node to each tree; entries past the tree's size are never read
            capacity = len(idx) + self.p.n_max + 1
            W = np.empty((capacity, E))
            T = np.empty(capacity)
            P = np.empty(capacity, dtype=np.int64)
            C = np.empty(capacity, dtype=np.bool_)
            F = np.zeros(capacity, dtype=np.int64)
            A = np.empty(capacity, dtype=np.bool_)
            n = len(idx)
            W[:n] = self.w_goal
            T[:n] = idx * self.step
            P[:n] = np.arange(-1, n - 1)
            C[:n] = True
            A[:n] = True
            self.arrays.append((W, T, P, C, F, A))
        self.sizes = np.array([len(idx1), len(idx2)], dtype=np.int64)
        self._counters = np.zeros(6, dtype=np.int64)
        self._result = np.zeros(2, dtype=np.int64)
        self._chunk = 0
        self._deadline: float | None = None
        self.paused = False
        self.window = (first_invalid * self.step, last_invalid * self.step)
        self.n_seeds = (len(idx1), len(idx2))

    def run(self, until: int | None = None) -> list[tuple[np.ndarray, float]] | None:
        """Expansions in compiled chunks until the trees connect, N_max is reached or time runs out. With
        ``until`` it pauses after that many expansions (``paused`` says so); a later call resumes exactly where it
        stopped, as one uninterrupted run would have gone on."""
        p = self.p
        md = self.motion_data()
        cA, cB = self.kernels()  # the checkers specialised to the joints this search moves
        lo, hi = p.dt_a_share * self.t_goal, (1.0 - p.dt_b_share) * self.t_goal
        counters, result = self._counters, self._result
        (W1, T1, P1, C1, F1, A1), (W2, T2, P2, C2, F2, A2) = self.arrays
        if self._deadline is None:
            self._deadline = time.perf_counter() + p.time_limit_s
        limit = p.n_max if until is None else min(until, p.n_max)
        done = int(counters[4])
        status = STATUS_EXHAUSTED
        timed_out = False
        while done < limit:
            n = min(_CHUNK, limit - done)
            status = search_kernel(md, self.w_goal, self.used, self.outside, self.step, self.t_delta, p.w_step,
                                   p.w_metric_frames, lo, hi, p.outside_k_bias, p.obstacle_bias,
                                   p.failed_node_threshold, p.weight_power, p.edge_probes, p.window_bias,
                                   self.window[0], self.window[1], n, self.t_contact,
                                   self.contact_checker is not None, cA, cB, self.seed_value * 7919 + self._chunk,
                                   W1, T1, P1, C1, F1, A1, W2, T2, P2, C2, F2, A2, self.sizes, counters, result)
            done = int(counters[4])
            self._chunk += 1
            if status == STATUS_FOUND:
                break
            if time.perf_counter() > self._deadline:
                timed_out = True
                break
        self.paused = status != STATUS_FOUND and not timed_out and done < p.n_max
        st = self.stats
        st.node_checks, st.edge_checks, st.connections_tried, st.broken_edges, st.expansions, st.edge_samples = (
            int(c) for c in counters)
        if status != STATUS_FOUND:
            self.timed_out = timed_out
            return None
        i1, i2 = int(result[0]), int(result[1])

        def root_path(P: np.ndarray, i: int) -> list[int]:
            out = []
            while i >= 0:
                out.append(i)
                i = int(P[i])
            return out

        chain1 = [(W1[j].copy(), float(T1[j])) for j in reversed(root_path(P1, i1))]
        chain2 = [(W2[j].copy(), float(T2[j])) for j in root_path(P2, i2)]
        return chain1 + chain2

    def trees(self) -> tuple[list[Node], list[Node]]:
        """The trees as node lists (for pictures and inspection)."""
        if not self.arrays:
            return [], []
        out = []
        for (W, T, P, C, F, A), n, seeds in zip(self.arrays, self.sizes, self.n_seeds, strict=True):
            out.append([Node(W[i].copy(), float(T[i]), int(P[i]), bool(C[i]), i < seeds, int(F[i]), bool(A[i]))
                        for i in range(int(n))])
        return out[0], out[1]


def _spread(start: int, stop: int, k: int) -> np.ndarray:
    """The distinct rounded values of k evenly spaced points from ``start`` to ``stop``, ascending (as
    ``np.unique(np.linspace(start, stop, k).round().astype(int))``, without its overhead)."""
    if k <= 1:
        return np.array([start])
    step = (stop - start) / (k - 1)
    return np.array(sorted({round(i * step + start) for i in range(k - 1)} | {stop}))


_GAUSS_TRUNCATE = 4.0  # the kernel reaches this many sigmas (as scipy.ndimage.gaussian_filter1d)


@functools.cache  # (a handful of sigmas in use)
def _gaussian_weights(sigma: float) -> np.ndarray:
    radius = int(_GAUSS_TRUNCATE * sigma + 0.5)
    k = np.arange(-radius, radius + 1)
    weights = np.exp(-0.5 * (k / sigma) ** 2)
    return weights / weights.sum()


@njit(cache=True)
def _convolve_nearest(q, weights, out):  # pragma: no cover - compiled
    """out = q convolved along axis 0 with ``weights`` (odd length, centred), edges repeated (mode "nearest")."""
    n = q.shape[0]
    r = weights.shape[0] // 2
    for i in range(n):
        for j in range(q.shape[1]):
            out[i, j] = 0.0
        for k in range(-r, r + 1):
            src = min(max(i + k, 0), n - 1)
            wk = weights[k + r]
            for j in range(q.shape[1]):
                out[i, j] += wk * q[src, j]


def _smooth(q: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Gaussian smoothing along time with both ends kept exactly (the start posture, the stroke): the corners left
    where the solution chain turns become bends (the result is collision-checked like the others)."""
    if len(q) < 3 or sigma_samples <= 0:
        return q
    out = np.empty_like(q)  # (compiled: a BLAS product here would wake its threads for a small matrix)
    _convolve_nearest(np.ascontiguousarray(q, dtype=np.float64), _gaussian_weights(float(sigma_samples)), out)
    u = _unit_column(len(q))
    return out + (1 - u) * (q[0] - out[0]) + u * (q[-1] - out[-1])


def _retime(robot: Robot, db: ActionDatabase, q: np.ndarray, weights: np.ndarray, eef: int,
            sol_path: np.ndarray | None = None) -> np.ndarray:
    """Resample ``q`` so that the end effector's progress follows that of the example closest in duration.

    Progress is the hand's arc length mixed with normalised time (RETIME_TIME_SHARE of it): where the
    hand stands still (the examples' rest at the start, the joints moving under a still hand) pure arc
    length would skip those samples in no time; the mix bounds the speed-up to 1 / RETIME_TIME_SHARE.
    """
    duration = float(weights @ db.durations_s)
    ref = int(np.argmin(np.abs(db.durations_s - duration)))

    def arc_length() -> np.ndarray:  # the example's hand arc length, once per database and example
        ref_path = robot.tree.fk_batch(db.motions[ref, : db.stroke_frame + 1])[:, eef, :3, 3]
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref_path, axis=0), axis=1))])

    ref_s = _REF_ARCS.get((db.motions, robot), (ref, eef), arc_length)
    if sol_path is None:
        sol_path = robot.tree.fk_batch(q)[:, eef, :3, 3]
    out = np.empty_like(q)
    if not _retime_into(np.ascontiguousarray(q, dtype=np.float64), ref_s,
                        np.ascontiguousarray(sol_path, dtype=np.float64), RETIME_TIME_SHARE, out):
        return q
    return out


@njit(cache=True)
def _unit_ramp(n):  # pragma: no cover - compiled
    """np.linspace(0.0, 1.0, n), the same floats."""
    out = np.empty(n)
    step = 1.0 / (n - 1) if n > 1 else 0.0
    for i in range(n):
        out[i] = i * step
    if n > 1:
        out[n - 1] = 1.0
    return out


@njit(cache=True)
def _retime_into(q, ref_s, sol_path, a, out):  # pragma: no cover - compiled
    """_retime's resampling of q into out; False (out untouched) when either hand path has no length."""
    n = q.shape[0]
    sol_s = np.empty(n)
    sol_s[0] = 0.0
    for i in range(1, n):
        dx = sol_path[i, 0] - sol_path[i - 1, 0]
        dy = sol_path[i, 1] - sol_path[i - 1, 1]
        dz = sol_path[i, 2] - sol_path[i - 1, 2]
        sol_s[i] = sol_s[i - 1] + math.sqrt(dx * dx + dy * dy + dz * dz)
    if ref_s[-1] <= 0 or sol_s[-1] <= 0:
        return False
    ref_ramp = _unit_ramp(ref_s.shape[0])
    tau = _unit_ramp(n)
    ref_p = (1 - a) * ref_s / ref_s[-1] + a * ref_ramp
    sol_p = (1 - a) * sol_s / sol_s[-1] + a * tau
    progress = np.interp(tau, ref_ramp, ref_p)
    sigma = np.interp(progress, sol_p, np.arange(n) * 1.0)
    for i in range(n):
        i0 = min(max(int(math.floor(sigma[i])), 0), n - 2)
        f = sigma[i] - i0
        for j in range(q.shape[1]):
            out[i, j] = q[i0, j] * (1 - f) + q[i0 + 1, j] * f
    return True


@functools.cache  # (a few lengths in use)
def _gaze_ramp(n: int) -> np.ndarray:
    """The gaze's ease-in over the first third of n samples (read-only)."""
    ramp = ease(np.linspace(0.0, 3.0, n))
    ramp.flags.writeable = False
    return ramp


def _frame_grid(t_goal: float, n: int) -> np.ndarray:
    """np.linspace(0, t_goal, n): frames of n samples over the reach (a copy of the one kept per t_goal and n; the
    compiled code is never handed read-only arrays, which numba would compile once more for)."""
    return _frame_grid_kept(t_goal, n).copy()


@functools.cache  # (a database's stroke frame, a few sample counts)
def _frame_grid_kept(t_goal: float, n: int) -> np.ndarray:
    return np.linspace(0.0, t_goal, n)


@functools.cache
def _unit_column(n: int) -> np.ndarray:
    """np.linspace(0, 1, n) as a column (read-only)."""
    column = np.linspace(0.0, 1.0, n)[:, None]
    column.flags.writeable = False
    return column


def _gaze(robot: Robot, q: np.ndarray, target_in_root: np.ndarray) -> np.ndarray:
    """Head pan and tilt turn toward the target, eased in over the first third of the motion."""
    head = robot.head
    if head is None:
        return q
    tree = robot.tree
    out = q.copy()
    eye = _EYES.get((robot,), q[0].tobytes(), lambda: tree.fk(q[0])[head.camera_link, :3, 3].copy())
    d = target_in_root - eye
    pan = float(np.arctan2(d[1], d[0]))
    tilt = float(np.arctan2(-d[2], np.hypot(d[0], d[1])))
    s = _gaze_ramp(len(q))
    for qi, angle in ((head.pan_q_index, pan), (head.tilt_q_index, tilt)):
        angle = min(max(angle, float(tree.lower[qi])), float(tree.upper[qi]))
        out[:, qi] = q[:, qi] * (1 - s) + angle * s
    return out


def shoulder_and_reach(robot: Robot, db: ActionDatabase) -> tuple[np.ndarray, float]:
    """Where the acting arm's shoulder axes meet in the rest posture (root frame), and the examples' median reach
    from there (kept per pair)."""

    def build() -> tuple[np.ndarray, float]:
        shoulder = robot.tree.fk(robot.home())[robot.shoulder_centre_link(db.arm), :3, 3].copy()
        return shoulder, float(np.median(np.linalg.norm(db.reached_m - shoulder, axis=1)))

    return _SHOULDERS.get((robot, db), None, build)


def _joint_fallback(search: _Search, robot: Robot, initial: np.ndarray, T: np.ndarray, bad: np.ndarray,
                   iterations: int, seed: int, stats: PlanStats) -> np.ndarray | None:
    """M(w_g) (``initial``, at frames T) with its colliding window re-planned in joint space: first between the
    free postures t_delta before and after the window, then, failing that, over the whole reach (q_a to q_g).
    The acting arm's path is spread evenly by joint-space arc length over the window's samples; the other joints
    the blend moves go straight from the window's first posture to its last (the motion is checked whole after)."""
    n = len(T)
    margin = int(round(search.t_delta / search.step))
    # only the acting arm is searched: the rest (the other arm's counter-motion, the head) goes on from the window's
    # first posture to its last as the blend had it, instead of wandering through joint space with the search
    arm = np.intersect1d(search.moving, np.asarray(robot.arm(search.db.arm).q_indices, dtype=np.int64))
    joints = arm if len(arm) else search.moving
    others = np.setdiff1d(search.moving, joints)
    cA, cB = search.kernels(joints)
    q_ref = search.reference_posture()
    tree = robot.tree
    attempts = [(max(int(bad[0]) - margin, 0), min(int(bad[-1]) + margin, n - 1)), (0, n - 1)]
    for attempt, (i, j) in enumerate(dict.fromkeys(attempts)):
        # near the stroke of a contact action the hand may touch the target's obstacle: the contact checker there
        c = cB if (search.contact_checker is not None and T[j] >= search.t_contact) else cA
        path, counters = joint_path(c, joints, tree.lower, tree.upper, q_ref, initial[i], initial[j],
                                    seed=seed * 31 + attempt, max_iterations=iterations)
        stats.fallback_iterations += int(counters[0])
        stats.fallback_segments += int(counters[2])
        if path is not None:
            out = initial.copy()
            out[i:j + 1] = resample_by_arc_length(path, j - i + 1)
            s = np.linspace(0.0, 1.0, j - i + 1)[:, None]
            out[i:j + 1, others] = (1.0 - s) * initial[i, others] + s * initial[j, others]
            return out
    return None


POINTING_REACH_SHARES = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)  # where the goal posture collides, the fingertip comes back the ray


def pointing_goal(robot: Robot, db: ActionDatabase, target: np.ndarray, reach_share: float = 1.0) -> np.ndarray:
    """Where the fingertip goes to point at ``target``: on the ray from the shoulder, at ``reach_share`` of the
    examples' reach."""
    shoulder, reach = shoulder_and_reach(robot, db)
    reach *= reach_share
    d = target - shoulder
    dist = float(np.linalg.norm(d))
    return target.copy() if dist <= reach or dist < 1e-9 else shoulder + d * (reach / dist)


def pointing_gap_deg(robot: Robot, db: ActionDatabase, target: np.ndarray) -> float:
    """The angle (deg) between the ray from the shoulder to ``target`` and the nearest of the examples' stroke rays
    (where their fingertips point): how far outside the pointing examples' span a target lies."""
    shoulder, _ = shoulder_and_reach(robot, db)
    rays = db.reached_m - shoulder
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    d = np.asarray(target, dtype=float) - shoulder
    cosines = rays @ (d / max(float(np.linalg.norm(d)), 1e-12))
    return float(np.degrees(np.arccos(np.clip(cosines.max(), -1.0, 1.0))))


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
    stats = PlanStats()
    tree = robot.tree
    eef = robot.arm(db.arm).end_effector_link
    target = np.asarray(target_in_root_m, dtype=float)
    t0 = time.perf_counter()
    spec = action_spec(db.action)
    # a point aims its ray; a contact action may aim past its target, straight ahead of the body, into the surface
    hand_goal = pointing_goal(robot, db, target) if spec.points else target + spec.contact_depth_m * BODY_FORWARD
    ib = inverse_blend(db, robot, hand_goal, k=p.k, tolerance_m=spec.tolerance_m / 2)
    stats.ms_inverse_blending = (time.perf_counter() - t0) * 1e3
    t_goal = float(db.stroke_frame)
    kernel_cache: dict[bytes, tuple[tuple, tuple]] = {}  # type: ignore[type-arg]  # (shared by the plan's searches)
    contact: CollisionChecker | None = None
    searches: list[tuple[InverseBlendResult, _Search]] = []

    def search_for(res: InverseBlendResult) -> _Search:
        """The search from q_a with res's weights as w_g (one per inverse-blending result)."""
        nonlocal contact
        for known, search in searches:
            if known is res:
                return search
        if not searches and spec.contact:  # (the contact checker once, and only for a plan that gets this far)
            contact = contact_checker(robot, db, checker, target)
        offset = None if q_a is None else np.asarray(q_a, dtype=float) - res.weights @ db.motions[:, 0]
        search = _Search(db, checker, p, stats, t_goal, res.used, res.weights, contact, seed, offset, kernel_cache)
        searches.append((res, search))
        return search

    def goal_collides(res: InverseBlendResult) -> bool:
        """M(w_g)(t_g) collides (checked as the initial motion's last sample will be, by the search's checker)."""
        s, at = search_for(res), np.array([t_goal])
        return bool(s.collides(s.motion(res.weights, at), at)[0])

    if spec.points:  # a point is judged by its direction: back along the ray when blocked or out of the blends' reach
        for share in POINTING_REACH_SHARES[1:]:
            if ib.success and not goal_collides(ib):
                break
            goal = pointing_goal(robot, db, target, share)
            nearer = inverse_blend(db, robot, goal, k=p.k, tolerance_m=spec.tolerance_m / 2)
            if nearer.success or (not ib.success and nearer.residual_m < ib.residual_m):
                hand_goal, ib = goal, nearer
        stats.ms_inverse_blending = (time.perf_counter() - t0) * 1e3
    frame_dt = db.frame_time_s
    empty = np.zeros((0, tree.n_q))

    def failure(reason: str, initial: np.ndarray = empty, collisions: np.ndarray | None = None,
                search: _Search | None = None, search_failed: bool = False) -> ActionPlan:
        return ActionPlan(False, reason, np.zeros(0), empty, -1, [], stats, ib.weights, ib.residual_m, initial,
                          np.zeros(len(initial), bool) if collisions is None else collisions,
                          search, used_examples=ib.used, hand_goal_m=hand_goal, search_failed=search_failed)

    if not ib.success:
        why = f"inverse blending: {ib.reason} (residual {ib.residual_m * 1000:.1f} mm)"
        if spec.points:  # a point misses by its direction: say how far the examples' directions are from the target's
            why += f"; the nearest example points {pointing_gap_deg(robot, db, target):.0f} deg from the target"
        return failure(why)
    t1 = time.perf_counter()
    search = search_for(ib)
    n_samples = int(round(t_goal * p.samples_per_frame)) + 1
    T = _frame_grid(t_goal, n_samples)
    initial = search.motion(ib.weights, T)
    collisions = search.collides(initial, T)
    stats.ms_initial_check = (time.perf_counter() - t1) * 1e3
    fallback_reason = ""
    fallback_q: np.ndarray | None = None
    if not collisions.any():
        chain = [(ib.weights, 0.0), (ib.weights, t_goal)]
    else:
        if collisions[-1]:
            return failure("the goal posture q_g = M(w_g)(t_g) collides", initial, collisions)
        if collisions[0]:
            return failure("the start posture collides", initial, collisions)
        bad = np.nonzero(collisions)[0]
        t2 = time.perf_counter()
        why = ""
        search.seed(int(bad[0]), int(bad[-1]), n_samples)
        # most searches connect within their first expansions: only a search that has not is asked whether it can
        found = search.run(until=BLOCKED_CHECK_AFTER if p.stop_when_blocked else None)
        if found is None and search.paused:
            i_blocked = search.blocked_time(T[bad])
            if i_blocked >= 0:
                why = (f"every one of the {db.n_examples} examples collides on its own at "
                       f"t = {T[bad][i_blocked] * frame_dt:.2f} s, so no blend of them is expected to pass the "
                       f"obstacle there (a heuristic; stop_when_blocked=False searches anyway)")
            else:
                found = search.run()
        if found is None and not why:
            why = (f"time limit of {p.time_limit_s * 1e3:.0f} ms reached after {stats.expansions} expansions"
                   if search.timed_out else f"no connection within N_max = {p.n_max} expansions")
        stats.ms_search = (time.perf_counter() - t2) * 1e3
        if found is None:
            if not p.joint_fallback:
                return failure(why, initial, collisions, search, search_failed=True)
            t_r = time.perf_counter()
            fallback_q = _joint_fallback(search, robot, initial, T, bad, p.fallback_max_iterations, seed, stats)
            stats.ms_fallback = (time.perf_counter() - t_r) * 1e3
            if fallback_q is None:
                return failure(f"{why}; the joint-space fallback found no path either", initial, collisions, search,
                               search_failed=True)
            fallback_reason = why
        else:
            chain = found
    t3 = time.perf_counter()
    if fallback_q is not None:
        chain = [(ib.weights, 0.0), (ib.weights, t_goal)]
        W, Tc, planned = np.tile(ib.weights, (len(T), 1)), T, fallback_q
    else:
        W, Tc = search.chain_samples(np.array([w for w, _ in chain]), np.array([t for _, t in chain]))
        planned = search.postures(W, Tc)

    def finish(motion: np.ndarray, use_gaze: bool) -> np.ndarray:
        if use_gaze:  # (the blend from q_a is part of every posture of the search, see _Search.postures)
            motion = _gaze(robot, motion, target)
        return np.clip(motion, tree.lower, tree.upper)

    # the post-processing passes are kept only when the result stays collision-free
    options = []
    if p.retime:
        # (the hand's arc length is all the re-timing reads, so the world frame serves as well as the root's)
        retimed_q = _retime(robot, db, planned, ib.weights, eef, search.link_path(planned, eef))
        options += [(_smooth(retimed_q, SMOOTHING_SAMPLES), True, p.gaze), (retimed_q, True, p.gaze)]
    options += [(planned, False, p.gaze), (planned, False, False)]
    reach = None
    retimed = False
    out_t = _frame_grid(t_goal, len(planned))
    for motion, is_retimed, use_gaze in options:
        candidate = finish(motion, use_gaze)
        if not search.collides(candidate, out_t, first_only=True).any():
            reach, retimed = candidate, is_retimed
            break
    if reach is None:
        stats.ms_output = (time.perf_counter() - t3) * 1e3
        return failure("the output motion collides (gaze, re-timing and joint clipping all tried)", initial, collisions,
                       search)
    hold = np.repeat(reach[-1:], max(int(round(p.hold_s / (frame_dt / p.samples_per_frame))), 1), axis=0)
    q = np.concatenate([reach, hold, reach[::-1]])
    dt = frame_dt / p.samples_per_frame
    stats.ms_output = (time.perf_counter() - t3) * 1e3
    return ActionPlan(True, "", np.arange(len(q)) * dt, q, len(reach) - 1, [(w, t * frame_dt) for w, t in chain], stats,
                      ib.weights, ib.residual_m, initial, collisions, search, retimed, ib.used, W,
                      hand_goal, bool(fallback_reason), fallback_reason)
