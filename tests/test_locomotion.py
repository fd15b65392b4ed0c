"""Locomotion and whole-body planning: A* unrolling, footsteps, ZMP preview control, leg IK, coordination."""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
import pytest

import planner
from blendwalk.action import plan_scene_action, upper_body_links
from blendwalk.databases import load_action_database
from blendwalk.locomotion import walking_for
from blendwalk.planfile import load_plan, plan_file_of, save_plan
from planner.locomotion.astar import ReachRegion, UnrollStats, unroll, walk_root_path
from planner.locomotion.footsteps import footsteps_along, relative_step, step_limit_violations
from planner.locomotion.leg_ik import leg_geometry, solve_leg, solve_leg_batch
from planner.locomotion.walking_pattern import generate_walk, sole_rectangle, zmp_support_margins
from planner.locomotion.zmp import PreviewController
from planner.whole_body import WholeBodyParams, plan_whole_body
from tests.conftest import ROBOTS


@pytest.fixture(scope="module")
def walking(humanoid: planner.Robot):  # type: ignore[no-untyped-def]
    w = walking_for(humanoid)
    assert w is not None
    return w


def _scene(obstacles: list[planner.Obstacle], target_xyz: tuple[float, float, float], action: str = "press",
           start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> planner.Scene:
    return planner.Scene("test", tuple(obstacles), planner.Target(action, np.array(target_xyz), None, "right"),
                         planner.Placement(*start), ROBOTS / "bw_humanoid.toml")


def _box(name: str, size: tuple[float, float, float], xyz: tuple[float, float, float]) -> planner.BoxObstacle:
    return planner.BoxObstacle(name, planner.make_transform(np.array(xyz)), np.array(size))


# -- legs, ZMP, footsteps ------------------------------------------------------------------------------

def test_leg_ik_round_trips_through_forward_kinematics(humanoid: planner.Robot, rng: np.random.Generator) -> None:
    for leg in ("left", "right"):
        g = leg_geometry(humanoid, leg)
        sole_link = humanoid.legs[leg].sole_link
        roots, soles, qs = [], [], []
        for _ in range(100):
            q = humanoid.home()
            q[list(g.q_indices)] = rng.uniform([-0.3, -0.2, -0.6, 0.2, -0.5, -0.2], [0.3, 0.2, 0.3, 1.2, 0.3, 0.2]) \
                * g.signs
            root = humanoid.base_pose(*rng.uniform(-1, 1, 3))
            roots.append(root)
            soles.append(humanoid.tree.fk(q, root)[sole_link])
            qs.append(q)
        q_batch, ok = solve_leg_batch(g, np.array(roots), np.array(soles))
        assert ok.all()
        for k in range(len(roots)):
            q_one, _ = solve_leg(g, roots[k], soles[k])
            np.testing.assert_allclose(q_one, q_batch[k], atol=1e-12)
            q = qs[k].copy()
            q[list(g.q_indices)] = q_batch[k]
            np.testing.assert_allclose(humanoid.tree.fk(q, roots[k])[sole_link], soles[k], atol=1e-9)


def test_preview_control_tracks_a_step_in_the_zmp_reference() -> None:
    ctrl = PreviewController.design(0.01, 0.25)
    assert ctrl.preview_steps == 160
    ref = np.zeros((400, 1))
    ref[200:] = 0.05
    com, zmp = ctrl.track(ref)
    assert abs(zmp[-1, 0] - 0.05) < 1e-3 and abs(com[-1, 0] - 0.05) < 2e-3
    assert np.abs(zmp - ref).max() < 0.5 * 0.05  # the ZMP cannot jump with the reference, but it never runs off
    assert com[150, 0] > 0.0  # the preview moves the CoM before the reference changes


def test_footsteps_along_a_curve_respect_the_step_limits(humanoid: planner.Robot) -> None:
    s = np.linspace(0.0, 1.0, 300)
    yaw = 1.2 * s
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0) * (1.5 / 300)
    steps = footsteps_along(np.column_stack([s * 10, xy, yaw]), humanoid.steps)
    assert step_limit_violations(steps, humanoid.steps) == []
    assert [f.side for f in steps[2:]] == [("left", "right")[k % 2] for k in range(len(steps) - 2)]
    end = 0.5 * (steps[-1].xy + steps[-2].xy)
    assert np.linalg.norm(end - xy[-1]) < 0.02  # the walk ends where the path does


