"""Motion graphs of walking clips (paper Section III; Kovar, Gleicher and Pighin 2002).

Input: per clip the positions (frames, joints, 3; z up, metres or any unit) of the
skeleton's joints. Each frame takes the foot-crossing test — is the right ankle in front
of or behind the plane through the left hip, the right hip and the left ankle? — and
the frames where it flips are the candidate transitions. Every clip is cut there into
segments, and transitions are tested only between segment ends and segment starts,
with Kovar's windowed point-cloud distance after the closed-form 2D rigid alignment
(rotation about the vertical and a translation on the floor). Candidate pairs are found
with a k-d tree on heading-normalised window descriptors, so only near pairs get the
exact distance (vectorised, in blocks); the graph keeps its largest strongly connected
component.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import PlannerError

__all__ = ["WalkClip", "Segment", "Transition", "MotionGraph", "foot_crossing", "segment_clip", "kovar_distance",
           "build_motion_graph", "naive_transition_count"]

DEFAULT_WINDOW = 5  # frames on each side of a transition
MIN_SEGMENT_FRAMES = 4
DEFAULT_NEIGHBOURS = 32  # candidate starts examined per segment end (Kovar keeps only the best matches too)
_SEARCH_DIMS = 10  # the descriptors are projected on their first principal axes for the k-d tree
_BLOCK = 4096  # candidate pairs aligned per vectorised batch
# approximate neighbours (within 1 + eps of the true k-th distance) for the candidates: they are aligned exactly and
# tested against the threshold afterwards, so this only changes which near pairs are examined
_KD_EPS = 0.5
_PCA_SAMPLE = 4096


@dataclass(frozen=True)
class WalkClip:
    """Joint positions of a clip and where the joints of the crossing test are."""

    name: str
    positions: np.ndarray  # (frames, joints, 3), z up
    left_hip: int
    right_hip: int
    left_ankle: int
    right_ankle: int
    root: int = 0
    cloud_joints: tuple[int, ...] = ()  # joints of the point clouds (all when empty)
    frame_time_s: float = 1.0 / 30.0


@dataclass(frozen=True)
class Segment:
    clip: int
    start: int  # first frame
    end: int  # last frame (inclusive)
    phase: int  # the crossing test's sign inside the segment


@dataclass(frozen=True)
class Transition:
    source: int  # segment whose end leads...
    target: int  # ...into this segment's start
    distance: float
    rotation_rad: float  # alignment of the target clip onto the source (about z)
    translation: tuple[float, float]


@dataclass
class MotionGraph:
    """Segments and transitions (as arrays: a 2,245-clip graph has hundreds of thousands of them)."""

    clips: list[WalkClip]
    segments: list[Segment]
    source: np.ndarray  # (n_transitions,) segment whose end leads...
    target: np.ndarray  # ...into this segment's start
    distance: np.ndarray
    rotation_rad: np.ndarray  # alignment of the target clip onto the source (about z)
    translation: np.ndarray  # (n_transitions, 2)
    kept: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # segments in the largest SCC

    @property
    def transitions(self) -> list[Transition]:
        return self._as_objects(np.ones(len(self.source), dtype=bool))

    def _as_objects(self, mask: np.ndarray) -> list[Transition]:
        return [Transition(int(a), int(b), float(d), float(r), (float(t[0]), float(t[1])))
                for a, b, d, r, t in zip(self.source[mask], self.target[mask], self.distance[mask],
                                         self.rotation_rad[mask], self.translation[mask], strict=True)]

    def _in_kept(self) -> np.ndarray:
        keep = np.zeros(len(self.segments), dtype=bool)
        keep[self.kept] = True
        return keep[self.source] & keep[self.target]

    @property
    def n_nodes(self) -> int:
        return int(self.kept.size)

    @property
    def n_edges(self) -> int:
        return int(self._in_kept().sum())

    def kept_transitions(self) -> list[Transition]:
        return self._as_objects(self._in_kept())

    def successors(self, segment: int) -> list[Transition]:
        return self._as_objects(self._in_kept() & (self.source == segment))


def foot_crossing(clip: WalkClip) -> np.ndarray:
    """+1 / -1 per frame: the right ankle's side of the plane (left hip, right hip, left ankle)."""
    P = clip.positions
    lh, rh, la, ra = P[:, clip.left_hip], P[:, clip.right_hip], P[:, clip.left_ankle], P[:, clip.right_ankle]
    normal = np.cross(rh - lh, la - lh)
    side = np.einsum("ij,ij->i", ra - lh, normal)
    return np.where(side >= 0, 1, -1)


