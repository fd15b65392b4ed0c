"""Benchmark: building the locomotion graph from many walking clips.

    python bench/motion_graph.py --clips N --json PATH [--seed S]

Clips: the walking generator with random variations (speed, turn radius, duration,
start/stop profile), N of them (the paper: 2,245); the graph is built for a few counts
up to N to show how the time grows, and for the real CMU walks in ../shared/mocap. The
baseline, in the same process: the naive motion-graph test of every pair of frames, on
a small set of clips, against the segment-boundary method on the same set.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from blendwalk.databases import DEFAULT_SKELETON_MAP  # noqa: E402
from blendwalk.locomotion import DEFAULT_THRESHOLD, walk_clip  # noqa: E402
from blendwalk.progress import progress_bar  # noqa: E402
from blendwalk.walking import WalkSpec, generate_walk  # noqa: E402
from planner.locomotion.motion_graph import build_motion_graph, naive_transition_count  # noqa: E402

# recorded walks, resampled to 30 Hz like the generated ones, vary more: the README's advice for them
RECORDED_WALK_THRESHOLD = 0.03
from retarget import load_skeleton_map, read_bvh  # noqa: E402

NAIVE_CLIPS = 4


def random_specs(n: int, rng: np.random.Generator) -> list[WalkSpec]:
    out = []
    for i in range(n):
        v = float(rng.uniform(0.7, 1.5))
        r = 0.0 if rng.random() < 0.3 else float(rng.choice([-1, 1]) * rng.uniform(0.8, 6.0))
        profile = str(rng.choice(["steady", "steady", "start", "stop"]))
        out.append(WalkSpec(f"walk_{i:04d}", v, r, float(rng.uniform(2.0, 3.5)), profile, 0.45 * v + 0.2))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", type=int, default=2245)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    t0 = time.perf_counter()
    specs = random_specs(args.clips, rng)
    gen_bar = progress_bar("generating clips", args.quiet)
    clips = []
    for k, spec in enumerate(specs):
        clips.append(walk_clip(generate_walk(spec)[0], smap, spec.name))
        gen_bar(k + 1, len(specs))
    gen_s = time.perf_counter() - t0
    counts = sorted({c for c in (max(1, args.clips // 8), args.clips // 4, args.clips // 2, args.clips) if c > 0})
    rows = []
    print(f"{'clips':>7}{'build_s':>10}{'segments':>10}{'nodes':>8}{'edges':>9}")
    for n in counts:
        t = time.perf_counter()
        g = build_motion_graph(clips[:n], DEFAULT_THRESHOLD, progress=progress_bar(f"graph of {n} clips", args.quiet))
        build_s = time.perf_counter() - t
        rows.append({"clips": n, "build_s": build_s, "segments": len(g.segments), "nodes": g.n_nodes,
                     "edges": g.n_edges})
        print(f"{n:>7}{build_s:>10.3f}{len(g.segments):>10}{g.n_nodes:>8}{g.n_edges:>9}")
    real_paths = sorted((ROOT.parent / "shared" / "mocap" / "cmu_amc2bvh").glob("16_*.bvh"))
    real = None
    if real_paths:
        real_clips = [walk_clip(read_bvh(p), smap, p.stem) for p in real_paths]
        t = time.perf_counter()
        g = build_motion_graph(real_clips, RECORDED_WALK_THRESHOLD)
        real = {"clips": len(real_clips), "build_s": time.perf_counter() - t, "segments": len(g.segments),
                "nodes": g.n_nodes, "edges": g.n_edges}
        print(f"real CMU walks: {real}")
    small = clips[:NAIVE_CLIPS]
    t = time.perf_counter()
    naive = naive_transition_count(small, DEFAULT_THRESHOLD)
    naive_s = time.perf_counter() - t
    t = time.perf_counter()
    build_motion_graph(small, DEFAULT_THRESHOLD)
    fast_s = time.perf_counter() - t
    out = {"clips": args.clips, "build_s": rows[-1]["build_s"], "nodes": rows[-1]["nodes"], "edges": rows[-1]["edges"],
           "by_count": rows, "real": real, "generation_s": gen_s, "threshold": DEFAULT_THRESHOLD, "seed": args.seed,
           "naive": {"clips": NAIVE_CLIPS, "all_frame_pairs_s": naive_s, "transitions_found": naive,
                     "segment_method_s": fast_s, "speedup": naive_s / max(fast_s, 1e-9)}}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"naive all-frame-pairs on {NAIVE_CLIPS} clips: {naive_s:.2f} s; segment boundaries: {fast_s:.4f} s "
          f"({out['naive']['speedup']:.0f}x); clip generation took {gen_s:.1f} s (not in build_s)")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
