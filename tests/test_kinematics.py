"""Forward kinematics of the shipped robots against hand-computed poses."""

from __future__ import annotations

import numpy as np
import pytest

import planner
from tests.conftest import ROBOTS

UPPER_ARM_M, FOREARM_M, HAND_M = 0.090, 0.085, 0.040
ARM_M = UPPER_ARM_M + FOREARM_M + HAND_M
SHOULDER_Y_M, SHOULDER_Z_M = 0.080, 0.110  # roll axis of the left shoulder in the torso frame


def _q(robot: planner.Robot, **angles: float) -> np.ndarray:
    q = robot.home()
    for name, value in angles.items():
        q[robot.tree.joint_index(name)] = value
    return q


def _link_pos(robot: planner.Robot, q: np.ndarray, link: str) -> np.ndarray:
    return robot.tree.fk(q)[robot.tree.link_index(link), :3, 3]


def test_rest_pose_arm_hangs_down(humanoid: planner.Robot) -> None:
    tip = _link_pos(humanoid, humanoid.home(), "l_hand_tip")
    np.testing.assert_allclose(tip, [0.0, SHOULDER_Y_M, SHOULDER_Z_M - ARM_M], atol=1e-12)


def test_arm_straight_out_forward(humanoid: planner.Robot) -> None:
    tip = _link_pos(humanoid, _q(humanoid, r_sho_pitch=np.pi / 2), "r_hand_tip")
    np.testing.assert_allclose(tip, [ARM_M, -SHOULDER_Y_M, SHOULDER_Z_M], atol=1e-12)


def test_arm_straight_out_sideways(humanoid: planner.Robot) -> None:
    tip = _link_pos(humanoid, _q(humanoid, l_sho_roll=np.pi / 2), "l_hand_tip")
    np.testing.assert_allclose(tip, [0.0, SHOULDER_Y_M + ARM_M, SHOULDER_Z_M], atol=1e-12)
    tip_r = _link_pos(humanoid, _q(humanoid, r_sho_roll=np.pi / 2), "r_hand_tip")
    np.testing.assert_allclose(tip_r, [0.0, -SHOULDER_Y_M - ARM_M, SHOULDER_Z_M], atol=1e-12)


def test_elbow_at_ninety_degrees(humanoid: planner.Robot) -> None:
    q = _q(humanoid, l_el=np.pi / 2)
    elbow = _link_pos(humanoid, q, "l_forearm")
    tip = _link_pos(humanoid, q, "l_hand_tip")
    np.testing.assert_allclose(elbow, [0.0, SHOULDER_Y_M, SHOULDER_Z_M - UPPER_ARM_M], atol=1e-12)
    np.testing.assert_allclose(tip, [FOREARM_M + HAND_M, SHOULDER_Y_M, SHOULDER_Z_M - UPPER_ARM_M], atol=1e-12)
    # positive shoulder yaw is external rotation: the bent forearm turns outward (+y for the left arm)
    tip_yaw = _link_pos(humanoid, _q(humanoid, l_el=np.pi / 2, l_sho_yaw=np.pi / 2), "l_hand_tip")
    np.testing.assert_allclose(tip_yaw, [0.0, SHOULDER_Y_M + FOREARM_M + HAND_M, SHOULDER_Z_M - UPPER_ARM_M],
                               atol=1e-12)


def test_leg_bent_keeps_sole_flat(humanoid: planner.Robot) -> None:
    theta = 0.5
    q = _q(humanoid, l_hip_pitch=theta, l_knee=2 * theta, l_ank_pitch=theta)
    poses = humanoid.tree.fk(q)
    sole = poses[humanoid.tree.link_index("l_sole")]
    knee = poses[humanoid.tree.link_index("l_shin")]
    np.testing.assert_allclose(knee[:3, 3], [0.1 * np.sin(theta), 0.037, -0.06 - 0.1 * np.cos(theta)], atol=1e-12)
    np.testing.assert_allclose(sole[:3, 3], [0.0, 0.037, -0.09 - 0.2 * np.cos(theta)], atol=1e-12)
    np.testing.assert_allclose(sole[:3, :3], np.eye(3), atol=1e-12)