def test_a_corner_in_the_route_is_walked_without_a_step_behind_the_other_foot(humanoid: planner.Robot) -> None:
    """A motion graph's transition turns the root within a frame or two; laid step by step, the corner took short
    steps on the spot, a foot landing behind the other (stutter steps): the heading is rounded first."""
    n = 200
    s = np.linspace(0.0, 1.0, n)
    yaw = np.where(s < 0.4, 0.0, np.radians(-19.0)) + np.where(s < 0.7, 0.0, np.radians(12.0))  # two corners
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1)[1:], axis=0)]) * (1.2 / n)
    steps = footsteps_along(np.column_stack([s * 10, xy, yaw]), humanoid.steps)
    assert step_limit_violations(steps, humanoid.steps) == []
    advance = [relative_step(a, b)[0] for a, b in itertools.pairwise(steps[1:-1])]
    assert min(advance) > 0.01, np.round(advance, 3)  # every step but the closing one lands ahead of the other foot
    assert steps[0].yaw_rad == yaw[0] and abs(steps[-1].yaw_rad - yaw[-1]) < 1e-9  # the ends' headings are kept


def test_a_route_sideways_is_side_stepped_within_the_width_limits(humanoid: planner.Robot) -> None:
    """A side-step route (the root moves left, facing ahead): the leading foot steps out and the other closes in,
    each as far as the stance width allows; without the width bound the steps were clamped and the walk ended short
    of its route."""
    n = 60
    path = np.zeros((n, 4))
    path[:, 0] = np.linspace(0.0, 3.0, n)
    path[:, 2] = np.linspace(0.0, 0.15, n)  # 15 cm to the left
    limits = humanoid.steps
    steps = footsteps_along(path, limits)
    assert step_limit_violations(steps, limits) == []
    rel = [relative_step(a, b) for a, b in itertools.pairwise(steps)]
    assert max(abs(r[0]) for r in rel) < 1e-6 and max(abs(r[2]) for r in rel) < 1e-6  # no step forward, no turn
    slack = limits.max_width_m - limits.min_width_m
    out = [r[1] for r, b in zip(rel, steps[1:], strict=True) if b.side == "left"][1:-1]
    assert min(out) > limits.max_width_m - 0.1 * slack  # stepping out: near the widest stance each time
    end = 0.5 * (steps[-1].xy + steps[-2].xy)
    assert np.linalg.norm(end - path[-1, 1:3]) < 1e-6  # it ends where the route does
    assert len(steps) <= 2 + 2 * int(np.ceil(0.15 / (0.9 * 0.5 * slack))) + 1  # (two steps move it half the slack)


def test_feet_land_on_the_footsteps_and_the_zmp_stays_in_the_support_polygon(humanoid: planner.Robot) -> None:
    s = np.linspace(0.0, 1.0, 200)
    path = np.column_stack([s * 5, 0.8 * s, 0.25 * np.sin(2.5 * s), 0.5 * np.cos(2.5 * s) * 0.5])
    path[:, 3] = np.arctan2(np.gradient(path[:, 2]), np.gradient(path[:, 1]))
    steps = footsteps_along(path, humanoid.steps)
    walk = generate_walk(humanoid, steps)
    assert walk.ik_unreachable == 0 and walk.limit_violations == 0
    for i, k in walk.landings:
        poses = humanoid.tree.fk(walk.q[k], walk.root_in_world[k])
        sole = poses[humanoid.legs[steps[i].side].sole_link, :3, 3]
        assert np.linalg.norm(sole[:2] - steps[i].xy) < 0.005 and abs(sole[2]) < 0.005
    rects = [sole_rectangle(humanoid, "left"), sole_rectangle(humanoid, "right")]
    margins = zmp_support_margins(walk.zmp_xy_m, walk.feet_in_world, walk.support, rects)
    assert margins.min() > 0.0, margins.min()
    assert np.all(walk.q >= humanoid.tree.lower - 1e-9) and np.all(walk.q <= humanoid.tree.upper + 1e-9)


# -- A* unrolling and coordination -------------------------------------------------------------------

