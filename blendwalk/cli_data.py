"""Commands for your own motion data: ``segment`` (a long recording cut into example clips)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .errors import UserError

__all__ = ["add_data_commands"]


def cmd_segment(args: argparse.Namespace) -> int:
    import planner
    from retarget import read_bvh

    from .databases import register_actions_in
    from .segment import CLIP_RATE_HZ, find_gestures, frame_step, write_gestures
    from .skeletons import skeleton_map_for

    if args.action not in planner.action_names() and args.out:
        register_actions_in(Path(args.out).parent)  # an action defined beside the clips it is cut for
    if args.action not in planner.action_names():
        raise UserError(f"unknown action {args.action!r}; choose one of {', '.join(planner.action_names())} (or "
                        f"define it in {Path(args.out) / 'action.toml'})")
    if not 0.05 <= args.prominence <= 2.0:
        raise UserError(f"--prominence: expected a share of the arm's length in 0.05..2, got {args.prominence}")
    clip = Path(args.clip)
    if not clip.is_file():
        raise UserError(f"{clip}: no such file")
    motion = read_bvh(clip)
    smap = skeleton_map_for(motion, Path(args.map) if args.map else None)
    gestures = find_gestures(motion, smap, args.arm, args.prominence)
    if not gestures:
        raise UserError(f"{clip}: no gesture of the {args.arm} arm found (none rose {args.prominence:g} of the arm's "
                        "length above its rest); try a lower --prominence or the other --arm")
    out = Path(args.out)
    rate = None if args.keep_rate else CLIP_RATE_HZ
    paths = write_gestures(motion, gestures, out, args.action, rate)
    fps = 1.0 / motion.frame_time_s
    step = frame_step(motion, rate)
    rows = [{"clip": p.name, "frames": (g.end_frame - g.start_frame) // step + 1, "seconds": round(
             (g.end_frame - g.start_frame) / fps, 2), "start_s": round(g.start_frame / fps, 2),
             "stroke_frame": int(round(g.stroke_in_clip / step)),
             "peak_share": round(g.peak_share, 2), "from_rest": g.from_rest, "to_rest": g.to_rest}
            for p, g in zip(paths, gestures, strict=True)]
    if args.json:
        print(json.dumps({"source": str(clip), "action": args.action, "arm": args.arm, "out": str(out),
                          "clips": rows}, indent=2))
        return 0
    print(f"{clip.name}: {len(gestures)} {args.action} gestures of the {args.arm} arm in {motion.n_frames} frames "
          f"({motion.n_frames / fps:.1f} s), written to {out} at {fps / step:.0f} frames a second with index.csv (stroke "
          "frames; correct them there)")
    print(f"  {'clip':<14}{'from s':>8}{'length s':>10}{'stroke':>8}{'reach':>7}  rest")
    for r in rows:
        rest = ("from and to rest" if r["from_rest"] and r["to_rest"] else "from rest" if r["from_rest"]
                else "to rest" if r["to_rest"] else "between gestures")
        print(f"  {r['clip']:<14}{r['start_s']:>8.2f}{r['seconds']:>10.2f}{r['stroke_frame']:>8d}"
              f"{r['peak_share']:>7.2f}  {rest}")
    print(f"next: blendwalk database {args.action} --clips {out.parent} --arm {args.arm} --png db.png; blendwalk plan "
          f"SCENE --clips {out.parent}")
    return 0


def add_data_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "segment", help="cut a long recording into example clips, one per gesture, with their stroke frames",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Follow the acting hand in the body's frame; a gesture is a rise of its distance from rest "
                    "(rest -> stroke -> rest, or between two strokes when the hand does not rest in between). Each "
                    "gesture becomes OUT/ACTION_NN.bvh, and OUT/index.csv holds its stroke frame (the farthest "
                    "point), which the database reads; correct it there if you disagree. Put OUT under a folder "
                    "named after the action (DIR/point/) and pass DIR as --clips to database and plan.",
        epilog="examples:\n  blendwalk segment ../shared/mocap/cmu_amc2bvh/14_24.bvh --action point --arm right "
               "--out mine/point\n  blendwalk database point --clips mine --png point.png\n"
               "  blendwalk plan point_over --clips mine")
    p.add_argument("clip", help="a BVH recording")
    p.add_argument("--action", required=True, help="the action the gestures are examples of (point, reach, press, "
                                                   "pour)")
    p.add_argument("--arm", default="right", help="the acting arm, as the skeleton map names it (default right)")
    p.add_argument("--out", required=True, help="folder to write the clips and index.csv into")
    p.add_argument("--map", help="skeleton map TOML naming the clip's joints (default configs/retarget/cmu.toml)")
    p.add_argument("--prominence", type=float, default=0.35,
                   help="how far (a share of the arm's length) a stroke must rise above the hand's lows around it "
                        "to count as a gesture (default 0.35)")
    p.add_argument("--keep-rate", action="store_true",
                   help="write the clips at the recording's frame rate (default: at most 30 frames a second, every "
                        "n-th frame, the shipped examples' rate; a 120 fps clip retargets 4 times faster)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.set_defaults(func=cmd_segment)
