"""``blendwalk segment``: cut a long recording into example clips, one per gesture, with their stroke frames.

The acting hand is followed in the body's frame (from its shoulder, the body turned with the hips, so that walking
or turning is not a gesture). Its rest is where it hangs: the median of the lowest fifth of the recording. Its
excursion is the distance from rest over the arm's length, smoothed over ``SMOOTH_S``. A gesture is a peak of the
excursion that rises at least ``prominence`` above the valleys around it (scipy's ``find_peaks``) and at least
``MIN_PEAK_SHARE`` from rest, at least ``MIN_GAP_S`` from the next; it runs from the lowest point before it to the
lowest point after it (or from and to rest at the recording's ends), and its stroke is the peak. Each gesture is
written as a BVH clip (at 30 frames a second at most, every n-th frame of the recording) and a line of
``index.csv`` (its stroke frame in the clip, which the database reads and a person can correct; then where it was
in the recording).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget import BvhMotion, SkeletonMap, write_bvh
from retarget.human_to_robot import body_frames, fit_skeleton, to_z_up

from .errors import UserError

__all__ = ["DEFAULT_PROMINENCE", "Gesture", "find_gestures", "write_gestures", "INDEX_HEADER", "CLIP_RATE_HZ", "frame_step"]

SMOOTH_S = 0.2
MIN_GAP_S = 0.8  # two strokes closer than this are one gesture
MIN_PEAK_SHARE = 0.35  # of the arm's length from rest
DEFAULT_PROMINENCE = 0.35  # of the arm's length above the valleys on either side
REST_SHARE = 0.2  # within this share of the arm's length, the hand is at rest
MIN_DURATION_S = 0.6
REST_PERCENTILE = 20.0
CLIP_RATE_HZ = 30.0  # the shipped examples' rate: enough for a gesture, and a quarter of the IK of 120 fps
INDEX_HEADER = "# example, stroke_frame, source, start_frame, end_frame, peak_share, from_rest, to_rest"


@dataclass(frozen=True)
class Gesture:
    """One gesture of a recording: its frames in the recording, its stroke (the peak), how far it went."""

    start_frame: int
    stroke_frame: int
    end_frame: int
    peak_share: float  # the hand's distance from rest at the stroke, over the arm's length
    from_rest: bool  # it starts with the hand at rest (else where the previous gesture left it)
    to_rest: bool

    @property
    def stroke_in_clip(self) -> int:
        return self.stroke_frame - self.start_frame


def _excursion(motion: BvhMotion, smap: SkeletonMap, arm: str) -> np.ndarray:
    """The hand's distance from its rest, over the arm's length, per frame."""
    if arm not in smap.arms:
        raise UserError(f"the skeleton map {smap.name!r} has no arm {arm!r}; it maps: {', '.join(smap.arms)}")
    fit = fit_skeleton(motion, smap)
    s = fit.smap
    raw = motion.positions()
    P = to_z_up(raw, s.up_axis)
    R = body_frames(motion, s, raw)
    shoulder, elbow, wrist = (motion.joint_index(n) for n in s.arms[arm])
    hand = np.einsum("fji,fj->fi", R, P[:, wrist] - P[:, shoulder])
    arm_len = float(np.median(np.linalg.norm(P[:, elbow] - P[:, shoulder], axis=1)
                              + np.linalg.norm(P[:, wrist] - P[:, elbow], axis=1)))
    if arm_len <= 0:
        raise UserError(f"{motion.source}: the {arm} arm has no length")
    low = hand[:, 2] <= np.percentile(hand[:, 2], REST_PERCENTILE)
    rest = np.median(hand[low], axis=0)
    return np.asarray(np.linalg.norm(hand - rest, axis=1) / arm_len)


def find_gestures(motion: BvhMotion, smap: SkeletonMap, arm: str,
                  prominence: float = DEFAULT_PROMINENCE) -> list[Gesture]:
    """The gestures of ``arm`` in ``motion`` (see the module's text)."""
    from scipy.ndimage import uniform_filter1d
    from scipy.signal import find_peaks

    fps = 1.0 / motion.frame_time_s
    d = uniform_filter1d(_excursion(motion, smap, arm), max(1, int(round(SMOOTH_S * fps))))
    peaks, _ = find_peaks(d, prominence=prominence, height=MIN_PEAK_SHARE,
                          distance=max(1, int(round(MIN_GAP_S * fps))))
    out: list[Gesture] = []
    for k, p in enumerate(peaks):
        if k == 0:
            rest = np.nonzero(d[:p] <= REST_SHARE)[0]
            start = int(rest[-1]) if len(rest) else int(np.argmin(d[:p + 1]))
        else:
            start = int(peaks[k - 1] + np.argmin(d[peaks[k - 1]:p + 1]))
        if k == len(peaks) - 1:
            rest = np.nonzero(d[p:] <= REST_SHARE)[0]
            end = int(p + rest[0]) if len(rest) else int(p + np.argmin(d[p:]))
        else:
            end = int(p + np.argmin(d[p:peaks[k + 1] + 1]))
        if (end - start) * motion.frame_time_s < MIN_DURATION_S or not start < p < end:
            continue
        out.append(Gesture(start, int(p), end, float(d[p]), bool(d[start] <= REST_SHARE), bool(d[end] <= REST_SHARE)))
    return out


def cut(motion: BvhMotion, start: int, end: int, step: int = 1) -> BvhMotion:
    """Frames ``start``..``end`` (inclusive) of ``motion``, every ``step``-th."""
    return BvhMotion(motion.joints, motion.frame_time_s * step, motion.values[start:end + 1:step].copy(),
                     motion.source)


def frame_step(motion: BvhMotion, rate_hz: float | None) -> int:
    """Every how many frames to keep for at most ``rate_hz`` (None: all): 4 for a 120 fps recording at 30 Hz."""
    if rate_hz is None or motion.frame_time_s * rate_hz >= 1.0:
        return 1
    return max(1, int(round(1.0 / (motion.frame_time_s * rate_hz))))


def write_gestures(motion: BvhMotion, gestures: list[Gesture], out_dir: Path, action: str,
                   rate_hz: float | None = CLIP_RATE_HZ) -> list[Path]:
    """One BVH clip per gesture (``ACTION_NN.bvh``, at most ``rate_hz`` frames a second: a whole share of the
    recording's) and their ``index.csv`` in ``out_dir``; the index's frames are the clip's."""
    out_dir.mkdir(parents=True, exist_ok=True)
    source = motion.source.name if motion.source is not None else "recording"
    step = frame_step(motion, rate_hz)
    paths, lines = [], [INDEX_HEADER]
    for k, g in enumerate(gestures):
        name = f"{action}_{k:02d}"
        paths.append(write_bvh(out_dir / f"{name}.bvh", cut(motion, g.start_frame, g.end_frame, step)))
        lines.append(f"{name}, {int(round(g.stroke_in_clip / step))}, {source}, {g.start_frame}, {g.end_frame}, "
                     f"{g.peak_share:.2f}, "
                     f"{'yes' if g.from_rest else 'no'}, {'yes' if g.to_rest else 'no'}")
    (out_dir / "index.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return paths
