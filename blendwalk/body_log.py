"""What the physics twin's body did, into the trajectory log: Foxglove's 3D panel channels and the verdict.

``/tf`` holds every link's pose in the world (``foxglove.FrameTransforms``, child frames
named as the URDF's links, so the 3D panel with the robot's URDF loaded shows it moving),
``/scene`` the obstacles, the target and the footsteps (``foxglove.SceneUpdate``);
``/body/contacts``, ``/body/track`` (root and hand paths, for the review's
planned-versus-simulated picture) and ``/body/verdict`` are JSON.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

import planner
import sim

from .log import TrajectoryLog
from .physics import BodyVerdict, PlannedMotion

__all__ = ["write_body", "TF_EVERY", "WORLD_FRAME"]

TF_EVERY = 3  # /tf at a third of the twin's record rate (about 33 Hz)
WORLD_FRAME = "world"
_TRACK_EVERY = 5  # /body/track at 20 Hz
_MAX_CLOUD_SPHERES = 400
_OBSTACLE = Color(r=0.55, g=0.55, b=0.6, a=0.6)
_TARGET_SURFACE = Color(r=0.95, g=0.55, b=0.1, a=0.8)
_TARGET = Color(r=0.9, g=0.1, b=0.1, a=1.0)
_FOOT = {0: Color(r=0.58, g=0.4, b=0.74, a=0.7), 1: Color(r=0.09, g=0.75, b=0.81, a=0.7)}


def _stamp(t_ns: int) -> Timestamp:
    ts = Timestamp()
    ts.FromNanoseconds(t_ns)
    return ts


def _pose(T: np.ndarray) -> Pose:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3]).ravel())
    return Pose(position=Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                orientation=Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3])))


def _obstacle_entity(o: planner.Obstacle, t_ns: int, color: Color) -> SceneEntity:
    e = SceneEntity(timestamp=_stamp(t_ns), frame_id=WORLD_FRAME, id=f"obstacle/{o.name}")
    pose = _pose(o.pose_in_world)
    if isinstance(o, planner.BoxObstacle):
        sx, sy, sz = (float(v) for v in o.size_m)
        e.cubes.append(CubePrimitive(pose=pose, size=Vector3(x=sx, y=sy, z=sz), color=color))
    elif isinstance(o, planner.SphereObstacle):
        d = 2 * o.radius_m
        e.spheres.append(SpherePrimitive(pose=pose, size=Vector3(x=d, y=d, z=d), color=color))
    elif isinstance(o, planner.CylinderObstacle):
        d = 2 * o.radius_m
        e.cylinders.append(CylinderPrimitive(pose=pose, size=Vector3(x=d, y=d, z=o.height_m), bottom_scale=1.0,
                                             top_scale=1.0, color=color))
    elif isinstance(o, planner.PointCloudObstacle):
        pts = planner.transform_points(o.pose_in_world, np.asarray(o.points))
        step = max(1, len(pts) // _MAX_CLOUD_SPHERES)
        d = 2 * o.point_radius_m
        for p in pts[::step]:
            e.spheres.append(SpherePrimitive(pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                       orientation=Quaternion(w=1.0)),
                                             size=Vector3(x=d, y=d, z=d), color=color))
    else:
        verts, faces = o.render_mesh()
        tri = TriangleListPrimitive(pose=Pose(orientation=Quaternion(w=1.0)), color=color)
        for v in verts[faces.ravel()]:
            tri.points.append(Point3(x=float(v[0]), y=float(v[1]), z=float(v[2])))
        e.triangles.append(tri)
    return e


def _scene_update(motion: PlannedMotion, footsteps: np.ndarray, t_ns: int, targets: tuple[str, ...]) -> SceneUpdate:
    update = SceneUpdate()
    scene = motion.scene
    if scene is not None:
        for o in scene.obstacles:
            update.entities.append(_obstacle_entity(o, t_ns, _TARGET_SURFACE if o.name in targets else _OBSTACLE))
        p = np.asarray(scene.target.position_in_world_m, dtype=float)
        target = SceneEntity(timestamp=_stamp(t_ns), frame_id=WORLD_FRAME, id="target")
        target.spheres.append(SpherePrimitive(pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                        orientation=Quaternion(w=1.0)),
                                              size=Vector3(x=0.02, y=0.02, z=0.02), color=_TARGET))
        update.entities.append(target)
    robot = motion.robot
    if robot.legged and len(footsteps):
        rects = [planner.sole_rectangle(robot, "left"), planner.sole_rectangle(robot, "right")]
        feet = SceneEntity(timestamp=_stamp(t_ns), frame_id=WORLD_FRAME, id="footsteps")
        for side, x, y, yaw, _t in footsteps:
            centre, half = rects[int(side)]
            c, s = math.cos(yaw), math.sin(yaw)
            cx, cy = x + c * centre[0] - s * centre[1], y + s * centre[0] + c * centre[1]
            feet.cubes.append(CubePrimitive(
                pose=Pose(position=Vector3(x=float(cx), y=float(cy), z=0.001),
                          orientation=Quaternion(w=math.cos(yaw / 2), z=math.sin(yaw / 2))),
                size=Vector3(x=2 * float(half[0]), y=2 * float(half[1]), z=0.002), color=_FOOT[int(side)]))
        update.entities.append(feet)
    return update


def write_body(log: TrajectoryLog, twin: sim.PhysicsTwin, motion: PlannedMotion, footsteps: np.ndarray,
               verdict: BodyVerdict, clock_at_log_start_s: float = 0.0) -> None:
    """Everything the twin recorded, stamped on the log's time line (the twin's clock minus
    ``clock_at_log_start_s``)."""
    tr = twin.trace
    bodies = tr.body_names
    robot_bodies = [(i, name) for i, name in enumerate(bodies) if i in twin.body.link_of_body]
    log.write_foxglove("/scene", _scene_update(motion, footsteps, log.stamp(0.0), twin.body.target_obstacles),
                       log.stamp(0.0))
    for k in range(0, len(tr.t_s), TF_EVERY):
        t_ns = log.stamp(tr.t_s[k] - clock_at_log_start_s)
        msg = FrameTransforms()
        pos, quat = tr.body_pos[k], tr.body_quat[k]
        for i, name in robot_bodies:
            msg.transforms.append(FrameTransform(
                timestamp=_stamp(t_ns), parent_frame_id=WORLD_FRAME, child_frame_id=name,
                translation=Vector3(x=float(pos[i, 0]), y=float(pos[i, 1]), z=float(pos[i, 2])),
                rotation=Quaternion(w=float(quat[i, 0]), x=float(quat[i, 1]), y=float(quat[i, 2]), z=float(quat[i, 3]))))
        log.write_foxglove("/tf", msg, t_ns)
    for ev in tr.contacts:
        row: dict[str, Any] = {"t_s": ev.start_s - clock_at_log_start_s, **ev.as_dict()}
        log.write("/body/contacts", row, log.stamp(ev.start_s - clock_at_log_start_s))
    arm = motion.robot.arm(motion.arm)
    tip = twin.body.body_of_link[motion.robot.tree.link_names[arm.end_effector_link]]
    arrays = tr.arrays()
    idx = np.arange(0, len(tr.t_s), _TRACK_EVERY)
    roots = arrays["root_in_world"][idx]
    log.write("/body/track", {
        "t_s": [round(float(t) - clock_at_log_start_s, 4) for t in arrays["t_s"][idx]],
        "root_xy_yaw": [[round(float(T[0, 3]), 4), round(float(T[1, 3]), 4), round(math.atan2(T[1, 0], T[0, 0]), 4)]
                        for T in roots],
        "hand_m": [[round(float(v), 4) for v in p] for p in arrays["body_pos"][idx, tip]]},
        log.stamp(tr.t_s[-1] - clock_at_log_start_s))
    log.write("/body/verdict", verdict.as_dict(), log.stamp(tr.t_s[-1] - clock_at_log_start_s))
