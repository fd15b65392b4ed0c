"""Locomotion: the motion graph unrolled by A* into a walk on the floor (paper Section III).

Every segment of the graph is turned into a root path in its own frame (the root at
the origin, facing +x, at its first frame), scaled from the clips' leg-length units to
the robot's legs. A transition's Kovar alignment gives the rigid 2D transform from the
next segment's frame into the previous one's, so a walk is a product of 3x3 transforms.
A* expands, from the start placement, the successors of the current segment whose
swept body (the robot's capsules at the root poses along the segment) is collision-free,
with the time walked as cost and the straight-line time to the target's reach as
cost-to-go. Nodes whose end placement is within reach of the target are yielded to the
caller (the coordination of paper Fig. 3 hands them to the action planner) and the
search goes on when the caller asks for more.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from .motion_graph import MotionGraph, WalkClip, _heading

__all__ = ["SegmentPath", "WalkNode", "ReachRegion", "segment_paths", "transition_transforms", "unroll",
           "distinct_successors", "on_the_spot_segments", "ON_THE_SPOT_RADIUS_LEGS", "sideways_segments",
           "SIDEWAYS_RATIO", "SIDEWAYS_MAX_TURN_RAD",
           "walk_root_path", "se2", "se2_xyyaw"]

SWEEP_STRIDE = 2  # root poses checked along a segment: every SWEEP_STRIDE-th frame and the last
TRANSITION_BLEND_FRAMES = 8  # a transition's root offset is faded out over this many frames (walk_root_path)
_CELL_M = 0.03  # closed-set resolution of the search (position)
_CELL_RAD = math.pi / 12  # (heading)
DEFAULT_GREED = 2.0


ON_THE_SPOT_RADIUS_LEGS = 0.5  # a segment turning around a circle smaller than this (in leg lengths) turns on the spot
SIDEWAYS_RATIO, SIDEWAYS_MAX_TURN_RAD = 2.0, math.radians(10.0)  # a segment going mostly across its heading side-steps


def se2(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def se2_xyyaw(T: np.ndarray) -> tuple[float, float, float]:
    return float(T[0, 2]), float(T[1, 2]), float(math.atan2(T[1, 0], T[0, 0]))


@dataclass(frozen=True)
class SegmentPath:
    """A segment's root path in its own frame (metres, radians), one row per frame."""

    segment: int
    root_xy_m: np.ndarray  # (n, 2)
    yaw_rad: np.ndarray  # (n,)
    frame_time_s: float

    @property
    def duration_s(self) -> float:
        return (len(self.yaw_rad) - 1) * self.frame_time_s

    @property
    def end(self) -> np.ndarray:
        """The last frame's root as a 3x3 transform of the segment's frame."""
        return se2(float(self.root_xy_m[-1, 0]), float(self.root_xy_m[-1, 1]), float(self.yaw_rad[-1]))


def _clip_frame(clip: WalkClip, frame: int) -> np.ndarray:
    """Clip coordinates -> the frame of the root at ``frame`` (facing +x), leg-length units."""
    r = clip.positions[frame, clip.root]
    h = _heading(clip, frame)
    return np.linalg.inv(se2(float(r[0]), float(r[1]), float(math.atan2(h[1], h[0]))))


def segment_paths(graph: MotionGraph, scale_m: float, frame_time_s: float) -> list[SegmentPath]:
    """The root path of every segment in its own frame, lengths multiplied by ``scale_m`` (the robot's leg length
    over the clips' unit)."""
    out = []
    for si, seg in enumerate(graph.segments):
        clip = graph.clips[seg.clip]
        F = _clip_frame(clip, seg.start)
        frames = range(seg.start, seg.end + 1)
        root = clip.positions[seg.start:seg.end + 1, clip.root, :2]
        local = (F[:2, :2] @ root.T).T + F[:2, 2]
        yaw0 = math.atan2(F[1, 0], F[0, 0])
        yaws = np.unwrap([math.atan2(h[1], h[0]) + yaw0 for h in (_heading(clip, f) for f in frames)])
        out.append(SegmentPath(si, local * scale_m, np.asarray(yaws), frame_time_s))
    return out


def transition_transforms(graph: MotionGraph, scale_m: float) -> dict[tuple[int, int], np.ndarray]:
    """For each kept transition (s, t): the 3x3 transform from segment t's frame into segment s's frame.

    Segment t starts where the alignment puts it: x_s = T(x_t) in clip coordinates (Kovar's
    rotation about z and floor translation), so frame_t -> frame_s = F_s . T . F_t^-1.
    """
    out: dict[tuple[int, int], np.ndarray] = {}
    frames = {i: _clip_frame(graph.clips[graph.segments[i].clip], graph.segments[i].start)
              for i in graph.kept.tolist()}
    for tr in graph.kept_transitions():
        align = se2(tr.translation[0], tr.translation[1], tr.rotation_rad)
        M = frames[tr.source] @ align @ np.linalg.inv(frames[tr.target])
        M[:2, 2] *= scale_m
        out[(tr.source, tr.target)] = M
    return out