def segment_clip(clip: WalkClip, clip_index: int = 0) -> list[Segment]:
    """Segments between the frames where the foot-crossing test flips."""
    s = foot_crossing(clip)
    flips = np.nonzero(s[1:] != s[:-1])[0] + 1
    bounds = [0, *flips.tolist(), len(s) - 1]
    out = []
    for a, b in itertools.pairwise(bounds):
        if b - a + 1 >= MIN_SEGMENT_FRAMES:
            out.append(Segment(clip_index, a, b, int(s[a])))
    return out


def _window(clip: WalkClip, frame: int, before: bool, k: int) -> np.ndarray:
    n = clip.positions.shape[0]
    idx = np.clip(np.arange(frame - k + 1, frame + 1) if before else np.arange(frame, frame + k), 0, n - 1)
    P = clip.positions[idx]
    if clip.cloud_joints:
        P = P[:, list(clip.cloud_joints)]
    return P.reshape(-1, 3)


def _align_batch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_align_2d` for stacks of clouds (M, N, 3): theta, x0, y0 and the mean squared distance."""
    n = A.shape[1]
    xa, ya, xb, yb = A[..., 0], A[..., 1], B[..., 0], B[..., 1]
    mxa, mya, mxb, myb = xa.mean(1), ya.mean(1), xb.mean(1), yb.mean(1)
    num = (xa * yb - xb * ya).sum(1) - n * (mxa * myb - mxb * mya)
    den = (xa * xb + ya * yb).sum(1) - n * (mxa * mxb + mya * myb)
    theta = -np.arctan2(num, den)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    x0 = mxa - (c[:, 0] * mxb - s[:, 0] * myb)
    y0 = mya - (s[:, 0] * mxb + c[:, 0] * myb)
    bx = c * xb - s * yb + x0[:, None]
    by = s * xb + c * yb + y0[:, None]
    d = ((xa - bx) ** 2 + (ya - by) ** 2 + (A[..., 2] - B[..., 2]) ** 2).mean(1)
    return theta, x0, y0, d


def _align_2d(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, float]:
    """Kovar's closed form: rotation theta about z and translation (x0, y0) taking b onto a (equal weights),
    and the remaining squared distance."""
    n = a.shape[0]
    xa, ya, xb, yb = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    mxa, mya, mxb, myb = xa.mean(), ya.mean(), xb.mean(), yb.mean()
    num = np.sum(xa * yb - xb * ya) - n * (mxa * myb - mxb * mya)
    den = np.sum(xa * xb + ya * yb) - n * (mxa * mxb + mya * myb)
    theta = -np.arctan2(num, den)
    c, s = np.cos(theta), np.sin(theta)
    x0 = mxa - (c * mxb - s * myb)
    y0 = mya - (s * mxb + c * myb)
    bx = c * xb - s * yb + x0
    by = s * xb + c * yb + y0
    d = float(np.sum((xa - bx) ** 2 + (ya - by) ** 2 + (a[:, 2] - b[:, 2]) ** 2))
    return float(theta), float(x0), float(y0), d


def kovar_distance(a: np.ndarray, b: np.ndarray) -> tuple[float, float, tuple[float, float]]:
    """Windowed point-cloud distance of two (N, 3) clouds after the best 2D rigid alignment (mean squared)."""
    theta, x0, y0, d = _align_2d(a, b)
    return d / a.shape[0], theta, (x0, y0)


def _heading(clip: WalkClip, frame: int) -> np.ndarray:
    P = clip.positions[frame]
    left = P[clip.left_hip] - P[clip.right_hip]
    return np.array([left[1], -left[0]])  # forward = left x up


def build_motion_graph(clips: Sequence[WalkClip], threshold: float, window: int = DEFAULT_WINDOW,
                       neighbours: int = DEFAULT_NEIGHBOURS,
                       progress: Callable[[int, int], None] | None = None) -> MotionGraph:
    """Segments, transitions under ``threshold`` (mean squared distance per point), the largest SCC.

    For every segment end, the ``neighbours`` segment starts nearest in a heading-normalised
    descriptor space are aligned exactly (vectorised); those under the threshold become transitions.
    The work grows linearly with the number of clips.
    """
    rates = {round(1.0 / c.frame_time_s, 1) for c in clips}
    if len(rates) > 1:  # windows and transitions count frames: one rate for all, or a transition means two speeds
        raise PlannerError("the walking clips have different frame rates (" + ", ".join(
            f"{c.name} {1.0 / c.frame_time_s:.0f} fps" for c in clips) + "): resample them to one rate first")
    segments: list[Segment] = []
    for ci, clip in enumerate(clips):
        segments += segment_clip(clip, ci)
    n = len(segments)
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    if n == 0:
        return MotionGraph(list(clips), [], empty_i, empty_i, empty_f, empty_f, np.zeros((0, 2)), empty_i)
    ends, starts, d_end, d_start = _windows_and_descriptors(clips, segments, window)
    phase = np.array([s.phase for s in segments])
    clip_of = np.array([s.clip for s in segments])
    start_of = np.array([s.start for s in segments])
    end_of = np.array([s.end for s in segments])
    # a k-d tree works in few dimensions: search on the principal axes, then align exactly
    both = np.concatenate([d_end, d_start])
    mean = both.mean(axis=0)
    sample = both[np.random.default_rng(0).permutation(len(both))[:_PCA_SAMPLE]] if len(both) > _PCA_SAMPLE else both
    _, _, vt = np.linalg.svd(sample - mean, full_matrices=False)  # the axes from a sample of the descriptors
    axes = vt[: min(_SEARCH_DIMS, vt.shape[0])].T
    p_end, p_start = (d_end - mean) @ axes, (d_start - mean) @ axes
    candidates: list[tuple[np.ndarray, np.ndarray]] = []
    for ph in (1, -1):  # a transition joins an end to a start of the opposite crossing sign
        src = np.nonzero(phase == ph)[0]
        dst = np.nonzero(phase == -ph)[0]
        if src.size == 0 or dst.size == 0:
            continue
        # candidates both ways (the starts nearest each end, and the ends nearest each start): nearest-neighbour
        # queries one way only pile onto a few "hub" starts and leave most starts without an incoming transition
        k = max(min(neighbours // 2, dst.size), 1)
        _, nn = cKDTree(p_start[dst]).query(p_end[src], k=k, eps=_KD_EPS, workers=-1)
        k2 = max(min(neighbours // 2, src.size), 1)
        _, nn2 = cKDTree(p_end[src]).query(p_start[dst], k=k2, eps=_KD_EPS, workers=-1)
        code = np.unique(np.concatenate([np.repeat(src, k) * n + dst[np.asarray(nn).reshape(len(src), k).ravel()],
                                         src[np.asarray(nn2).reshape(len(dst), k2).ravel()] * n + np.repeat(dst, k2)]))
        pairs_i, pairs_j = code // n, code % n
        own = (clip_of[pairs_i] == clip_of[pairs_j]) & (start_of[pairs_j] == end_of[pairs_i] + 1)
        candidates.append((pairs_i[~own], pairs_j[~own]))
    pairs_i = np.concatenate([c[0] for c in candidates]) if candidates else np.zeros(0, dtype=np.int64)
    pairs_j = np.concatenate([c[1] for c in candidates]) if candidates else np.zeros(0, dtype=np.int64)
    found: list[tuple[np.ndarray, ...]] = []
    blocks = range(0, len(pairs_i), _BLOCK)
    for b, b0 in enumerate(blocks):
        bi, bj = pairs_i[b0:b0 + _BLOCK], pairs_j[b0:b0 + _BLOCK]
        theta, x0, y0, d = _align_batch(ends[bi], starts[bj])
        ok = d <= threshold
        found.append((bi[ok], bj[ok], d[ok], theta[ok], x0[ok], y0[ok]))
        if progress is not None:
            progress(b + 1, len(blocks))
    # consecutive segments of one clip are connected as recorded
    seq = np.nonzero(clip_of[:-1] == clip_of[1:])[0]
    zeros = np.zeros(len(seq))
    found.append((seq, seq + 1, zeros, zeros, zeros, zeros))
    src_all, dst_all, dist, rot, tx, ty = (np.concatenate(parts) for parts in zip(*found, strict=True))
    adj = coo_matrix((np.ones(len(src_all)), (src_all, dst_all)), shape=(n, n)).tocsr()
    _, labels = connected_components(adj, directed=True, connection="strong")
    biggest = np.bincount(labels).argmax()
    return MotionGraph(list(clips), segments, src_all.astype(np.int64), dst_all.astype(np.int64), dist, rot,
                       np.column_stack([tx, ty]), np.nonzero(labels == biggest)[0])


def _windows_and_descriptors(clips: Sequence[WalkClip], segments: list[Segment], k: int,
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The k-frame clouds before every segment end and after every start, and their heading-normalised
    descriptors (vectorised over all segments; clips are concatenated, frames clamped inside their clip)."""
    # each clip's own cloud joints: clips of different skeletons compare the same body points, each by its index
    joints = [list(c.cloud_joints) if c.cloud_joints else list(range(c.positions.shape[1])) for c in clips]
    if len({len(j) for j in joints}) > 1:
        sizes = ", ".join(f"{c.name} {len(j)}" for c, j in zip(clips, joints, strict=True))
        raise PlannerError(f"the walking clips' point clouds differ in size ({sizes}): give every clip the same body "
                           "points (cloud_joints)")
    lengths = np.array([c.positions.shape[0] for c in clips])
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    P = np.concatenate([c.positions[:, j] for c, j in zip(clips, joints, strict=True)])  # (all frames, J, 3)
    H = np.concatenate([c.positions[:, [c.left_hip, c.right_hip]] for c in clips])  # (all frames, 2, 3)
    clip_of = np.array([s.clip for s in segments])
    off, n_f = offsets[clip_of], lengths[clip_of]
    end_f = np.array([s.end for s in segments])
    start_f = np.array([s.start for s in segments])
    steps = np.arange(k)
    end_idx = off[:, None] + np.clip(end_f[:, None] - k + 1 + steps, 0, n_f[:, None] - 1)
    start_idx = off[:, None] + np.clip(start_f[:, None] + steps, 0, n_f[:, None] - 1)
    ends = P[end_idx].reshape(len(segments), -1, 3)
    starts = P[start_idx].reshape(len(segments), -1, 3)

    def descriptor(clouds: np.ndarray, frames: np.ndarray) -> np.ndarray:
        left = H[frames, 0] - H[frames, 1]
        heading = np.arctan2(-left[:, 0], left[:, 1])  # forward = left x up
        c = clouds.mean(axis=1)
        local = clouds - np.stack([c[:, 0], c[:, 1], np.zeros(len(c))], axis=1)[:, None]
        ch, sh = np.cos(-heading)[:, None], np.sin(-heading)[:, None]
        x = ch * local[..., 0] - sh * local[..., 1]
        y = sh * local[..., 0] + ch * local[..., 1]
        return np.stack([x, y, local[..., 2]], axis=2).reshape(len(clouds), -1)

    return ends, starts, descriptor(ends, off + end_f), descriptor(starts, off + start_f)


def naive_transition_count(clips: Sequence[WalkClip], threshold: float, window: int = DEFAULT_WINDOW) -> int:
    """The original motion-graph test: every pair of frames of every pair of clips (for comparison only)."""
    frames = [(ci, f) for ci, c in enumerate(clips) for f in range(window, c.positions.shape[0] - window)]
    clouds_end = [_window(clips[ci], f, True, window) for ci, f in frames]
    clouds_start = [_window(clips[ci], f, False, window) for ci, f in frames]
    count = 0
    for a in clouds_end:
        for b in clouds_start:
            if kovar_distance(a, b)[0] <= threshold:
                count += 1
    return count