def test_every_expanded_segment_is_collision_free(humanoid: planner.Robot, walking) -> None:  # type: ignore[no-untyped-def]
    wall = _box("wall", (0.04, 0.8, 0.6), (0.5, 0.0, 0.3))
    body = planner.CollisionChecker(humanoid, [wall], self_collision=False)
    q = humanoid.home()
    blocked = 0

    accepted: list[np.ndarray] = []

    def sweep(poses: np.ndarray) -> bool:
        nonlocal blocked
        bases = np.stack([humanoid.base_pose(*p) for p in poses])
        hit = body.first_collision_at(q, bases, 0.01) >= 0
        blocked += hit
        if not hit:
            accepted.append(bases)
        return hit

    stats = UnrollStats()
    region = ReachRegion((1.0, 0.0), 0.1, 0.25)
    node = next(unroll(walking.graph, walking.paths, walking.transforms, (0.0, 0.0, 0.0), region, sweep,
                       stats=stats), None)
    assert node is not None and blocked > 0  # the wall was met and walked around
    path = walk_root_path(node, walking.paths)
    np.testing.assert_allclose(path[-1, 1:], node.end_in_world, atol=1e-9)  # it ends where the search placed it
    bases = np.stack([humanoid.base_pose(x, y, a) for _, x, y, a in path])
    assert body.first_collision_at(q, bases) == -1
    exact = np.array([body.at(b).exact_clearance(q[None])[0] for b in bases[::3]])
    assert exact.min() > 0.0
    # every segment the search expanded (not only the chosen ones) is free under the exact checker
    every = np.concatenate(accepted)
    assert len(accepted) > 20
    picks = np.unique(np.linspace(0, len(every) - 1, 300).round().astype(int))  # spread over all of them
    exact_all = np.array([body.at(b).exact_clearance(q[None])[0] for b in every[picks]])
    assert exact_all.min() > 0.0
    assert np.abs(path[:, 2]).max() > 0.4  # around the end of the wall, not through it
    # the successors of a node checked in one call (sweeps_collide, as the whole-body planner does) give the same
    # search, node for node, as the segments checked one by one
    z = humanoid.base_height_m

    def on_floor(poses: np.ndarray) -> bool:
        return body.first_collision_on_floor(q, poses[:, :2], poses[:, 2], z, 0.01) >= 0

    def on_floor_batch(poses: np.ndarray, starts: np.ndarray) -> np.ndarray:
        return body.first_collisions_on_floor(q, poses[:, :2], poses[:, 2], z, 0.01, starts) >= 0

    one, many = UnrollStats(), UnrollStats()
    beside = ReachRegion((0.7, 0.55), 0.1, 0.25)  # past the wall's end: 850 expansions, a fifth of the segments blocked
    searches = [list(itertools.islice(unroll(walking.graph, walking.paths, walking.transforms, (0.0, 0.0, 0.0), beside,
                                             on_floor, stats=st, successors=walking.successors, sweeps_collide=batch), 2))
                for st, batch in ((one, None), (many, on_floor_batch))]
    assert len(searches[0]) == 2 and one.swept_rejected > 1000
    assert [(n.segment, n.end_in_world, n.time_s) for n in searches[0]] == \
        [(n.segment, n.end_in_world, n.time_s) for n in searches[1]]
    assert dataclasses.astuple(one) == dataclasses.astuple(many)


def test_the_demo_walk_goes_on_without_a_jump_back_or_a_step_on_the_spot() -> None:
    """The light switch's walk passes several transitions, whose alignment put the next segment's root up to 27 mm
    behind the previous one's: laid along that path, a step landed 8 mm behind the other foot. The offsets are now
    faded out over the next segment's first frames (Kovar's blend)."""
    from blendwalk.config import shipped_scene

    scene = planner.load_scene(shipped_scene("light_switch"))
    robot = planner.load_robot(scene.robot_path)
    placed = plan_scene_action(scene, robot, seed=0)
    assert placed.plan.success, placed.plan.reason
    wb = placed.whole_body
    path = wb.root_path
    step = np.diff(path[:, 1:3], axis=0)
    forward = step[:, 0] * np.cos(path[:-1, 3]) + step[:, 1] * np.sin(path[:-1, 3])
    assert forward.min() > -0.002, forward.min()  # (before: -27 mm at a transition)
    advance = [relative_step(a, b)[0] for a, b in itertools.pairwise(wb.footsteps)][1:-1]
    assert min(advance) > 0.015, np.round(advance, 3)  # every step but the first and the closing one moves on


