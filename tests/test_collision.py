"""Collision checks against primitives, meshes, point clouds and the robot itself."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import planner
from tests.conftest import probe_robot

RADIUS_M = 0.02


def _box() -> planner.BoxObstacle:
    # a box whose +x face is the plane x = 0.5
    return planner.BoxObstacle("box", planner.make_transform(np.array([0.4, 0.1, 0.3]), np.array([0.0, 0.0, 0.0])),
                               np.array([0.2, 0.4, 0.6]))


@pytest.mark.parametrize("exact", [False, True])
def test_sphere_one_millimetre_inside_and_outside_a_box_face(exact: bool) -> None:
    probe = probe_robot(RADIUS_M)
    checker = planner.CollisionChecker(probe, [_box()])
    inside = np.array([0.5 + RADIUS_M - 0.001, 0.1, 0.3])
    outside = np.array([0.5 + RADIUS_M + 0.001, 0.1, 0.3])
    fn = checker.exact_collides if exact else checker.collides_batch
    assert fn(inside[None])[0]
    assert not fn(outside[None])[0]
    np.testing.assert_allclose(checker.clearance(np.stack([inside, outside])), [-0.001, 0.001], atol=1e-9)


def test_rotated_box_and_cylinder_and_sphere() -> None:
    probe = probe_robot(RADIUS_M)
    yaw = planner.make_transform(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, np.pi / 4]))
    box = planner.BoxObstacle("rot", yaw, np.array([0.2, 0.2, 0.2]))
    corner_dir = np.array([np.cos(np.pi / 4) - np.sin(np.pi / 4), np.sin(np.pi / 4) + np.cos(np.pi / 4), 0.0])
    # along the box's local +x axis the face is 0.1 away
    local_x = yaw[:3, 0]
    assert corner_dir is not None
    cyl = planner.CylinderObstacle("cyl", planner.make_transform(np.array([0.0, 1.0, 0.0])), 0.05, 0.4)
    ball = planner.SphereObstacle("ball", planner.make_transform(np.array([0.0, -1.0, 0.0])), 0.1)
    checker = planner.CollisionChecker(probe, [box, cyl, ball])
    Q = np.stack([
        np.array([1.0, 0.0, 0.0]) + local_x * (0.1 + RADIUS_M - 0.001),
        np.array([1.0, 0.0, 0.0]) + local_x * (0.1 + RADIUS_M + 0.001),
        [0.05 + RADIUS_M - 0.001, 1.0, 0.1], [0.05 + RADIUS_M + 0.001, 1.0, 0.1],
        [0.0, 1.0, 0.2 + RADIUS_M - 0.001], [0.0, 1.0, 0.2 + RADIUS_M + 0.001],
        [0.0, -1.0 + 0.1 + RADIUS_M - 0.001, 0.0], [0.0, -1.0 + 0.1 + RADIUS_M + 0.001, 0.0],
    ])
    expected = [True, False] * 4
    assert list(checker.collides_batch(Q)) == expected
    assert list(checker.exact_collides(Q)) == expected


def _cube_mesh(centre: np.ndarray, half_m: float) -> planner.MeshObstacle:
    v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) * half_m
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                  [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return planner.MeshObstacle("cube", planner.make_transform(centre), v, f)


def test_mesh_obstacle_deep_inside_and_near_a_face() -> None:
    probe = probe_robot(RADIUS_M)
    mesh = _cube_mesh(np.array([0.0, 0.0, 0.5]), 0.15)
    assert mesh.watertight
    checker = planner.CollisionChecker(probe, [mesh])
    deep = np.array([0.0, 0.0, 0.5])  # centre far inside: needs the signed distance
    near_in = np.array([0.15 + RADIUS_M - 0.001, 0.0, 0.5])
    far_out = np.array([0.15 + RADIUS_M + 0.010, 0.0, 0.5])
    Q = np.stack([deep, near_in, far_out])
    assert list(checker.exact_collides(Q)) == [True, True, False]
    assert list(checker.collides_batch(Q)) == [True, True, False]
    # the fast checker is conservative: never free where the exact one collides
    rng = np.random.default_rng(5)
    R = rng.uniform(-0.3, 0.3, size=(400, 3)) + np.array([0.0, 0.0, 0.5])
    exact = checker.exact_collides(R)
    fast = checker.collides_batch(R)
    assert not np.any(exact & ~fast)
    # and not much more conservative than the grid error bound
    clearance_exact = checker.exact_clearance(R)
    wrong = fast & ~exact
    assert np.all(clearance_exact[wrong] < checker.obstacle_set.margin.max() + 1e-9)


def test_point_cloud_obstacle() -> None:
    probe = probe_robot(RADIUS_M)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.05, 0.05, size=(500, 3))
    pts[:, 2] = 0.0  # a flat patch of points at z = 0 around the origin
    cloud = planner.PointCloudObstacle("patch", planner.make_transform(np.array([0.3, 0.3, 0.3])), pts, 0.004)
    checker = planner.CollisionChecker(probe, [cloud])
    above_touch = np.array([0.3, 0.3, 0.3 + RADIUS_M + 0.004 - 0.003])
    above_free = np.array([0.3, 0.3, 0.3 + RADIUS_M + 0.004 + 0.012])
    far = np.array([0.0, 0.0, 0.0])
    Q = np.stack([above_touch, above_free, far])
    assert list(checker.exact_collides(Q)) == [True, False, False]
    assert list(checker.collides_batch(Q)) == [True, False, False]


def test_self_collision_hand_into_torso(humanoid: planner.Robot) -> None:
    checker = planner.CollisionChecker(humanoid, [])
    q = humanoid.home()
    assert not checker.collides(q)
    # right elbow at 90 degrees, upper arm rotated inward (negative yaw): the forearm crosses the torso
    bad = q.copy()
    for name, value in {"r_sho_yaw": -np.pi / 2, "r_el": np.pi / 2}.items():
        bad[humanoid.tree.joint_index(name)] = value
    hand = humanoid.tree.fk(bad)[humanoid.tree.link_index("r_hand_tip"), :3, 3]
    assert hand[1] > 0.0  # the right hand tip crossed the body's mid-plane
    assert checker.collides(bad)
    assert checker.exact_collides(bad[None])[0]
    # without self-collision the same posture is free (no obstacles)
    assert not planner.CollisionChecker(humanoid, [], self_collision=False).collides(bad)


def test_self_clearance_is_the_smallest_over_every_pair_whatever_the_culling(humanoid: planner.Robot,
                                                                             rng: np.random.Generator) -> None:
    """The fast checker skips capsule pairs by bounding spheres and by their axis-aligned boxes before it takes an
    exact segment distance; on random postures its smallest self-clearance equals the brute-force one over every
    pair, and its yes/no answer at margins around it agrees."""
    from planner.model.geometry import segment_segment_distance_xyz

    checker = planner.CollisionChecker(humanoid, [])
    tree, caps = humanoid.tree, humanoid.capsules
    pairs = humanoid.self_collision_pairs
    Q = rng.uniform(tree.lower, tree.upper, size=(200, tree.n_q))
    fast = checker.clearance(Q)
    for q, got in zip(Q, fast, strict=True):
        a, b = caps.world_segments(tree.fk(q))
        brute = min(segment_segment_distance_xyz(*a[i], *b[i], *a[j], *b[j]) - caps.radius_m[i] - caps.radius_m[j]
                    for i, j in pairs)
        assert got == pytest.approx(brute, abs=1e-12)
        for margin in (brute - 1e-6, brute + 1e-6):
            assert checker.collides(q, margin) == (brute < margin)


def test_arm_only_checker_and_placement(humanoid: planner.Robot) -> None:
    base = humanoid.base_pose(0.0, 0.0, 0.0)
    wall = planner.BoxObstacle("wall", planner.make_transform(np.array([0.22, 0.0, 0.4])), np.array([0.02, 1.0, 1.0]))
    arm_links = ["r_upper_arm", "r_forearm", "r_hand"]
    checker = planner.CollisionChecker(humanoid, [wall], base, links=arm_links)
    q = humanoid.home()
    assert not checker.collides(q)
    reach = q.copy()
    reach[humanoid.tree.joint_index("r_sho_pitch")] = np.pi / 2  # the fingertip reaches x = 0.215 + capsule
    assert checker.collides(reach)
    # the same checker moved back 10 cm no longer touches the wall
    assert not checker.at(humanoid.base_pose(-0.1, 0.0, 0.0)).collides(reach)


def test_batched_equals_single_on_a_scene(humanoid: planner.Robot, rng: np.random.Generator) -> None:
    scene = planner.load_scene(__import__("tests.conftest", fromlist=["SCENES"]).SCENES / "pour_table.toml")
    base = humanoid.base_pose(0.72, -0.05, 0.0)
    checker = planner.CollisionChecker(humanoid, scene.obstacles, base)
    tree = humanoid.tree
    Q = rng.uniform(tree.lower, tree.upper, size=(200, tree.n_q))
    batch = checker.collides_batch(Q)
    single = np.array([checker.collides(q) for q in Q])
    assert np.array_equal(batch, single)
    assert 0 < batch.sum() < len(Q)  # the test sees both outcomes
    exact = checker.exact_collides(Q)
    assert not np.any(exact & ~batch)  # conservative


@pytest.mark.parametrize("self_collision", [False, True])
def test_placements_on_the_floor_agree_with_base_poses(humanoid: planner.Robot, rng: np.random.Generator,
                                                       self_collision: bool) -> None:
    """The walk's swept-body check (link poses moved per placement) gives the verdicts of the check at each base
    pose (forward kinematics per pose), including the placements it skips as far from every obstacle."""
    scene = planner.load_scene(__import__("tests.conftest", fromlist=["SCENES"]).SCENES / "pour_table.toml")
    checker = planner.CollisionChecker(humanoid, scene.obstacles, self_collision=self_collision)
    q = humanoid.home()
    if self_collision:  # a posture that collides with itself collides wherever it stands
        q[humanoid.tree.joint_index("r_sho_roll")] = humanoid.tree.lower[humanoid.tree.joint_index("r_sho_roll")]
    xy = rng.uniform([-0.5, -1.0], [2.0, 1.0], size=(300, 2))
    yaw = rng.uniform(-np.pi, np.pi, size=300)
    margins = rng.choice([0.0, 0.01, 0.05], size=300)
    bases = np.stack([humanoid.base_pose(x, y, a) for (x, y), a in zip(xy, yaw, strict=True)])
    each = np.array([checker.first_collision_at(q, b[None], m) == 0 for b, m in zip(bases, margins, strict=True)])
    floor = np.array([checker.first_collision_on_floor(q, p[None], [a], humanoid.base_height_m, m) == 0
                      for p, a, m in zip(xy, yaw, margins, strict=True)])
    assert np.array_equal(floor, each)
    if self_collision:
        assert each.all()  # never skipped as far from the obstacles
    else:
        assert 0 < each.sum() < len(each)  # both outcomes seen
    first = checker.first_collision_on_floor(q, xy, yaw, humanoid.base_height_m, margins)
    assert first == (int(np.argmax(each)) if each.any() else -1)
    with pytest.raises(planner.CollisionError, match="one of each per placement"):
        checker.first_collision_on_floor(q, xy, yaw[:-1], humanoid.base_height_m)
    # several sweeps in one call (the walk search's successors of a node): each as if checked alone, an empty one free
    starts = np.array([0, 7, 7, 40, 41, 150, 300])
    firsts = checker.first_collisions_on_floor(q, xy, yaw, humanoid.base_height_m, margins, starts)
    for j, (a, b) in enumerate(itertools.pairwise(starts)):
        alone = checker.first_collision_on_floor(q, xy[a:b], yaw[a:b], humanoid.base_height_m, margins[a:b])
        assert firsts[j] == alone, j
    assert firsts[1] == -1 and (firsts >= 0).any()
    with pytest.raises(planner.CollisionError, match="starts must ascend from 0 to the 300 placements"):
        checker.first_collisions_on_floor(q, xy, yaw, humanoid.base_height_m, margins, np.array([0, 50, 40, 300]))


@pytest.mark.parametrize("contact", [False, True])
def test_checker_specialised_to_moving_joints_agrees_with_the_full_one(humanoid: planner.Robot,
                                                                        rng: np.random.Generator,
                                                                        contact: bool) -> None:
    from planner.actions.blend_search import collisions_along
    from planner.collision.moving_check import moving_kernel_args

    tree = humanoid.tree
    torus = planner.MeshObstacle("torus", planner.make_transform(np.array([0.12, -0.12, 0.25])),
                                 *_torus_arrays(0.05, 0.015))
    box = planner.BoxObstacle("box", planner.make_transform(np.array([0.05, 0.2, 0.2])), np.array([0.06, 0.06, 0.06]))
    checker = planner.CollisionChecker(humanoid, [torus, box], links=["r_upper_arm", "r_forearm", "r_hand", "l_hand",
                                                                       "head"])
    if contact:
        checker = checker.with_contact(["r_hand"], [0])
    moving = np.array([tree.joint_index(n) for n in ("r_sho_pitch", "r_sho_roll", "r_sho_yaw", "r_el")])
    q_ref = humanoid.home()
    Q = np.tile(q_ref, (3000, 1))
    Q[:, moving] = rng.uniform(tree.lower[moving], tree.upper[moving], size=(len(Q), len(moving)))
    full = checker.collides_batch(Q)
    c = moving_kernel_args(checker, q_ref, moving)
    mine = np.zeros(len(Q), dtype=np.bool_)
    collisions_along(Q, np.zeros(len(Q)), 0.0, False, c, c, False, mine)
    self_only = planner.CollisionChecker(humanoid, [], links=["r_upper_arm", "r_forearm", "r_hand"]).collides_batch(Q)
    assert 0.03 < full.mean() < 0.97 and self_only.any() and (full & ~self_only).any()  # both kinds of contact
    assert np.array_equal(mine, full)
    # fewer pairs are read than the full checker has (the legs cannot reach the arms' work)
    assert len(c[26]) < len(checker._pairs)
    # a posture that moves a joint outside the set is not what the specialised checker answers for: the static
    # part's verdict is taken at q_ref, so a colliding static part makes every posture collide
    bare = planner.CollisionChecker(humanoid, [])
    crossed = []
    for yaw in (-np.pi / 2, np.pi / 2):
        q_bad = q_ref.copy()
        q_bad[tree.joint_index("l_sho_yaw")] = yaw
        q_bad[tree.joint_index("l_el")] = np.pi / 2
        crossed.append(q_bad)
    q_bad = next(q for q in crossed if bare.collides(q))  # the left forearm (static here) crosses the torso
    assert moving_kernel_args(bare, q_bad, moving)[28] and not moving_kernel_args(bare, q_ref, moving)[28]


def _torus_arrays(major_m: float, minor_m: float) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24, endpoint=False), np.linspace(0, 2 * np.pi, 12, endpoint=False),
                       indexing="ij")
    x = (major_m + minor_m * np.cos(v)) * np.cos(u)
    y = (major_m + minor_m * np.cos(v)) * np.sin(u)
    z = minor_m * np.sin(v)
    vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    n_u, n_v = u.shape
    faces = []
    for i in range(n_u):
        for j in range(n_v):
            a, b = i * n_v + j, ((i + 1) % n_u) * n_v + j
            c, d = ((i + 1) % n_u) * n_v + (j + 1) % n_v, i * n_v + (j + 1) % n_v
            faces += [[a, b, c], [a, c, d]]
    return vertices, np.array(faces)
