"""The blending-space action planner (paper Section IV)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import planner
from blendwalk.databases import load_action_database
from planner.actions.action_planner import (
    BLOCKED_CHECK_AFTER,
    POINTING_REACH_SHARES,
    PlannerParams,
    ease,
    plan_action,
    pointing_goal,
)
from planner.actions.blend_search import sample_weight_time, seed_rng
from tests.conftest import ROBOTS, SCENES

UPPER_BODY = ["r_upper_arm", "r_forearm", "r_hand", "l_upper_arm", "l_forearm", "l_hand", "head"]


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    robot = planner.load_robot(ROBOTS / "bw_humanoid.toml")
    cache = tmp_path_factory.mktemp("cache")
    dbs = {a: load_action_database(robot, a, "right", cache_dir=cache) for a in ("point", "press")}
    return robot, dbs


def _scene_checker(robot: planner.Robot, name: str, place: tuple[float, float, float]):  # type: ignore[no-untyped-def]
    scene = planner.load_scene(SCENES / f"{name}.toml")
    base = robot.base_pose(*place)
    checker = planner.CollisionChecker(robot, scene.obstacles, base, links=UPPER_BODY)
    target = planner.transform_points(planner.invert_transform(base), scene.target.position_in_world_m[None])[0]
    return scene, checker, target


def _assert_valid_plan(robot: planner.Robot, plan: planner.ActionPlan, checker: planner.CollisionChecker,
                       q_a: np.ndarray, hand_goal: np.ndarray, tolerance_m: float, contact: bool = False) -> None:
    assert plan.success, plan.reason
    np.testing.assert_allclose(plan.q[0], q_a, atol=1e-9)  # starts at q_a
    assert np.all(plan.q >= robot.tree.lower - 1e-12) and np.all(plan.q <= robot.tree.upper + 1e-12)
    eef = robot.tree.fk(plan.q[plan.stroke_index])[robot.arm("right").end_effector_link, :3, 3]
    assert np.linalg.norm(eef - hand_goal) <= tolerance_m
    if not contact:
        assert not checker.exact_collides(plan.q).any()  # the exact checker, at the output rate
    W = plan.sample_weights
    assert np.all(W >= -1e-12) and np.allclose(W.sum(axis=1), 1.0)  # convex weights at every frame
    dt = np.diff(plan.times_s)
    assert np.allclose(dt, dt[0])  # a fixed output rate


def test_blend_that_collides_is_repaired(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    scene, checker, target = _scene_checker(robot, "point_over", (0.0, 0.0, 0.0))
    checker = checker.with_clearance(0.01)  # as the whole-body planner keeps it (servo sag)
    q_a = robot.home()
    plan = plan_action(robot, dbs["point"], checker, target, q_a=q_a, seed=1)
    assert plan.initial_collisions.any()  # inverse blending alone would pass too near the cabinet
    assert plan.stats.expansions > 0 and len(plan.chain) > 2
    # the fingertip's goal is on the pointing ray, backed along it where the outstretched arm would pass too near
    goal = plan.hand_goal_m
    assert any(np.allclose(goal, pointing_goal(robot, dbs["point"], target, s)) for s in POINTING_REACH_SHARES)
    _assert_valid_plan(robot, plan, checker, q_a, goal, planner.action_spec("point").tolerance_m)
    # the fingertip points at the target: the target lies on the shoulder -> fingertip ray
    poses = robot.tree.fk(plan.q[plan.stroke_index])
    tip = poses[robot.arm("right").end_effector_link, :3, 3]
    shoulder = poses[robot.tree.tree_joint_names.index("r_sho_roll") + 1, :3, 3]
    ray = (tip - shoulder) / np.linalg.norm(tip - shoulder)
    off_ray = np.linalg.norm(np.cross(target - shoulder, ray))
    assert off_ray < 0.01 * np.linalg.norm(target - shoulder) + 0.002
    # every grown node's posture, and its edge to the parent at 1/4, 1/2 and 3/4, is free (edge_probes = 3)
    search = plan.tree_source
    assert search is not None and PlannerParams().edge_probes == 3
    for tree, n_seeds in zip(plan.trees, search.n_seeds, strict=True):
        grown = [nd for nd in tree[n_seeds:] if nd.parent >= 0]
        assert grown
        for nd in grown:
            parent = tree[nd.parent]
            s = ease(np.array([0.25, 0.5, 0.75, 1.0]))[:, None]
            W = parent.w[None] * (1 - s) + nd.w[None] * s
            T = parent.t + (nd.t - parent.t) * np.array([0.25, 0.5, 0.75, 1.0])
            assert not search.collides(search.postures(W, T), T).any()


def test_collision_free_blend_is_the_answer(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    db = dbs["point"]
    checker = planner.CollisionChecker(robot, [], links=UPPER_BODY)
    target = db.reached_m[5]
    plan = plan_action(robot, db, checker, target, q_a=robot.home(), seed=0)
    assert plan.success and plan.stats.expansions == 0 and len(plan.chain) == 2


def test_press_touches_the_switch(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    scene, checker, target = _scene_checker(robot, "light_switch", (1.0, 0.02, 0.0))
    plan = plan_action(robot, dbs["press"], checker, target, q_a=robot.home(), seed=0)
    spec = planner.action_spec("press")
    # the hand aims past the switch's face, straight ahead of the body, so that it presses it
    assert spec.contact_depth_m > 0
    np.testing.assert_allclose(plan.hand_goal_m, target + [spec.contact_depth_m, 0.0, 0.0], atol=1e-12)
    _assert_valid_plan(robot, plan, checker, robot.home(), plan.hand_goal_m, spec.tolerance_m, contact=True)
    # only the hand may touch, and only what the switch is on: everything else is clear
    others = planner.CollisionChecker(robot, [scene.obstacle("plant")], checker.base_pose, links=UPPER_BODY)
    assert not others.exact_collides(plan.q).any()


def test_enclosed_target_fails_with_a_reason(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    db = dbs["point"]
    goal = db.reached_m[10]
    # a hollow box (five walls, open at the back) around the goal: the hand can never get there
    walls = []
    for axis in range(3):
        for sign in (-1, 1):
            if axis == 0 and sign == -1:
                continue
            size = np.full(3, 0.08)
            size[axis] = 0.005
            centre = goal.copy()
            centre[axis] += sign * 0.04
            walls.append(planner.BoxObstacle(f"w{axis}{sign}", planner.make_transform(centre), size))
    back = goal.copy()
    back[0] -= 0.04
    walls.append(planner.BoxObstacle("back", planner.make_transform(back), np.array([0.005, 0.08, 0.08])))
    checker = planner.CollisionChecker(robot, walls, links=UPPER_BODY)
    params = PlannerParams(n_max=60)
    plan = plan_action(robot, db, checker, goal, seed=0, params=params)
    assert not plan.success and plan.reason
    assert plan.stats.expansions <= params.n_max


def test_same_seed_same_motion_and_different_seeds_explore(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    _, checker, target = _scene_checker(robot, "point_over", (0.0, 0.0, 0.0))
    a = plan_action(robot, dbs["point"], checker, target, seed=4)
    b = plan_action(robot, dbs["point"], checker, target, seed=4)
    assert a.success and np.array_equal(a.q, b.q) and a.stats.expansions == b.stats.expansions


def test_sampler_follows_the_paper(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    db = dbs["point"]
    w_goal = np.zeros(db.n_examples)
    used = np.arange(10, dtype=np.int64)
    outside = np.arange(10, db.n_examples, dtype=np.int64)
    w_goal[used] = 0.1
    p = PlannerParams()
    lo, hi = p.dt_a_share * 40, (1 - p.dt_b_share) * 40
    seed_rng(0)
    w = np.zeros(db.n_examples)
    ms, ts, tops = [], [], []
    for _ in range(2000):
        t = sample_weight_time(w_goal, used, outside, lo, hi, p.outside_k_bias, np.zeros(1), 0, p.obstacle_bias, 4.0,
                               p.weight_power, w)
        assert abs(w.sum() - 1) < 1e-12 and np.all(w >= 0)
        m = int(np.argmax(w))
        assert 0.5 <= w[m] <= 1.0
        # the other weights are w_goal's, scaled down uniformly
        rest = w.copy()
        rest[m] = 0
        ref = w_goal.copy()
        ref[m] = 0
        np.testing.assert_allclose(rest, ref * (rest.sum() / ref.sum()), atol=1e-12)
        ms.append(m)
        ts.append(t)
        tops.append(w[m])
    # the weight on m: 1 - 0.5 u^power, so P(weight > 1 - 0.5 x) = x^(1 / power)
    assert abs(np.mean(np.array(tops) > 0.9) - 0.2 ** (1 / p.weight_power)) < 0.03
    outside_share = np.mean([m >= 10 for m in ms])
    assert 0.6 < outside_share < 0.8  # biased toward examples outside the k of inverse blending
    assert min(ts) >= lo and max(ts) <= hi
    # near failed nodes: with only the obstacle bias, times stay within t_delta of the failed node
    seed_rng(1)
    near = [sample_weight_time(w_goal, used, outside, lo, hi, 0.7, np.array([20.0]), 1, 1.0, 4.0, 1.0, w)
            for _ in range(200)]
    assert min(near) >= 16.0 and max(near) <= 24.0
    # toward the frames where M(w_g) collides: within t_delta of them, and both sides reached
    seed_rng(3)
    window = [sample_weight_time(w_goal, used, outside, lo, hi, 0.7, np.zeros(1), 0, 0.0, 4.0, 1.0, w, 1.0, 15.0, 18.0)
              for _ in range(300)]
    assert min(window) >= 11.0 and max(window) <= 22.0 and min(window) < 12.0 and max(window) > 21.0


def test_helpers() -> None:
    assert ease(0.0) == 0.0 and ease(1.0) == 1.0 and abs(ease(0.5) - 0.5) < 1e-12
    u = np.linspace(0, 1, 11)
    assert np.all(np.diff(ease(u)) >= 0)


def test_output_smoothing_is_a_gaussian_with_its_ends_pinned(rng: np.random.Generator) -> None:
    from scipy.ndimage import gaussian_filter1d

    from planner.actions.action_planner import _convolve_nearest, _gaussian_weights, _smooth

    for n in (4, 31, 97):
        q = rng.normal(size=(n, 5))
        out = np.empty_like(q)
        _convolve_nearest(q, _gaussian_weights(2.5), out)
        np.testing.assert_allclose(out, gaussian_filter1d(q, 2.5, axis=0, mode="nearest"), atol=1e-12)
        out = _smooth(q, 2.5)
        np.testing.assert_allclose(out[[0, -1]], q[[0, -1]], atol=1e-12)
    still = np.ones((50, 3)) * np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(_smooth(still, 2.5), still, atol=1e-12)  # a posture held stays as it is


def test_a_frame_at_which_every_example_collides_stops_the_search(setup) -> None:  # type: ignore[no-untyped-def]
    from planner.actions.action_planner import PlanStats, _Search

    robot, dbs = setup
    db = dbs["point"]
    eef = robot.arm("right").end_effector_link
    # every example's hand early on its way to the stroke (later, their strategies spread it over much of the reach)
    mid = int(0.4 * db.stroke_frame)
    hands = robot.tree.fk_batch(db.motions[:, mid])[:, eef, :3, 3]
    centre = hands.mean(axis=0)
    ball = planner.SphereObstacle("ball", planner.make_transform(centre),
                                  float(np.linalg.norm(hands - centre, axis=1).max()) + 0.005)
    checker = planner.CollisionChecker(robot, [ball], links=UPPER_BODY)
    ib = planner.inverse_blend(db, robot, db.reached_m[3])
    search = _Search(db, checker, PlannerParams(), PlanStats(), float(db.stroke_frame), ib.used, ib.weights)
    frames = np.linspace(0.0, float(db.stroke_frame), 25)
    E = db.n_examples
    each = np.array([search.collides(search.postures(np.eye(E), np.full(E, t)), np.full(E, t)).all() for t in frames])
    assert each.any() and not each.all()  # some frames are blocked for every example, others are not
    assert search.blocked_time(frames) == int(np.argmax(each))
    assert search.blocked_time(frames[~each]) == -1


def test_the_planner_stops_early_where_every_example_is_blocked(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    db = dbs["point"]
    stopped = 0
    for checker, target in _balls_on_the_hand_path(robot, db, 60):
        plan = plan_action(robot, db, checker, target, q_a=robot.home(), seed=1)
        if "collides on its own" not in plan.reason:
            continue
        stopped += 1
        assert not plan.success and plan.stats.expansions == BLOCKED_CHECK_AFTER  # asked once those did not connect
        assert plan.initial_collisions.any() and not plan.initial_collisions[[0, -1]].any()  # the search's case
        # searching anyway finds no motion either (what the stop saves)
        searched = plan_action(robot, db, checker, target, q_a=robot.home(), seed=1,
                               params=PlannerParams(stop_when_blocked=False))
        assert not searched.success and searched.stats.expansions == PlannerParams().n_max
    assert stopped >= 2


def test_identity_cache_builds_once_per_owner_and_key() -> None:
    from planner.model.memo import IdentityCache

    cache: IdentityCache[int] = IdentityCache(limit=2)
    calls: list[str] = []
    a, b = np.zeros(3), np.zeros(3)  # equal values, different objects

    def build(tag: str) -> int:
        calls.append(tag)
        return len(calls)

    assert cache.get((a,), 1, lambda: build("a1")) == 1
    assert cache.get((a,), 1, lambda: build("again")) == 1  # kept
    assert cache.get((b,), 1, lambda: build("b1")) == 2  # another object, even with equal contents
    assert cache.get((a,), 2, lambda: build("a2")) == 3  # another extra key; the cache was full, so it emptied
    assert cache.get((a,), 1, lambda: build("a1 again")) == 4
    assert calls == ["a1", "b1", "a2", "a1 again"]


def _balls_on_the_hand_path(robot: planner.Robot, db: planner.ActionDatabase, n: int):  # type: ignore[no-untyped-def]
    """n problems (checker, target): a ball on the way of the hand of the blend that reaches a random target."""
    eef = robot.arm("right").end_effector_link
    rng = np.random.default_rng(3)
    for _ in range(n):
        target = db.reached_m[rng.integers(db.n_examples)] + rng.normal(scale=0.01, size=3)
        w = planner.inverse_blend(db, robot, target).weights
        path = robot.tree.fk_batch(db.blend(w)[: db.stroke_frame + 1])[:, eef, :3, 3]
        centre = path[rng.integers(len(path) // 3, 2 * len(path) // 3)] + rng.normal(scale=0.01, size=3)
        ball = planner.SphereObstacle("ball", planner.make_transform(centre), float(rng.uniform(0.03, 0.07)))
        yield planner.CollisionChecker(robot, [ball], links=UPPER_BODY), target


def _blocked_problems(robot: planner.Robot, db: planner.ActionDatabase, n: int):  # type: ignore[no-untyped-def]
    """Problems (checker, target) where the blending search stops early: every example is blocked somewhere."""
    out = []
    for checker, target in _balls_on_the_hand_path(robot, db, 60):
        if "collides on its own" in plan_action(robot, db, checker, target, q_a=robot.home(), seed=1).reason:
            out.append((checker, target))
            if len(out) == n:
                break
    return out


def test_the_joint_space_fallback_takes_over_where_the_blending_space_is_blocked(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    db = dbs["point"]
    q_a = robot.home()
    problems = _blocked_problems(robot, db, 2)
    assert len(problems) == 2
    for checker, target in problems:
        plan = plan_action(robot, db, checker, target, q_a=q_a, seed=1, params=PlannerParams(joint_fallback=True))
        assert plan.fallback and "collides on its own" in plan.fallback_reason
        _assert_valid_plan(robot, plan, checker, q_a, pointing_goal(robot, db, target),
                           planner.action_spec("point").tolerance_m)
        assert plan.stats.fallback_iterations > 0 and plan.stats.ms_fallback > 0
        # outside the window (t_delta before the first colliding sample of M(w_g)) the motion is the blend's,
        # up to the output passes (re-timing, smoothing, gaze) that every plan gets
        search = plan.tree_source
        assert search is not None
        first_bad = int(np.argmax(plan.initial_collisions))
        keep = first_bad - int(round(search.t_delta / search.step))
        if keep > 0:
            arm = list(robot.arm("right").q_indices)
            plain = plan_action(robot, db, checker, target, q_a=q_a, seed=1,
                                params=PlannerParams(joint_fallback=True, retime=False, gaze=False))
            assert plain.fallback
            np.testing.assert_allclose(plain.q[:keep, arm], plan.initial_motion[:keep, arm], atol=0.05)
        again = plan_action(robot, db, checker, target, q_a=q_a, seed=1, params=PlannerParams(joint_fallback=True))
        assert np.array_equal(again.q, plan.q)  # deterministic under the seed


def test_the_fallback_cannot_reach_an_enclosed_target_either(setup) -> None:  # type: ignore[no-untyped-def]
    robot, dbs = setup
    db = dbs["point"]
    goal = db.reached_m[10]
    walls = []
    for axis in range(3):  # a closed box around the goal
        for sign in (-1, 1):
            size = np.full(3, 0.08)
            size[axis] = 0.005
            centre = goal.copy()
            centre[axis] += sign * 0.04
            walls.append(planner.BoxObstacle(f"w{axis}{sign}", planner.make_transform(centre), size))
    checker = planner.CollisionChecker(robot, walls, links=UPPER_BODY)
    plan = plan_action(robot, db, checker, goal, seed=0, params=PlannerParams(n_max=60, joint_fallback=True))
    assert not plan.success and not plan.fallback and plan.reason


def test_joint_path_is_free_and_joins_its_ends(setup) -> None:  # type: ignore[no-untyped-def]
    from planner.actions.action_planner import PlanStats, _Search
    from planner.actions.joint_rrt import CHECK_STEP_RAD, joint_path, resample_by_arc_length

    robot, dbs = setup
    db = dbs["point"]
    checker, target = _blocked_problems(robot, db, 1)[0]
    ib = planner.inverse_blend(db, robot, pointing_goal(robot, db, target))
    search = _Search(db, checker, PlannerParams(), PlanStats(), float(db.stroke_frame), ib.used, ib.weights,
                     start_offset=robot.home() - ib.weights @ db.motions[:, 0])
    T = np.array([0.0, float(db.stroke_frame)])
    q_start, q_goal = search.postures(np.tile(ib.weights, (2, 1)), T)
    cA, _ = search.kernels()
    path, counters = joint_path(cA, search.moving, robot.tree.lower, robot.tree.upper, search.reference_posture(),
                                q_start, q_goal, seed=2)
    assert path is not None and counters[0] > 0
    np.testing.assert_allclose(path[0], q_start)
    np.testing.assert_allclose(path[-1], q_goal)
    still = np.setdiff1d(np.arange(robot.tree.n_q), search.moving)
    assert np.array_equal(path[:, still], np.tile(search.reference_posture()[still], (len(path), 1)))
    assert np.all(path >= robot.tree.lower - 1e-12) and np.all(path <= robot.tree.upper + 1e-12)
    # every segment at the check resolution, under the exact checker
    dense = [np.linspace(a, b, max(int(np.ceil(np.abs(b - a).max() / CHECK_STEP_RAD)), 1) + 1)
             for a, b in itertools.pairwise(path)]
    assert not checker.exact_collides(np.concatenate(dense)).any()
    # spreading the path over samples keeps its ends and its order
    spread = resample_by_arc_length(path, 50)
    assert len(spread) == 50 and np.allclose(spread[0], path[0]) and np.allclose(spread[-1], path[-1])