@dataclass(frozen=True)
class ReachRegion:
    """Where the body may stand to act: the root within [min, max] of the target on the floor, facing it."""

    target_xy_m: tuple[float, float]
    min_distance_m: float
    max_distance_m: float
    max_heading_error_rad: float = math.radians(35.0)
    # a target to be approached along a direction (a press into a wall): the body faces along ``approach_xy`` (a
    # unit vector on the floor), within ``max_approach_error_rad``, as the examples push straight ahead of the body
    approach_xy: tuple[float, float] | None = None
    max_approach_error_rad: float = math.radians(15.0)

    def contains(self, x: float, y: float, yaw: float) -> bool:
        dx, dy = self.target_xy_m[0] - x, self.target_xy_m[1] - y
        d = math.hypot(dx, dy)
        err = abs((math.atan2(dy, dx) - yaw + math.pi) % (2 * math.pi) - math.pi)
        return (self.min_distance_m <= d <= self.max_distance_m and err <= self.max_heading_error_rad
                and self.approach_error_rad(yaw) <= self.max_approach_error_rad)

    def approach_error_rad(self, yaw: float) -> float:
        """The angle between the body's heading and the approach direction on the floor (0 without one)."""
        if self.approach_xy is None:
            return 0.0
        return abs((yaw - math.atan2(self.approach_xy[1], self.approach_xy[0]) + math.pi) % (2 * math.pi) - math.pi)

    def distance_to(self, x: float, y: float) -> float:
        """How far (on the floor) a root at (x, y) is from the region's ring; 0 inside."""
        d = math.hypot(self.target_xy_m[0] - x, self.target_xy_m[1] - y)
        return max(0.0, d - self.max_distance_m, self.min_distance_m - d)

    def distances_to(self, xy: np.ndarray) -> np.ndarray:
        """:meth:`distance_to` for (N, 2) positions."""
        d = np.hypot(xy[:, 0] - self.target_xy_m[0], xy[:, 1] - self.target_xy_m[1])
        return np.maximum(0.0, np.maximum(d - self.max_distance_m, self.min_distance_m - d))

    def approachable(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: roots at ``xy`` (N, 2) that can face the target and the approach direction at once (the target
        within the facing tolerance of a heading within the approach's); all True without one."""
        if self.approach_xy is None:
            return np.ones(len(xy), dtype=bool)
        bearing = np.arctan2(self.target_xy_m[1] - xy[:, 1], self.target_xy_m[0] - xy[:, 0])
        err = np.abs((bearing - math.atan2(self.approach_xy[1], self.approach_xy[0]) + math.pi) % (2 * math.pi) - math.pi)
        return err <= self.max_approach_error_rad + self.max_heading_error_rad


@dataclass(frozen=True)
class WalkNode:
    segment: int
    frame_to_world: np.ndarray  # 3x3: the segment's frame in the world
    end_in_world: tuple[float, float, float]  # the root at the segment's last frame: x_m, y_m, yaw_rad
    time_s: float  # walked until the end of this segment
    parent: WalkNode | None

    def chain(self) -> list[WalkNode]:
        out: list[WalkNode] = []
        node: WalkNode | None = self
        while node is not None:
            out.append(node)
            node = node.parent
        return out[::-1]


@dataclass
class UnrollStats:
    expansions: int = 0
    generated: int = 0
    swept_rejected: int = 0
    candidates: int = 0


def on_the_spot_segments(paths: list[SegmentPath], leg_m: float) -> set[int]:
    """The segments that turn on the spot: around a circle of radius (path length over turn) under
    ON_THE_SPOT_RADIUS_LEGS leg lengths ``leg_m``."""
    out = set()
    for p in paths:
        turn = abs(float(p.yaw_rad[-1] - p.yaw_rad[0]))
        length = float(np.linalg.norm(np.diff(p.root_xy_m, axis=0), axis=1).sum())
        if turn > 1e-6 and length < ON_THE_SPOT_RADIUS_LEGS * leg_m * turn:
            out.add(p.segment)
    return out


def sideways_segments(paths: list[SegmentPath]) -> set[int]:
    """The segments that side-step: the root goes more than SIDEWAYS_RATIO times further across its heading than
    along it, turning less than SIDEWAYS_MAX_TURN_RAD."""
    out = set()
    for p in paths:
        d = p.root_xy_m[-1] - p.root_xy_m[0]
        c, s = math.cos(float(p.yaw_rad[0])), math.sin(float(p.yaw_rad[0]))
        along, across = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        if abs(across) > SIDEWAYS_RATIO * abs(along) and abs(float(p.yaw_rad[-1] - p.yaw_rad[0])) < SIDEWAYS_MAX_TURN_RAD:
            out.add(p.segment)
    return out


def distinct_successors(graph: MotionGraph, paths: list[SegmentPath], transforms: dict[tuple[int, int], np.ndarray],
                        start_only: set[int] | frozenset[int] = frozenset()) -> dict[int, list[int]]:
    """For each segment, its successors with one per distinct outcome: successors whose segment ends in the same
    floor cell and heading cell on the same crossing phase (in the source's frame) would be merged by the search
    anyway, so only the shortest of them is kept (the swept-volume checks of the others are saved). Segments in
    ``start_only`` (turns on the spot) follow only each other: a walk turns on the spot before it sets off, never
    on its way (there every heading variant of every place would be one more placement to try)."""
    best: dict[tuple[int, int, int, int, int], tuple[float, int]] = {}
    for (s, t), M in transforms.items():
        if t in start_only and s not in start_only:
            continue
        x, y, yaw = se2_xyyaw(M @ paths[t].end)
        key = (s, graph.segments[t].phase, round(x / _CELL_M), round(y / _CELL_M), round(yaw / _CELL_RAD))
        if key not in best or paths[t].duration_s < best[key][0]:
            best[key] = (paths[t].duration_s, t)
    out: dict[int, list[int]] = {}
    for key, (_, t) in sorted(best.items()):
        out.setdefault(key[0], []).append(t)
    return out


def unroll(graph: MotionGraph, paths: list[SegmentPath], transforms: dict[tuple[int, int], np.ndarray],
           start_xyyaw: tuple[float, float, float], region: ReachRegion, sweep_collides: Callable[[np.ndarray], bool],
           start_segments: list[int] | None = None, max_expansions: int = 20000, stats: UnrollStats | None = None,
           deadline: Callable[[], bool] | None = None, guide: Callable[[float, float], float] | None = None,
           greed: float = DEFAULT_GREED, successors: dict[int, list[int]] | None = None,
           near_only: set[int] | frozenset[int] = frozenset(), near_m: float = math.inf,
           sweeps_collide: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> Iterator[WalkNode]:
    """A* over (segment, placement); yields nodes whose end placement lies in ``region``, best first.

    ``sweep_collides(root_poses_world (n, 3))`` decides whether a segment placed in the world may be walked;
    ``sweeps_collide(root_poses_world (N, 3), bounds (k + 1,))``, when given, decides it for the k successors of a
    node at once (successor j's poses are bounds[j] to bounds[j + 1] - 1; (k,) bool), as ``sweep_collides`` would
    one by one;
    ``guide(x, y)``, when given, is the cost-to-go in metres along a floor-plan path (paper Fig. 2) and
    replaces the straight-line distance. ``greed`` > 1 weights the cost-to-go (weighted A*: walks at most
    ``greed`` times longer than the shortest, found with far fewer expansions). Placements are merged per
    crossing phase and floor cell, so two segments ending in the same place on the same foot count once.
    Segments in ``near_only`` (side-steps) are walked only from within ``near_m`` of the region: they adjust a
    placement, and on the way there they would only add sideways variants of every place to the search.
    """
    st = stats or UnrollStats()
    speed = max((float(np.linalg.norm(p.end[:2, 2])) / p.duration_s for p in paths if p.duration_s > 0), default=1.0)
    if successors is None:
        successors = distinct_successors(graph, paths, transforms)
    keep = graph.kept.tolist()
    starts = keep if start_segments is None else [s for s in start_segments if s in set(keep)]
    W0 = se2(*start_xyyaw)
    counter = 0
    heap: list[tuple[float, int, WalkNode]] = []
    closed: set[tuple[int, int, int, int]] = set()

    def cost_to_go(x: float, y: float) -> float:
        d = region.distance_to(x, y) if guide is None else guide(x, y)
        return d / speed

    def push(node: WalkNode) -> None:
        nonlocal counter
        x, y, _ = node.end_in_world
        heapq.heappush(heap, (node.time_s + greed * cost_to_go(x, y), counter, node))
        counter += 1

    swept: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, float]] = {}

    def swept_path(segment: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The root poses checked along a segment (its own frame), its end and its duration (kept per call)."""
        hit = swept.get(segment)
        if hit is None:
            p = paths[segment]
            idx = list(range(0, len(p.yaw_rad), SWEEP_STRIDE))
            if idx[-1] != len(p.yaw_rad) - 1:
                idx.append(len(p.yaw_rad) - 1)
            hit = swept[segment] = (p.root_xy_m[idx], p.yaw_rad[idx], p.end, p.duration_s)
        return hit

    def one_by_one(poses: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        return np.array([sweep_collides(poses[a:b]) for a, b in itertools.pairwise(bounds.tolist())], dtype=bool)

    check = one_by_one if sweeps_collide is None else sweeps_collide

    def place(segments: list[int], frames: list[np.ndarray], t0: float, parent: WalkNode | None) -> None:
        """Place each segment at its frame (after ``parent``, at ``t0``), check their sweeps in one call and push
        those that may be walked."""
        sweeps = [swept_path(t) for t in segments]
        bounds = np.zeros(len(segments) + 1, dtype=np.int64)
        np.cumsum([len(sw[1]) for sw in sweeps], out=bounds[1:])
        poses = np.empty((int(bounds[-1]), 3))
        for k, (W, sw) in enumerate(zip(frames, sweeps, strict=True)):
            rows = slice(int(bounds[k]), int(bounds[k + 1]))
            poses[rows, :2] = sw[0] @ W[:2, :2].T + W[:2, 2]
            poses[rows, 2] = sw[1] + math.atan2(W[1, 0], W[0, 0])
        hits = check(poses, bounds)
        for t, W, sw, hit in zip(segments, frames, sweeps, hits, strict=True):
            st.generated += 1
            if hit:
                st.swept_rejected += 1
            else:
                push(WalkNode(t, W, se2_xyyaw(W @ sw[2]), t0 + sw[3], parent))

    near_start = region.distance_to(start_xyyaw[0], start_xyyaw[1]) <= near_m
    first = [s for s in starts if near_start or s not in near_only]
    if first:
        place(first, [W0] * len(first), 0.0, None)
    while heap and st.expansions < max_expansions:
        if deadline is not None and deadline():
            return
        _, _, node = heapq.heappop(heap)
        x, y, yaw = node.end_in_world
        key = (graph.segments[node.segment].phase, round(x / _CELL_M), round(y / _CELL_M), round(yaw / _CELL_RAD))
        if key in closed:
            continue
        closed.add(key)
        st.expansions += 1
        if region.contains(x, y, yaw):
            st.candidates += 1
            yield node
        near = not near_only or region.distance_to(x, y) <= near_m
        children = [t for t in successors.get(node.segment, []) if near or t not in near_only]
        if children:
            place(children, [node.frame_to_world @ transforms[(node.segment, t)] for t in children], node.time_s, node)


def walk_root_path(node: WalkNode, paths: list[SegmentPath]) -> np.ndarray:
    """(n, 4) rows of (t_s, x_m, y_m, yaw_rad) along the chain of segments ending at ``node`` (world).

    A transition's alignment matches the two clips' poses over a window, not their roots exactly: the next
    segment's first root lies up to a few centimetres off the previous one's last (on the shipped graph mostly
    behind it, which laid a step on the spot or behind the other foot). As Kovar blends the motions at a
    transition, the offset is faded out over the next segment's first TRANSITION_BLEND_FRAMES frames (fewer in a
    shorter segment), so the root path is continuous and every segment still ends where the search placed it.
    """
    rows = []
    t0 = 0.0
    prev_end: tuple[np.ndarray, float] | None = None
    for k, n in enumerate(node.chain()):
        p = paths[n.segment]
        W = n.frame_to_world
        xy = (W[:2, :2] @ p.root_xy_m.T).T + W[:2, 2]
        yaw = p.yaw_rad + math.atan2(W[1, 0], W[0, 0])
        if prev_end is not None and len(yaw) > 1:
            m = min(TRANSITION_BLEND_FRAMES, len(yaw) - 1)
            u = np.clip(np.arange(len(yaw)) / m, 0.0, 1.0)
            fade = 1.0 - u * u * (3.0 - 2.0 * u)  # 1 at the first frame, 0 from frame m on
            xy = xy + fade[:, None] * (prev_end[0] - xy[0])
            yaw = yaw + fade * ((prev_end[1] - float(yaw[0]) + math.pi) % (2 * math.pi) - math.pi)
        t = t0 + np.arange(len(yaw)) * p.frame_time_s
        first = 0 if k == 0 else 1  # a segment's first frame continues the previous one's last
        rows.append(np.column_stack([t, xy, yaw])[first:])
        t0 = float(t[-1])
        prev_end = (xy[-1].copy(), float(yaw[-1]))
    out = np.concatenate(rows)
    out[:, 3] = np.unwrap(out[:, 3])
    return out