def test_a_target_behind_a_wall_is_reached_by_walking_around_it() -> None:
    # a light switch on a far wall; a screen stands across the straight way there
    scene = _scene([_box("screen", (0.04, 0.8, 0.6), (0.45, 0.0, 0.3)), _box("wall", (0.04, 2.0, 0.9), (1.35, 0.0, 0.45))],
                   (1.325, -0.05, 0.43), action="press")
    robot = planner.load_robot(scene.robot_path)
    placed = plan_scene_action(scene, robot, seed=0)
    wb = placed.whole_body
    assert placed.plan.success, placed.plan.reason
    assert len(wb.footsteps) > 4 and step_limit_violations(wb.footsteps, robot.steps) == []
    assert np.abs(wb.root_in_world[:, 1, 3]).max() > 0.4  # it went around the wall
    body = planner.CollisionChecker(robot, scene.obstacles, self_collision=False)
    # the whole motion, walk and action, at the output rate: the fast checker finds no collision
    walking_part = wb.t_s < wb.handover_t_s
    assert not any(body.at(b).collides(qk) for qk, b in zip(wb.q[walking_part][::10], wb.root_in_world[walking_part][::10],
                                                            strict=True))
    # the arms swing as in the walking clip, right against left, and the motion has no jump anywhere
    r_sho, l_sho = (robot.joint_names.index(n) for n in ("r_sho_pitch", "l_sho_pitch"))
    assert np.ptp(wb.q[walking_part, r_sho]) > 0.2
    assert np.corrcoef(wb.q[walking_part, r_sho], wb.q[walking_part, l_sho])[0, 1] < -0.9
    assert np.abs(np.diff(wb.q, axis=0)).max() < 0.1  # rad per 10 ms sample
    eef = robot.arm("right").end_effector_link
    hand = np.stack([robot.tree.fk(qk, b)[eef, :3, 3] for qk, b in zip(wb.q[~walking_part], wb.root_in_world[~walking_part],
                                                                       strict=True)])
    assert np.linalg.norm(hand - scene.target.position_in_world_m, axis=1).min() < 0.01  # the press reaches the switch


def test_an_unreachable_target_fails_with_a_reason_within_the_time_limit() -> None:
    # the target stands inside a closed pen: no placement within reach can be walked to
    pen = [_box("n", (1.0, 0.04, 0.6), (1.2, 0.5, 0.3)), _box("s", (1.0, 0.04, 0.6), (1.2, -0.5, 0.3)),
           _box("e", (0.04, 1.0, 0.6), (1.7, 0.0, 0.3)), _box("w", (0.04, 1.0, 0.6), (0.7, 0.0, 0.3))]
    scene = _scene(pen, (1.2, 0.0, 0.3), action="press")
    robot = planner.load_robot(scene.robot_path)
    walking_for(robot)  # the motion graph: built once (a second or two on a fresh cache), then kept
    t0 = time.perf_counter()
    placed = plan_scene_action(scene, robot, params=WholeBodyParams(time_limit_s=1.0))
    elapsed = time.perf_counter() - t0
    assert not placed.plan.success
    assert "walk" in placed.plan.reason or "time limit" in placed.plan.reason, placed.plan.reason
    assert elapsed < 3.0  # the limit plus loading the database


def test_upper_body_robot_plans_the_action_alone(tmp_path) -> None:  # type: ignore[no-untyped-def]
    scene = planner.load_scene(ROBOTS.parent / "scenes" / "point_over.toml")
    robot = planner.load_robot(ROBOTS / "bw_upper.toml")
    db = load_action_database(robot, "point", "right")
    body = planner.CollisionChecker(robot, scene.obstacles, self_collision=False)
    upper = planner.CollisionChecker(robot, body.obstacle_set, links=upper_body_links(robot))
    wb = plan_whole_body(robot, db, body, upper, scene.target.position_in_world_m, (0.0, 0.0, 0.0), None, None, None)
    assert wb.success and wb.upper_body_only and wb.footsteps == [] and wb.handover_t_s == 0.0