@pytest.mark.parametrize("name", ["bw_humanoid", "bw_upper", "op3"])
def test_link_lengths_preserved_and_batched_equals_single(name: str, rng: np.random.Generator) -> None:
    robot = planner.load_robot(ROBOTS / f"{name}.toml")
    tree = robot.tree
    Q = rng.uniform(tree.lower, tree.upper, size=(64, tree.n_q))
    base = planner.make_transform(np.array([0.3, -0.2, 0.29]), np.array([0.0, 0.0, 0.7]))
    batch = tree.fk_batch(Q, base)
    ref = tree.fk(robot.home(), base)
    for k in range(1, tree.n_links):
        p = tree.parent_of_link(k)
        d_ref = np.linalg.norm(ref[k, :3, 3] - ref[p, :3, 3])
        d_all = np.linalg.norm(batch[:, k, :3, 3] - batch[:, p, :3, 3], axis=1)
        np.testing.assert_allclose(d_all, d_ref, atol=1e-12)
    for i in (0, 17, 63):
        np.testing.assert_allclose(batch[i], tree.fk(Q[i], base), atol=1e-14)
    # rotations stay orthonormal
    R = batch[:, :, :3, :3]
    np.testing.assert_allclose(np.einsum("nlij,nlkj->nlik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


def test_position_jacobian_matches_finite_differences(humanoid: planner.Robot, rng: np.random.Generator) -> None:
    tree = humanoid.tree
    q = rng.uniform(tree.lower, tree.upper)
    link = humanoid.arm("right").end_effector_link
    p, J = tree.position_jacobian(q, link)
    eps = 1e-7
    for i in range(tree.n_q):
        dq = np.zeros(tree.n_q)
        dq[i] = eps
        fd = (tree.fk(q + dq)[link, :3, 3] - tree.fk(q - dq)[link, :3, 3]) / (2 * eps)
        np.testing.assert_allclose(J[:, i], fd, atol=1e-6)
    np.testing.assert_allclose(p, tree.fk(q)[link, :3, 3])


def test_robot_semantics() -> None:
    op3 = planner.load_robot(ROBOTS / "op3.toml")
    assert op3.tree.n_q == 20 and all(len(a.joint_names) == 3 for a in op3.arms.values())
    bw = planner.load_robot(ROBOTS / "bw_humanoid.toml")
    assert bw.tree.n_q == 22 and all(len(a.joint_names) == 4 for a in bw.arms.values())
    upper = planner.load_robot(ROBOTS / "bw_upper.toml")
    assert not upper.legged and upper.head is not None
    for robot in (op3, bw):
        base = robot.base_pose()
        top = robot.tree.fk(robot.home(), base)[robot.tree.link_index("head"), 2, 3] + 0.075
        assert 0.45 <= top <= 0.56, top  # an OP3-class height
        sole = robot.tree.fk(robot.home(), base)[robot.legs["left"].sole_link, :3, 3]
        assert abs(sole[2]) < 1e-9  # standing on the floor at base_height_m


def test_center_of_mass(humanoid: planner.Robot) -> None:
    q = humanoid.home()
    com = humanoid.center_of_mass(q)
    assert abs(com[1]) < 1e-9  # left/right symmetric
    assert -0.05 < com[2] < 0.1
    q2 = q.copy()
    q2[humanoid.tree.joint_index("r_sho_pitch")] = np.pi / 2
    q2[humanoid.tree.joint_index("l_sho_pitch")] = np.pi / 2
    assert humanoid.center_of_mass(q2)[0] > com[0] + 0.005  # arms forward move the COM forward


def test_wrong_configuration_size(humanoid: planner.Robot) -> None:
    with pytest.raises(planner.RobotModelError, match="22 movable joints"):
        humanoid.tree.fk(np.zeros(3))
    with pytest.raises(planner.RobotModelError, match="unknown joint 'nope'"):
        humanoid.tree.joint_index("nope")
