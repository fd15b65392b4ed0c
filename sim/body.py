"""The robot's body in MuJoCo: its URDF on a free-floating base, a floor, the scene's obstacles and target.

Built from the planner's own robot and scene (so the twin and the planner see the same
shapes):

* the URDF, loaded by MuJoCo with ``fusestatic="false"`` so the hand tips and soles stay
  bodies; a legged robot gets a free joint on its root link, a robot on a stand stays
  bolted to the world; the URDF's cylinders become capsules, as the planner reads them;
* per joint, its servo's rotor inertia through the gear (armature), gear friction and a
  position actuator standing for the servo's controller and motor (:mod:`sim.motors`);
* a floor (a plane at z = 0, friction :data:`FLOOR_FRICTION`);
* the scene's obstacles: boxes, spheres and cylinders as geoms; a mesh as the convex hull
  of each of its connected parts (a non-convex part, such as a mug's handle, is filled in);
  a point cloud as the convex hulls of its clusters;
* the obstacles within :data:`TARGET_RADIUS_M` of the target (the switch, the cup) are
  marked as the target's own surface, so a contact with them is told apart;
* an IMU on the root link: orientation, gyro and accelerometer.

Robot geoms touch the world, not each other, except the feet and shins of the two legs
(a crossing step); other self-collisions are the planner's business and are not modelled.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree

import planner

from .motors import MotorSpec

__all__ = ["BodyModel", "build_body", "TIMESTEP_S", "FLOOR_FRICTION", "TARGET_RADIUS_M", "FLOOR", "ROBOT"]

TIMESTEP_S = 0.001  # the servos' control period: one physics step per firmware cycle
# sliding, torsional, rolling: a rubber sole on a hard floor is about 0.8-1.0 in sliding (an estimate)
FLOOR_FRICTION = (0.9, 0.005, 0.0001)
TARGET_RADIUS_M = 0.02  # obstacles this near the target are its own surface (as the planner's contact rule)
_POUR_TARGET_RADIUS_M = 0.10  # a pour's target hangs above its cup
_ROBOT_BIT, _WORLD_BIT = 1, 2
_MAX_HULLS_PER_OBSTACLE = 48
_CLUSTER_RADIUS_SHARE = 3.0  # point-cloud clusters: points closer than this many point radii are one part
_SOLE_CLEARANCE_M = 0.0005  # the feet start this far above the floor
FLOOR = "floor"
ROBOT = "robot"
_ROBOT_RGBA = [0.3, 0.42, 0.62, 1.0]


@dataclass
class BodyModel:
    """A compiled MuJoCo model of the robot in its scene, with the maps the twin needs."""

    model: mujoco.MjModel
    joint_names: tuple[str, ...]  # the robot's movable joints, in the robot's order
    qpos_adr: np.ndarray  # per joint
    dof_adr: np.ndarray  # per joint
    actuator_id: np.ndarray  # per joint
    free_base: bool
    root_body: int
    link_of_body: dict[int, str]  # MuJoCo body id -> URDF link name (robot bodies only)
    body_of_link: dict[str, int]
    geom_owner: np.ndarray  # per geom: "robot", "floor" or the obstacle's name
    geom_link: np.ndarray  # per geom: the robot link's name, or ""
    target_obstacles: tuple[str, ...]  # nearest the target first
    foot_links: tuple[str, ...]
    imu_site: int
    sensor_adr: dict[str, tuple[int, int]] = field(default_factory=dict)  # name -> (address, dimension)

    def joint_q(self, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.qpos_adr].copy()

    def joint_qd(self, data: mujoco.MjData) -> np.ndarray:
        return data.qvel[self.dof_adr].copy()

    def sensor(self, data: mujoco.MjData, name: str) -> np.ndarray:
        adr, dim = self.sensor_adr[name]
        return data.sensordata[adr:adr + dim].copy()

    def place(self, data: mujoco.MjData, q: np.ndarray, root_in_world: np.ndarray) -> None:
        """Put the robot in posture ``q`` with its root at ``root_in_world`` (4x4), at rest."""
        data.qpos[:] = self.model.qpos0
        data.qvel[:] = 0.0
        data.qpos[self.qpos_adr] = q
        if self.free_base:
            data.qpos[0:3] = root_in_world[:3, 3]
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(root_in_world[:3, :3]).ravel())
            data.qpos[3:7] = quat
        mujoco.mj_forward(self.model, data)


def _urdf_for_mujoco(robot: planner.Robot) -> str:
    if robot.model.path is None:
        raise planner.RobotModelError(f"robot {robot.name!r} has no URDF file to build its body from")
    text = robot.model.path.read_text(encoding="utf-8")
    head = text.index(">", text.index("<robot")) + 1
    return (text[:head] + '<mujoco><compiler fusestatic="false" discardvisual="false" balanceinertia="true"/>'
            "</mujoco>" + text[head:])


def _quat_of(rotation: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=float).ravel())
    return quat


def _hull_faces(points: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, triangles) of the convex hull of ``points``, or None when they span no volume."""
    if len(points) < 4:
        return None
    try:
        hull = ConvexHull(points)
    except QhullError:
        return None
    used = np.unique(hull.simplices)
    remap = -np.ones(len(points), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return points[used], remap[hull.simplices]


def _mesh_parts(vertices: np.ndarray, triangles: np.ndarray) -> list[np.ndarray]:
    """The vertex sets of a mesh's connected parts, largest first (at most _MAX_HULLS_PER_OBSTACLE; the rest
    are merged into the last)."""
    n = len(vertices)
    if n == 0 or len(triangles) == 0:
        return []
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    count, label = connected_components(graph, directed=False)
    used = np.zeros(n, dtype=bool)
    used[triangles.ravel()] = True
    parts = [np.nonzero((label == k) & used)[0] for k in range(count)]
    parts = sorted((p for p in parts if len(p)), key=len, reverse=True)
    if len(parts) > _MAX_HULLS_PER_OBSTACLE:
        parts = parts[:_MAX_HULLS_PER_OBSTACLE - 1] + [np.concatenate(parts[_MAX_HULLS_PER_OBSTACLE - 1:])]
    return [vertices[p] for p in parts]


def _cloud_parts(points: np.ndarray, point_radius_m: float) -> list[np.ndarray]:
    if len(points) == 0:
        return []
    pairs = cKDTree(points).query_pairs(max(point_radius_m, 1e-4) * _CLUSTER_RADIUS_SHARE, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) \
        else coo_matrix((n, n))
    count, label = connected_components(graph, directed=False)
    parts = sorted((points[label == k] for k in range(count)), key=len, reverse=True)
    if len(parts) > _MAX_HULLS_PER_OBSTACLE:
        parts = parts[:_MAX_HULLS_PER_OBSTACLE - 1] + [np.concatenate(parts[_MAX_HULLS_PER_OBSTACLE - 1:])]
    return parts


def _add_obstacle(spec: mujoco.MjSpec, obstacle: planner.Obstacle) -> list[mujoco.MjsGeom]:
    T = obstacle.pose_in_world
    body = spec.worldbody.add_body(name=f"obstacle/{obstacle.name}", pos=T[:3, 3], quat=_quat_of(T[:3, :3]))
    geoms: list[mujoco.MjsGeom] = []
    if isinstance(obstacle, planner.BoxObstacle):
        geoms.append(body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=0.5 * np.asarray(obstacle.size_m)))
    elif isinstance(obstacle, planner.SphereObstacle):
        geoms.append(body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[obstacle.radius_m, 0, 0]))
    elif isinstance(obstacle, planner.CylinderObstacle):
        geoms.append(body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                                   size=[obstacle.radius_m, 0.5 * obstacle.height_m, 0]))
    else:
        if isinstance(obstacle, planner.MeshObstacle):
            parts = _mesh_parts(np.asarray(obstacle.vertices, float), np.asarray(obstacle.triangles, np.int64))
        elif isinstance(obstacle, planner.PointCloudObstacle):
            parts = _cloud_parts(np.asarray(obstacle.points, float), obstacle.point_radius_m)
        else:
            raise planner.SceneError(f"obstacle {obstacle.name!r}: the physics twin has no model of a "
                                     f"{type(obstacle).__name__}")
        for k, part in enumerate(parts):
            hull = _hull_faces(part)
            if hull is None:  # a flat or tiny part: small spheres at its points
                for p in part[:: max(1, len(part) // 16)]:
                    geoms.append(body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.003, 0, 0], pos=p))
                continue
            name = f"obstacle/{obstacle.name}/hull{k}"
            mesh = spec.add_mesh(name=name, uservert=hull[0].ravel().tolist(), userface=hull[1].ravel().tolist())
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            geoms.append(body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name))
    for k, g in enumerate(geoms):
        g.name = f"obstacle/{obstacle.name}/{k}"
    return geoms


