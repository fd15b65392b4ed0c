"""The locomotion graph: foot-crossing segmentation, Kovar transitions, the largest strongly connected component."""

from __future__ import annotations

import itertools

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from blendwalk.databases import DEFAULT_SKELETON_MAP
from blendwalk.locomotion import load_walk_clips, walk_clip, walking_graph
from blendwalk.walking import generate_walk, walking_specs
from planner.locomotion.motion_graph import kovar_distance, segment_clip
from retarget import load_skeleton_map, read_bvh
from tests.test_action_db import _shared_clips


def test_segmentation_finds_the_steps_of_a_generated_walk() -> None:
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    for spec in walking_specs()[:4]:
        motion, steps = generate_walk(spec)
        clip = walk_clip(motion, smap, spec.name)
        segments = segment_clip(clip)
        n_steps = len(steps) - 2
        # one crossing per step (mid-swing), so segments = crossings + 1 (short end pieces aside)
        assert abs(len(segments) - n_steps) <= 2, (spec.name, len(segments), n_steps)
        phases = [s.phase for s in segments]
        assert all(a != b for a, b in itertools.pairwise(phases))  # the sign flips each time


def test_kovar_alignment_recovers_a_rigid_motion() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(40, 3))
    theta, t = 0.7, np.array([0.3, -1.2])
    c, s = np.cos(theta), np.sin(theta)
    b = a.copy()
    b[:, 0], b[:, 1] = c * a[:, 0] - s * a[:, 1] + t[0], s * a[:, 0] + c * a[:, 1] + t[1]
    d, rot, tr = kovar_distance(a, b)
    assert d < 1e-20
    # applying the returned alignment to b gives a
    cr, sr = np.cos(rot), np.sin(rot)
    np.testing.assert_allclose(cr * b[:, 0] - sr * b[:, 1] + tr[0], a[:, 0], atol=1e-9)


def _strongly_connected(graph) -> bool:  # type: ignore[no-untyped-def]
    keep = {int(k) for k in graph.kept}
    index = {k: i for i, k in enumerate(sorted(keep))}
    edges = [(index[t.source], index[t.target]) for t in graph.transitions if t.source in keep and t.target in keep]
    rows, cols = zip(*edges, strict=True)
    adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(keep), len(keep)))
    n, _ = connected_components(adj, directed=True, connection="strong")
    return n == 1


RECORDED_WALK_THRESHOLD = 0.03  # as the README advises for recorded walks


def test_graph_of_generated_and_real_walks_is_strongly_connected() -> None:
    generated = walking_graph(load_walk_clips())
    assert generated.n_nodes >= 0.5 * len(generated.segments) and _strongly_connected(generated)
    smap = load_skeleton_map(DEFAULT_SKELETON_MAP)
    # the 120 fps recordings are resampled to the generated clips' 30 Hz, so the windows span the same time (at
    # 120 fps they spanned a quarter of it, which passed at the generated set's threshold); recorded walks vary more
    real = walking_graph([walk_clip(read_bvh(p), smap) for p in _shared_clips() if p.name.startswith("16_")],
                         RECORDED_WALK_THRESHOLD)
    assert real.n_nodes >= 0.5 * len(real.segments) and _strongly_connected(real)
    # every transition joins an end to a start with the opposite crossing sign
    for t in real.transitions:
        assert real.segments[t.source].phase != real.segments[t.target].phase
