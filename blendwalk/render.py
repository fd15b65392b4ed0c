"""Pictures of a robot in a scene: a perspective view plus front, side and top projections."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PolyCollection
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

import planner

__all__ = ["render_scene", "render_database", "render_plan_problem", "render_animation", "render_whole_body",
           "render_joint_axis", "pointing_ray"]

# View name -> (horizontal axis, vertical axis, label) of the world frame.
_VIEWS = (("front (looking -X)", 1, 2, "y [m]", "z [m]"), ("side (looking +Y)", 0, 2, "x [m]", "z [m]"),
          ("top (looking -Z)", 0, 1, "x [m]", "y [m]"))
_ROBOT_COLOR = "#1f5fa8"
_OBSTACLE_COLOR = "#b0723a"
_TARGET_COLOR = "#d62728"
_PATH_COLOR = "#2ca02c"
_RAY_COLOR = "#9467bd"
_POINTS_PER_METRE = 260.0  # capsule radius -> matplotlib line width


def _draw_obstacles_3d(ax, meshes: list[tuple[np.ndarray, np.ndarray]], max_faces: int, alpha: float) -> None:  # type: ignore[no-untyped-def]
    """Meshes as translucent faces (thinned to ``max_faces``), point clouds as dots."""
    for verts, faces in meshes:
        if faces.shape[0]:
            step = max(1, faces.shape[0] // max_faces)
            ax.add_collection3d(Poly3DCollection(verts[faces[::step]], facecolor=_OBSTACLE_COLOR, alpha=alpha,
                                                 edgecolor="none"))
        else:
            ax.scatter(*verts[::3].T, s=1, c=_OBSTACLE_COLOR)


def _frame_3d(ax, centre: np.ndarray, half: float, elev: float, azim: float) -> None:  # type: ignore[no-untyped-def]
    """A cube of side 2*half around ``centre`` (standing on the floor), labelled axes, a viewpoint."""
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    floor = max(0.0, centre[2] - half)
    ax.set_zlim(floor, floor + 2 * half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=elev, azim=azim)


def _robot_segments(robot: planner.Robot, q: np.ndarray, base: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    poses = robot.tree.fk(q, base)
    a, b = robot.capsules.world_segments(poses)
    return a, b, robot.capsules.radius_m


def pointing_ray(robot: planner.Robot, q: np.ndarray, base: np.ndarray, arm: str, target: np.ndarray) -> np.ndarray:
    """(2, 3) the pointing ray at ``q``: from the shoulder through the fingertip, as far as the target and a tenth
    beyond (world frame)."""
    poses = robot.tree.fk(q, base)
    shoulder = poses[robot.shoulder_centre_link(arm), :3, 3]
    tip = poses[robot.arm(arm).end_effector_link, :3, 3]
    d = tip - shoulder
    n = float(np.linalg.norm(d))
    reach = 1.1 * float(np.linalg.norm(target - shoulder))
    return np.stack([shoulder, shoulder + (d / n if n > 1e-9 else d) * reach])


def render_scene(path: Path, robot: planner.Robot, q: np.ndarray, base: np.ndarray, scene: planner.Scene,
                 hand_path: np.ndarray | None = None, title: str = "", extra_configs: Sequence[np.ndarray] = (),
                 arm: str | None = None) -> Path:
    """Draw the robot (capsules), obstacles, target and an optional hand path; for an action that points, the
    pointing ray of ``arm`` (default: the scene's, else the first); save a PNG."""
    fig = plt.figure(figsize=(13, 10))
    a, b, r = _robot_segments(robot, q, base)
    ray = None
    if planner.action_spec(scene.target.action).points:
        ray = pointing_ray(robot, q, base, arm or scene.target.arm or next(iter(robot.arms)),
                           scene.target.position_in_world_m)
    meshes = [o.render_mesh() for o in scene.obstacles]
    target = scene.target.position_in_world_m
    everything = np.concatenate([a, b, target[None]] + [v for v, _ in meshes])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) + 0.05

    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    _draw_obstacles_3d(ax3, meshes, 1500, 0.35)
    for extra in extra_configs:
        ea, eb, _ = _robot_segments(robot, extra, base)
        for i in range(ea.shape[0]):
            ax3.plot(*np.stack([ea[i], eb[i]]).T, color="0.6", lw=1)
    for i in range(a.shape[0]):
        ax3.plot(*np.stack([a[i], b[i]]).T, color=_ROBOT_COLOR, lw=max(1.0, r[i] * _POINTS_PER_METRE * 0.5),
                 solid_capstyle="round")
    ax3.scatter(*target, color=_TARGET_COLOR, s=60, marker="*", depthshade=False)
    if hand_path is not None:
        ax3.plot(*hand_path.T, color=_PATH_COLOR, lw=2)
    if ray is not None:
        ax3.plot(*ray.T, color=_RAY_COLOR, lw=1.5, ls="--")
    _frame_3d(ax3, centre, half, elev=22, azim=-130)
    ax3.set_title("perspective")

    for k, (name, h, v, hl, vl) in enumerate(_VIEWS):
        ax = fig.add_subplot(2, 2, k + 2)
        for verts, faces in meshes:
            if faces.shape[0]:
                step = max(1, faces.shape[0] // 3000)
                ax.add_collection(PolyCollection(verts[faces[::step]][:, :, [h, v]], facecolor=_OBSTACLE_COLOR,
                                                 alpha=0.25, edgecolor="none"))
            else:
                ax.scatter(verts[:, h], verts[:, v], s=1, c=_OBSTACLE_COLOR)
        for i in range(a.shape[0]):
            ax.plot([a[i, h], b[i, h]], [a[i, v], b[i, v]], color=_ROBOT_COLOR,
                    lw=max(1.0, r[i] * _POINTS_PER_METRE), solid_capstyle="round", alpha=0.85)
        ax.scatter([target[h]], [target[v]], color=_TARGET_COLOR, s=90, marker="*", zorder=5, label="target")
        if hand_path is not None:
            ax.plot(hand_path[:, h], hand_path[:, v], color=_PATH_COLOR, lw=2, label="hand path")
        if ray is not None:
            ax.plot(ray[:, h], ray[:, v], color=_RAY_COLOR, lw=1.5, ls="--", label="pointing ray")
        ax.set_xlim(centre[h] - half, centre[h] + half)
        ax.set_ylim(centre[v] - half, centre[v] + half)
        ax.set_aspect("equal")
        ax.set_xlabel(hl)
        ax.set_ylabel(vl)
        ax.set_title(name)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(title or f"{scene.name}: {scene.description}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def render_database(path: Path, robot: planner.Robot, db: planner.ActionDatabase, example: int = 0,
                    highlight: Sequence[int] = (), target: np.ndarray | None = None,
                    blended_q: np.ndarray | None = None) -> Path:
    """Hand paths of every example (robot root frame), the robot in one example's stroke pose (paper Fig. 4).

    ``highlight`` examples are drawn in red (e.g. the k blended by inverse blending) and,
    with ``target`` and ``blended_q``, the blended stroke pose and the target sphere.
    """
    eef = robot.arm(db.arm).end_effector_link
    paths = robot.tree.fk_batch(db.motions.reshape(-1, db.motions.shape[2]))[:, eef, :3, 3]
    paths = paths.reshape(db.n_examples, db.n_frames, 3)
    fig = plt.figure(figsize=(11, 9))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    hl = set(int(i) for i in highlight)
    for e in range(db.n_examples):
        red = e in hl
        ax.plot(*paths[e].T, color=_TARGET_COLOR if red else "0.55", lw=1.8 if red else 0.9, alpha=0.9 if red else 0.6)
        ax.scatter(*paths[e, db.stroke_frame], color=_TARGET_COLOR if red else "0.35", s=10)
    q = blended_q if blended_q is not None else db.stroke_postures[example]
    a, b, r = _robot_segments(robot, q, np.eye(4))
    for i in range(a.shape[0]):
        ax.plot(*np.stack([a[i], b[i]]).T, color=_ROBOT_COLOR, lw=max(1.0, r[i] * _POINTS_PER_METRE * 0.6),
                solid_capstyle="round")
    if target is not None:
        ax.scatter(*target, color="0.2", s=160, alpha=0.5, label="target")
        ax.legend(loc="upper left")
    allp = np.concatenate([paths.reshape(-1, 3), a, b])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    c, h = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_xlabel("x forward [m]")
    ax.set_ylabel("y left [m]")
    ax.set_zlabel("z up [m]")
    ax.view_init(elev=18, azim=-140)
    ax.set_title(f"{db.action} database on {db.robot_name}: {db.n_examples} examples, {db.arm} hand paths"
                 + (f"; {len(hl)} blended (red)" if hl else ""))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def render_plan_problem(path: Path, robot: planner.Robot, base: np.ndarray, scene: planner.Scene,
                        plan: planner.ActionPlan, db: planner.ActionDatabase) -> Path:
    """Like the paper's Figs. 5 and 8: the colliding initial blend, the two trees (wrist positions of the
    nodes, seeded branches thicker) and the solution."""
    arm = robot.arm(db.arm)
    eef = arm.end_effector_link
    wrist = robot.tree.parent_of_link(eef)
    fig = plt.figure(figsize=(14, 7))
    meshes = [o.render_mesh() for o in scene.obstacles]
    initial_hand = robot.tree.fk_batch(plan.initial_motion, base)[:, eef, :3, 3] if len(plan.initial_motion) else None

    def robot_at(ax, q: np.ndarray, color: str, alpha: float = 1.0) -> None:  # type: ignore[no-untyped-def]
        a, b, r = _robot_segments(robot, q, base)
        for i in range(a.shape[0]):
            ax.plot(*np.stack([a[i], b[i]]).T, color=color, lw=max(1.0, r[i] * _POINTS_PER_METRE * 0.45),
                    solid_capstyle="round", alpha=alpha)

    target = scene.target.position_in_world_m
    searched = len(plan.initial_motion) > 0  # a failure before the action planner has no blend and no hand goal
    hand_goal = base[:3, :3] @ plan.hand_goal_m + base[:3, 3] if searched else None
    ax1 = fig.add_subplot(1, 2, 1, projection="3d")
    _draw_obstacles_3d(ax1, meshes, 1200, 0.3)
    if initial_hand is not None:
        bad = plan.initial_collisions
        ax1.plot(*initial_hand.T, color="0.4", lw=1.5)
        ax1.scatter(*initial_hand[bad].T, color=_TARGET_COLOR, s=14, label="colliding frames")
        first_bad = int(np.argmax(bad)) if bad.any() else len(bad) - 1
        robot_at(ax1, plan.initial_motion[first_bad], _TARGET_COLOR, 0.8)
    else:
        robot_at(ax1, robot.home(), _ROBOT_COLOR)  # where it stands, at rest
    ax1.scatter(*target, color="k", marker="*", s=120, label="target")
    ax1.set_title(f"inverse blending: M(w_g) (residual {plan.residual_m * 1e3:.2f} mm),\n"
                  f"{int(plan.initial_collisions.sum())} colliding samples" if searched
                  else "the robot at rest where it stands, and the target", fontsize=10)
    ax1.legend(loc="upper left", fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    _draw_obstacles_3d(ax2, meshes, 1200, 0.3)
    by_frame = np.ascontiguousarray(db.motions.transpose(1, 0, 2))
    for tree, color in zip(plan.trees, ("#1f77b4", "#ff7f0e"), strict=True):
        if not tree:
            continue
        W = np.stack([n.w for n in tree])
        T = np.array([n.t for n in tree])
        i0 = np.clip(np.floor(T).astype(int), 0, db.n_frames - 2)
        f = (T - i0)[:, None]
        Q = (np.einsum("ne,neq->nq", W, by_frame[i0]) * (1 - f) + np.einsum("ne,neq->nq", W, by_frame[i0 + 1]) * f)
        P = robot.tree.fk_batch(Q, base)[:, wrist, :3, 3]
        for i, n in enumerate(tree):
            if n.parent >= 0 and n.alive:
                seeded = n.seed and tree[n.parent].seed
                ax2.plot(*np.stack([P[n.parent], P[i]]).T, color=color, lw=3.0 if seeded else 0.8,
                         alpha=1.0 if seeded else 0.6)
        ax2.scatter(*P[[i for i, n in enumerate(tree) if n.alive]].T, color=color, s=4)
    if plan.success:
        reach = plan.q[: plan.stroke_index + 1]
        hand = robot.tree.fk_batch(reach, base)[:, eef, :3, 3]
        ax2.plot(*hand.T, color=_PATH_COLOR, lw=2.5, label="solution (hand)")
        robot_at(ax2, reach[-1], _ROBOT_COLOR)
    else:
        robot_at(ax2, robot.home(), _ROBOT_COLOR, 0.5)
    if hand_goal is not None:
        ax2.scatter(*hand_goal, color="k", marker="*", s=120, label="hand goal")
    else:
        ax2.scatter(*target, color="k", marker="*", s=120, label="target")
    head = ("solution (blending search failed; joint-space fallback): " if plan.fallback
            else "solution: " if plan.success else "no solution: ")
    ax2.set_title(head + f"{plan.stats.expansions} expansions,\nT1 blue, T2 orange (wrists; seeds thick)",
                  fontsize=10)
    ax2.legend(loc="upper left", fontsize=8)
    if not plan.success:  # the reason, whole, above both panels
        import textwrap

        fig.suptitle("failed: " + "\n".join(textwrap.wrap(plan.reason, 150)[:4]), fontsize=10, color=_TARGET_COLOR)
    a, b, _ = _robot_segments(robot, robot.home(), base)
    pts = [target[None], a, b] + ([hand_goal[None]] if hand_goal is not None else []) + (
        [initial_hand] if initial_hand is not None else [])
    allp = np.concatenate(pts)
    c, h = allp.mean(axis=0), max(0.25, float(np.ptp(allp, axis=0).max()))
    for ax in (ax1, ax2):
        _frame_3d(ax, c, h, elev=20, azim=-120)
    fig.tight_layout()
    fig.subplots_adjust(top=0.9 if plan.success else 0.8)  # room for the reason above the panels' titles
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def render_animation(path: Path, robot: planner.Robot, q: np.ndarray, base: np.ndarray, scene: planner.Scene,
                     frames: int = 40, fps: int = 10) -> Path:
    """An animated GIF of the robot moving through ``q`` (samples, n_q) in the scene; ``base`` is one root pose
    (4, 4) or one per sample (samples, 4, 4) for a walk."""
    bases = np.asarray(base)
    if bases.ndim == 2:
        bases = np.repeat(bases[None], len(q), axis=0)
    from matplotlib.animation import FuncAnimation, PillowWriter

    idx = np.unique(np.linspace(0, len(q) - 1, min(frames, len(q))).round().astype(int))
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    meshes = [o.render_mesh() for o in scene.obstacles]
    _draw_obstacles_3d(ax, meshes, 800, 0.3)
    target = scene.target.position_in_world_m
    ax.scatter(*target, color=_TARGET_COLOR, s=60, marker="*")
    a0, b0, r = _robot_segments(robot, q[0], bases[0])
    lines = [ax.plot(*np.stack([a0[i], b0[i]]).T, color=_ROBOT_COLOR, lw=max(1.0, r[i] * _POINTS_PER_METRE * 0.4),
                     solid_capstyle="round")[0] for i in range(a0.shape[0])]
    pts = np.concatenate([a0, b0, target[None], bases[:, :3, 3]])
    c, h = pts.mean(axis=0), 0.5 * float(np.ptp(pts, axis=0).max()) + 0.1
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(0.0, 2 * h)
    ax.view_init(elev=18, azim=-130)
    title = ax.set_title("")

    def update(k: int):  # type: ignore[no-untyped-def]
        a, b, _ = _robot_segments(robot, q[idx[k]], bases[idx[k]])
        for i, line in enumerate(lines):
            line.set_data_3d(*np.stack([a[i], b[i]]).T)
        title.set_text(f"{scene.name}: sample {idx[k]} of {len(q) - 1}")
        return [*lines, title]

    anim = FuncAnimation(fig, update, frames=len(idx), blit=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


def render_whole_body(path: Path, robot: planner.Robot, scene: planner.Scene, plan: object) -> Path:
    """A whole-body plan (a :class:`blendwalk.planfile.PlanFile`): the top view with obstacles, footsteps, the
    motion-graph route and the pelvis path; the side view of the action at its stroke with the hand path."""
    from .planfile import PlanFile

    assert isinstance(plan, PlanFile)
    fig, (ax_top, ax_side) = plt.subplots(1, 2, figsize=(15, 7), gridspec_kw={"width_ratios": [1.4, 1.0]})
    meshes = [o.render_mesh() for o in scene.obstacles]
    target = scene.target.position_in_world_m
    bases = plan.base_poses(np.eye(4))
    for verts, faces in meshes:
        if faces.shape[0]:
            step = max(1, faces.shape[0] // 3000)
            ax_top.add_collection(PolyCollection(verts[faces[::step]][:, :, :2], facecolor=_OBSTACLE_COLOR,
                                                 alpha=0.25, edgecolor="none"))
        else:
            ax_top.scatter(verts[:, 0], verts[:, 1], s=1, c=_OBSTACLE_COLOR)
    colors = {0: "#9467bd", 1: "#17becf"}
    if robot.legged and robot.legs:
        rects = [planner.sole_rectangle(robot, "left"), planner.sole_rectangle(robot, "right")]
        for k, (side, x, y, yaw, _) in enumerate(plan.footsteps):
            c_, h_ = rects[int(side)]
            corners = np.array([[h_[0], h_[1]], [h_[0], -h_[1]], [-h_[0], -h_[1]], [-h_[0], h_[1]]]) + c_
            R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
            poly = corners @ R.T + [x, y]
            ax_top.add_patch(plt.Polygon(poly, closed=True, fill=False, edgecolor=colors[int(side)], lw=1.2,
                                         label=("left foot" if side == 0 else "right foot") if k < 2 else None))
    if len(plan.root_path):
        ax_top.plot(plan.root_path[:, 1], plan.root_path[:, 2], color="0.5", lw=1, ls="--",
                    label="motion-graph route")
    ax_top.plot(bases[:, 0, 3], bases[:, 1, 3], color=_ROBOT_COLOR, lw=1.5, label="pelvis")
    ax_top.scatter([target[0]], [target[1]], color=_TARGET_COLOR, s=120, marker="*", zorder=5, label="target")
    for k, label in ((0, "start"), (-1, "action placement")):
        x, y = bases[k, 0, 3], bases[k, 1, 3]
        yaw = np.arctan2(bases[k, 1, 0], bases[k, 0, 0])
        ax_top.annotate("", (x + 0.08 * np.cos(yaw), y + 0.08 * np.sin(yaw)), (x, y),
                        arrowprops={"arrowstyle": "->", "color": "k"})
        ax_top.text(x, y - 0.05, label, fontsize=8, ha="center")
    pts = np.concatenate([bases[:, :2, 3], target[None, :2]] + [v[:, :2] for v, _ in meshes])
    lo, hi = pts.min(axis=0) - 0.1, pts.max(axis=0) + 0.1
    ax_top.set_xlim(lo[0], hi[0])
    ax_top.set_ylim(lo[1], hi[1])
    ax_top.set_aspect("equal")
    ax_top.grid(alpha=0.3)
    ax_top.set_xlabel("x [m]")
    ax_top.set_ylabel("y [m]")
    ax_top.legend(loc="best", fontsize=8)
    steps = max(len(plan.footsteps) - 2, 0)
    ax_top.set_title(f"top view: {steps} steps, the action starts at {plan.handover_t_s:.1f} s")
    # the action, seen from the side, at the stroke
    act = np.nonzero(plan.times_s >= plan.handover_t_s - 1e-9)[0]
    arm = scene.target.arm or next(iter(robot.arms))
    eef = robot.arm(arm).end_effector_link
    q = plan.q_in_order(robot.joint_names)
    hand = np.stack([robot.tree.fk(q[k], bases[k])[eef, :3, 3] for k in act])
    ks = int(np.argmin(np.linalg.norm(hand - target, axis=1)))
    a, b, r = _robot_segments(robot, q[act[ks]], bases[act[ks]])
    for verts, faces in meshes:
        if faces.shape[0]:
            step = max(1, faces.shape[0] // 3000)
            ax_side.add_collection(PolyCollection(verts[faces[::step]][:, :, [0, 2]], facecolor=_OBSTACLE_COLOR,
                                                  alpha=0.25, edgecolor="none"))
    for i in range(a.shape[0]):
        ax_side.plot([a[i, 0], b[i, 0]], [a[i, 2], b[i, 2]], color=_ROBOT_COLOR, lw=max(1.0, r[i] * _POINTS_PER_METRE),
                     solid_capstyle="round", alpha=0.85)
    ax_side.plot(hand[: ks + 1, 0], hand[: ks + 1, 2], color=_PATH_COLOR, lw=2, label="hand path")
    ax_side.scatter([target[0]], [target[2]], color=_TARGET_COLOR, s=120, marker="*", zorder=5, label="target")
    centre = 0.5 * (np.concatenate([a, b, target[None]]).min(0) + np.concatenate([a, b, target[None]]).max(0))
    half = 0.5 * float(np.ptp(np.concatenate([a, b, target[None]]), axis=0).max()) + 0.1
    ax_side.set_xlim(centre[0] - half, centre[0] + half)
    ax_side.set_ylim(max(centre[2] - half, -0.02), centre[2] + half)
    ax_side.set_aspect("equal")
    ax_side.grid(alpha=0.3)
    ax_side.set_xlabel("x [m]")
    ax_side.set_ylabel("z [m]")
    ax_side.legend(loc="best", fontsize=8)
    ax_side.set_title(f"side view: {scene.target.action} at the stroke")
    fig.suptitle(f"{scene.name}: whole-body plan for {robot.name}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def render_joint_axis(path: Path, robot: planner.Robot, q: np.ndarray, joint: str, delta_rad: float) -> Path:
    """The robot at ``q`` (grey) and with ``joint`` turned ``delta_rad`` the URDF's positive way (blue), the joint's
    axis drawn as a red arrow: what ``blendwalk calibrate`` asks a person to compare with the real joint."""
    tree = robot.tree
    k = tree.joint_index(joint)
    moved = q.copy()
    moved[k] = q[k] + delta_rad
    base = robot.base_pose()
    poses = tree.fk(q, base)
    t = tree.tree_joint_names.index(joint)
    origin = poses[t + 1, :3, 3]
    axis = poses[t + 1, :3, :3] @ tree.axis[t]
    a0, b0, r = _robot_segments(robot, q, base)
    a1, b1, _ = _robot_segments(robot, moved, base)
    everything = np.concatenate([a0, b0])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) + 0.05
    arrow = np.stack([origin - 0.4 * half * axis, origin + 0.6 * half * axis])
    fig = plt.figure(figsize=(13, 5))
    for n, (name, elev, azim) in enumerate((("perspective", 20, -130), ("front", 0, 0), ("side", 0, -90))):
        ax = fig.add_subplot(1, 3, n + 1, projection="3d")
        for i in range(a0.shape[0]):
            ax.plot(*np.stack([a0[i], b0[i]]).T, color="0.7", lw=max(1.0, r[i] * _POINTS_PER_METRE * 0.5))
            ax.plot(*np.stack([a1[i], b1[i]]).T, color=_ROBOT_COLOR, lw=max(1.0, r[i] * _POINTS_PER_METRE * 0.4))
        ax.plot(*arrow.T, color=_TARGET_COLOR, lw=3)
        ax.scatter(*arrow[1], color=_TARGET_COLOR, s=50, marker="^", depthshade=False)
        _frame_3d(ax, centre, half, elev=elev, azim=azim)
        ax.set_title(name)
    fig.suptitle(f"{joint}: grey at the reference posture, blue turned {np.degrees(delta_rad):.0f} deg the positive "
                 "way\n(right-handed about the red axis: thumb along the arrow, fingers curl the positive way)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