def _dress(spec: mujoco.MjSpec) -> None:
    """Looks only (the video): a light, a checkered floor."""
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    spec.worldbody.add_light(pos=[0.0, 0.0, 3.0], dir=[0.2, 0.2, -1.0], diffuse=[0.7, 0.7, 0.7])
    spec.add_texture(name="floor", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.82, 0.82, 0.8], rgb2=[0.68, 0.68, 0.66], width=256, height=256)
    spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.05).textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] \
        = "floor"


def _target_obstacles(scene: planner.Scene) -> tuple[str, ...]:
    target = np.asarray(scene.target.position_in_world_m, dtype=float)
    radius = _POUR_TARGET_RADIUS_M if scene.target.action == "pour" else TARGET_RADIUS_M
    near = sorted((float(o.signed_distance(target[None])[0]), o.name) for o in scene.obstacles)
    if scene.target.action == "pour":  # the cup under the spout: the nearest one only
        near = near[:1]
    return tuple(name for d, name in near if d < radius)  # nearest first


def build_body(robot: planner.Robot, motors: Mapping[str, MotorSpec], scene: planner.Scene | None = None,
               friction: Sequence[float] = FLOOR_FRICTION) -> BodyModel:
    """The MuJoCo model of ``robot`` (its joints driven by the servos of ``motors``, joint name -> motor) in
    ``scene``. Use :meth:`BodyModel.place` to put it at its start."""
    missing = [j for j in robot.joint_names if j not in motors]
    if missing:
        raise planner.RobotModelError(f"the physics twin needs a servo on every joint; none on: {', '.join(missing)}")
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(robot))
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    root = spec.worldbody.first_body()
    free = robot.legged
    if free:
        root.add_freejoint(name="root")
    tree = robot.tree
    leg_links: list[set[str]] = []  # per leg: the links whose geoms may touch the other leg's (foot, shin, thigh)
    for leg in robot.legs.values():
        chain, link = set(), leg.sole_link
        for _ in range(4):
            link = tree.parent_of_link(link)
            chain.add(tree.link_names[link])
        leg_links.append(chain)
    foot_links = tuple(tree.link_names[tree.parent_of_link(leg.sole_link)] for leg in robot.legs.values())
    leg_geoms: list[list[str]] = [[] for _ in leg_links]
    for body in spec.bodies:
        if body.name == "world":
            continue
        for k, g in enumerate(body.geoms):
            g.name = f"{body.name}/{k}"
            if g.type == mujoco.mjtGeom.mjGEOM_CYLINDER:  # the planner reads a URDF cylinder as a capsule
                g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
            g.contype, g.conaffinity = _ROBOT_BIT, _WORLD_BIT
            g.friction = list(friction)
            g.rgba = _ROBOT_RGBA
            for i, links in enumerate(leg_links):
                if body.name in links:
                    leg_geoms[i].append(g.name)
    for i in range(len(leg_geoms)):
        for j in range(i + 1, len(leg_geoms)):
            for a in leg_geoms[i]:
                for b in leg_geoms[j]:
                    spec.add_pair(geomname1=a, geomname2=b)
    for joint in spec.joints:
        if joint.name == "root":
            continue
        m = motors[joint.name]
        joint.armature = m.armature_kg_m2
        joint.frictionloss = m.frictionloss_nm
        joint.damping = [m.damping_nm_s_rad, 0.0, 0.0]  # MuJoCo 4: polynomial coefficients
        # the servo's position controller and motor (sim.motors): the twin sets kp, kv and the force range from
        # the firmware's gains at run time; the back-EMF is the joint's damping while the torque is on
        spec.add_actuator(name=joint.name, target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                          gainprm=[0.0] * 10, biasprm=[0.0] * 10, ctrllimited=False, forcelimited=True,
                          forcerange=[-m.stall_torque_nm, m.stall_torque_nm])
    _dress(spec)
    floor = spec.worldbody.add_geom(name=FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[20, 20, 0.1],
                                    friction=list(friction), material="floor")
    floor.contype, floor.conaffinity = _WORLD_BIT, _ROBOT_BIT
    owners: dict[str, str] = {}
    targets: tuple[str, ...] = ()
    if scene is not None:
        targets = _target_obstacles(scene)
        for o in scene.obstacles:
            for g in _add_obstacle(spec, o):
                g.contype, g.conaffinity = _WORLD_BIT, _ROBOT_BIT
                g.rgba = [0.9, 0.5, 0.1, 1.0] if targets[:1] == (o.name,) else [0.6, 0.6, 0.65, 0.85]
                owners[g.name] = o.name
    imu = root.add_site(name="imu")
    spec.add_sensor(name="imu_orientation", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
    spec.add_sensor(name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="imu")
    spec.add_sensor(name="imu_accelerometer", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
    del imu
    model = spec.compile()
    names = robot.joint_names
    qpos_adr = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
    dof_adr = np.array([model.jnt_dofadr[model.joint(n).id] for n in names])
    act = np.array([model.actuator(n).id for n in names])
    link_of_body = {b: model.body(b).name for b in range(1, model.nbody) if not model.body(b).name.startswith("obstacle/")}
    geom_owner = np.empty(model.ngeom, dtype=object)
    geom_link = np.empty(model.ngeom, dtype=object)
    for g in range(model.ngeom):
        gname = model.geom(g).name
        body_id = int(model.geom_bodyid[g])
        if gname == FLOOR:
            geom_owner[g], geom_link[g] = FLOOR, ""
        elif gname in owners:
            geom_owner[g], geom_link[g] = owners[gname], ""
        else:
            geom_owner[g], geom_link[g] = ROBOT, link_of_body.get(body_id, "")
    sensors = {model.sensor(s).name: (int(model.sensor_adr[s]), int(model.sensor_dim[s])) for s in range(model.nsensor)}
    return BodyModel(model, names, qpos_adr, dof_adr, act, free, model.body(root.name).id, link_of_body,
                     {v: k for k, v in link_of_body.items()}, geom_owner, geom_link, targets, foot_links,
                     model.site("imu").id, sensors)


def on_the_floor(robot: planner.Robot, q: np.ndarray, root_in_world: np.ndarray) -> np.ndarray:
    """``root_in_world`` moved up or down so that, in posture ``q``, the robot's lowest sole is just above the
    floor (a robot without legs is returned where it is)."""
    root = np.array(root_in_world, dtype=float)
    if not robot.legged:
        return root
    poses = robot.tree.fk(q, root)
    lowest = min(float(poses[leg.sole_link, 2, 3]) for leg in robot.legs.values())
    root[2, 3] += _SOLE_CLEARANCE_M - lowest
    return root


__all__ += ["on_the_floor"]