def test_whole_body_plan_file_round_trip(tmp_path) -> None:  # type: ignore[no-untyped-def]
    scene = planner.load_scene(ROBOTS.parent / "scenes" / "pour_table.toml")
    robot = planner.load_robot(scene.robot_path)
    placed = plan_scene_action(scene, robot)
    assert placed.plan.success
    path = save_plan(tmp_path / "p.npz", plan_file_of("r", "s", robot.joint_names, placed, {"k": 1}))
    pf = load_plan(path)
    np.testing.assert_array_equal(pf.q_rad, placed.whole_body.q)
    np.testing.assert_array_equal(pf.root_in_world, placed.whole_body.root_in_world)
    assert len(pf.footsteps) == len(placed.whole_body.footsteps) > 2
    assert pf.handover_t_s == placed.whole_body.handover_t_s > 0


def test_planning_on_a_cold_compile_cache_is_not_cut_short_by_compiling(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # a fresh machine compiles every kernel on first use (seconds): that must not eat the planner's time limit
    import os
    import subprocess
    import sys

    from tests.conftest import ROOT

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    proc = subprocess.run([sys.executable, "-m", "blendwalk", "plan", "light_switch", "--out", str(tmp_path / "p.npz"),
                           "--quiet"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "press with the right arm planned after" in proc.stdout


def test_where_the_blending_space_is_blocked_the_whole_body_planner_falls_back_to_joint_space() -> None:
    robot = planner.load_robot(ROBOTS / "bw_upper.toml")
    db = load_action_database(robot, "point", "right")
    eef = robot.arm("right").end_effector_link
    base = robot.base_pose(0.0, 0.0, 0.0)
    rng = np.random.default_rng(5)
    for _ in range(80):  # a ball on the hand's way that no blend of the examples passes
        target = db.reached_m[rng.integers(db.n_examples)] + rng.normal(scale=0.01, size=3)
        w = planner.inverse_blend(db, robot, target).weights
        path = robot.tree.fk_batch(db.blend(w)[: db.stroke_frame + 1])[:, eef, :3, 3]
        centre = path[rng.integers(len(path) // 3, 2 * len(path) // 3)] + rng.normal(scale=0.01, size=3)
        ball = planner.SphereObstacle("ball", base @ planner.make_transform(centre), float(rng.uniform(0.03, 0.07)))
        body = planner.CollisionChecker(robot, [ball], self_collision=False)
        upper = planner.CollisionChecker(robot, body.obstacle_set, links=upper_body_links(robot))
        target_w = planner.transform_points(base, target[None])[0]
        plain = plan_whole_body(robot, db, body, upper, target_w, (0.0, 0.0, 0.0), None, None, None,
                                params=WholeBodyParams(joint_fallback=False))
        if plain.success or "collides on its own" not in plain.reason:
            continue
        wb = plan_whole_body(robot, db, body, upper, target_w, (0.0, 0.0, 0.0), None, None, None)
        assert wb.success and wb.action is not None and wb.action.fallback, wb.reason
        assert not upper.at(base).exact_collides(wb.q).any()
        # the fallback searched the acting arm only: the other hand moves as the blend moves it, not across the body
        other = robot.arm("left").end_effector_link
        fall = robot.tree.fk_batch(wb.action.q)[:, other, :3, 3]
        blend = robot.tree.fk_batch(db.blend(wb.action.weights_goal)[: db.stroke_frame + 1])[:, other, :3, 3]
        moved = float(np.linalg.norm(fall - fall[0], axis=1).max())
        assert moved <= float(np.linalg.norm(blend - blend[0], axis=1).max()) + 0.01, moved
        break
    else:
        pytest.fail("no blocked problem found")


def test_the_warm_up_runs_the_search_loop_and_the_precompile_child_exits_cleanly() -> None:
    # a warm-up that never searched (its problem blocked for every example) left the search loop to compile
    # inside the first plan's time limit
    import subprocess
    import sys

    from blendwalk import precompile
    from planner.whole_body import _tiny_plans

    robot = planner.load_robot(ROBOTS / "bw_humanoid.toml")
    db = load_action_database(robot, "press", "right")
    plan = _tiny_plans(robot, db, rest=False)
    assert plan is not None and plan.stats.expansions > 0
    assert precompile.action_kernels_cached()  # compiled above, so ...
    assert precompile.start(ROBOTS / "bw_humanoid.toml", "press", "right") is None  # ... nothing to start
    child = subprocess.run([sys.executable, "-m", "blendwalk.precompile", str(ROBOTS / "bw_humanoid.toml"), "press",
                            "right"], capture_output=True, text=True, timeout=300)
    assert child.returncode == 0, child.stderr
