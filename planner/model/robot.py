"""A robot as the planner sees it: kinematic tree, arms, head, legs, capsules, masses.

Loaded from a robot TOML (``[robot]`` section; the ``[bus]`` and ``[servos]``
sections belong to :mod:`retarget`) that names its URDF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ConfigError, RobotModelError
from .capsules import CapsuleSet, adjacent_link_pairs, build_capsules
from .config_fields import Fields, load_toml
from .geometry import segment_segment_distance
from .kinematics import KinematicTree
from .urdf import UrdfModel, parse_urdf

__all__ = ["ArmSpec", "HeadSpec", "LegSpec", "Robot", "StepLimits", "load_robot"]

MAX_STEP_M = 1.0
MAX_STEP_PERIOD_S = 10.0


@dataclass(frozen=True)
class ArmSpec:
    """One arm: its joints (shoulder to elbow), their indices in ``q``, the end-effector link."""

    name: str
    joint_names: tuple[str, ...]
    q_indices: tuple[int, ...]
    end_effector_link: int
    end_effector_name: str
    shoulder_link: int


@dataclass(frozen=True)
class HeadSpec:
    pan_q_index: int
    tilt_q_index: int
    camera_link: int


@dataclass(frozen=True)
class LegSpec:
    name: str
    joint_names: tuple[str, ...]
    q_indices: tuple[int, ...]
    sole_link: int


@dataclass(frozen=True)
class StepLimits:
    """Footstep limits of a legged robot (metres, radians, seconds)."""

    max_length_m: float
    max_width_m: float
    min_width_m: float
    max_turn_rad: float
    period_s: float
    double_support_ratio: float
    foot_lift_m: float


class Robot:
    """Kinematics plus the semantic parts of a robot. Construct with :func:`load_robot`."""

    def __init__(self, name: str, model: UrdfModel, arms: dict[str, ArmSpec], head: HeadSpec | None,
                 legs: dict[str, LegSpec], base_height_m: float, steps: StepLimits | None,
                 source: Path | None = None,
                 mesh_bounds: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                 home_posture: dict[str, float] | None = None) -> None:
        self.name = name
        self.model = model
        self.tree = KinematicTree(model)
        self.arms = arms
        self.head = head
        self.legs = legs
        self.base_height_m = base_height_m
        self.steps = steps
        self.source = source
        self.mesh_bounds = mesh_bounds
        self.home_posture = dict(home_posture or {})
        self.capsules: CapsuleSet = build_capsules(self.tree, mesh_bounds)
        self.link_mass_kg = np.array([model.link(n).mass_kg for n in self.tree.link_names])
        self.link_com_in_link_m = np.array([model.link(n).com_in_link_m for n in self.tree.link_names])
        self.self_collision_pairs, self.ignored_self_pairs = self._self_pairs()

    # -- derived data ---------------------------------------------------------------------
    @property
    def legged(self) -> bool:
        return bool(self.legs)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.tree.joint_names

    @property
    def total_mass_kg(self) -> float:
        return float(self.link_mass_kg.sum())

    def arm(self, name: str) -> ArmSpec:
        try:
            return self.arms[name]
        except KeyError:
            raise RobotModelError(f"unknown arm {name!r}; this robot has: {', '.join(self.arms)}") from None

    def with_joint_limits(self, limits: dict[str, tuple[float, float]]) -> Robot:
        """The same robot with the joints of ``limits`` (name -> (lower, upper) rad) limited to those: the limits
        its actuators really allow (a servo map's), for the planner to plan within."""
        unknown = [n for n in limits if n not in self.tree.joint_names]
        if unknown:
            raise RobotModelError(f"no movable joint {', '.join(unknown)}; joints are: {', '.join(self.joint_names)}")
        joints = tuple(replace(j, lower=limits[j.name][0], upper=limits[j.name][1]) if j.name in limits else j
                       for j in self.model.joints)
        model = replace(self.model, joints=joints)
        return Robot(self.name, model, self.arms, self.head, self.legs, self.base_height_m, self.steps, self.source,
                     self.mesh_bounds, self.home_posture)

    def shoulder_centre_link(self, arm: str) -> int:
        """The link where the arm's first two (shoulder) axes meet: the origin of a pointing ray."""
        return self.tree.tree_joint_names.index(self.arm(arm).joint_names[1]) + 1

    def home(self) -> np.ndarray:
        """The rest configuration: standing, arms down. The zero pose, with the joints of ``[robot.home_posture]``
        (a maker's URDF whose zero holds the arms out, for one) set to their angles; clipped into the limits."""
        q = np.zeros(self.tree.n_q)
        for name, angle_rad in self.home_posture.items():
            q[self.tree.joint_index(name)] = angle_rad
        return np.clip(q, self.tree.lower, self.tree.upper)

    def base_pose(self, x_m: float = 0.0, y_m: float = 0.0, yaw_rad: float = 0.0) -> np.ndarray:
        """World pose of the root link for a placement on the floor."""
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:3, 3] = [x_m, y_m, self.base_height_m]
        return T

    def center_of_mass(self, q: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """Centre of mass (3,) in the frame of ``base``."""
        poses = self.tree.fk(q, base)
        com_w = np.einsum("lij,lj->li", poses[:, :3, :3], self.link_com_in_link_m) + poses[:, :3, 3]
        return (self.link_mass_kg[:, None] * com_w).sum(axis=0) / max(self.total_mass_kg, 1e-12)

    def end_effector_position(self, q: np.ndarray, arm: str, base: np.ndarray | None = None) -> np.ndarray:
        link = self.arm(arm).end_effector_link
        return self.tree.fk(q, base)[link, :3, 3].copy()

    def _self_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        caps = self.capsules
        bearing = {int(x) for x in caps.link}
        adjacent = adjacent_link_pairs(self.tree, bearing)
        a, b = caps.world_segments(self.tree.fk(self.home()))
        keep: list[tuple[int, int]] = []
        ignored: list[tuple[int, int]] = []
        for i in range(len(caps)):
            for j in range(i + 1, len(caps)):
                li, lj = int(caps.link[i]), int(caps.link[j])
                if li == lj or (min(li, lj), max(li, lj)) in adjacent:
                    continue
                d = segment_segment_distance(a[i], b[i], a[j], b[j]) - caps.radius_m[i] - caps.radius_m[j]
                (ignored if d <= 0.0 else keep).append((i, j))
        return (np.array(keep, dtype=np.int64).reshape(-1, 2), np.array(ignored, dtype=np.int64).reshape(-1, 2))


def _mesh_bounds(model: UrdfModel) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Bounds of every mesh used as a collision shape (files relative to the URDF)."""
    from ..collision.mesh_files import read_mesh

    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    base = model.path.parent if model.path is not None else Path.cwd()
    for link in model.links:
        for i, shape in enumerate(link.collisions):
            if shape.kind != "mesh" or shape.mesh_path in out:
                continue
            field = f"link[{link.name}].collision[{i}].geometry.mesh.filename"
            rel = shape.mesh_path.removeprefix("file://")
            p = (base / rel).resolve()
            if not p.is_file():
                raise ConfigError(model.path, field, "a mesh file that exists (relative to the URDF)",
                                  f"{rel!r}: no such file")
            try:
                vertices, triangles = read_mesh(p)
            except ConfigError as exc:
                raise ConfigError(model.path, field, f"{exc.expected} ({exc.field} of {rel})", exc.got) from None
            if triangles.shape[0] == 0:
                raise ConfigError(model.path, field, "a mesh with at least one triangle", f"{rel!r}: empty or unreadable")
            out[shape.mesh_path] = (vertices.min(axis=0), vertices.max(axis=0))
    return out


def _q_indices(tree: KinematicTree, joints: list[str], f: Fields, key: str) -> tuple[int, ...]:
    out = []
    for name in joints:
        if name not in tree.joint_names:
            raise f.error(key, "names of movable URDF joints (" + ", ".join(tree.joint_names) + ")", repr(name))
        out.append(tree.joint_index(name))
    return tuple(out)


def _check_chain(tree: KinematicTree, f: Fields, key: str, joints: list[str], tip_key: str, tip: int) -> None:
    """The joints of ``key`` form one chain from the body outward (each below the one before), and the link
    ``tip_key`` lies below the last one."""
    order = [tree.tree_joint_names.index(j) for j in joints]
    for (a, ja), (b, jb) in zip(zip(joints, order, strict=True), zip(joints[1:], order[1:], strict=True), strict=False):
        if not tree.is_below(int(tree.parent_link[jb]), ja + 1):
            raise f.error(key, "joints in order along one chain, from the body outward",
                          f"{b!r} does not come after {a!r}")
    if not tree.is_below(tip, order[-1] + 1):
        raise f.error(tip_key, f"a link at the end of the chain, below joint {joints[-1]!r}",
                      repr(tree.link_names[tip]))


def _link(tree: KinematicTree, f: Fields, key: str) -> int:
    name = f.string(key)
    if name not in tree.link_names:
        raise f.error(key, "the name of a URDF link", repr(name))
    return tree.link_index(name)


def load_robot(path: str | Path) -> Robot:
    """Load a robot TOML and its URDF. Raises :class:`ConfigError` with file and field on bad input."""
    p = Path(path)
    data = load_toml(p)
    root = Fields(data, p)
    rf = root.table("robot")
    rf.reject_unknown(["name", "urdf", "base_height_m", "legged", "arms", "head", "legs", "steps", "home_posture"])
    model = parse_urdf(rf.file("urdf"))
    sliding = [j.name for j in model.joints if j.type == "prismatic"]
    if sliding:  # every movable joint is driven by a servo, and a servo turns
        raise ConfigError(model.path, f"joint[{sliding[0]}].type", "revolute, continuous or fixed (each movable "
                          "joint has a servo, and a servo turns)", "prismatic")
    tree = KinematicTree(model)
    arms: dict[str, ArmSpec] = {}
    arms_f = rf.table("arms")
    if not arms_f.keys():
        raise arms_f.error("<any>", "at least one arm table, e.g. [robot.arms.left]", "none")
    for arm_name in arms_f.keys():
        af = arms_f.table(arm_name)
        af.reject_unknown(["joints", "end_effector"])
        joints = af.strings("joints")
        if len(joints) < 2:
            raise af.error("joints", "at least 2 arm joints (shoulder to elbow)", joints)
        idx = _q_indices(tree, joints, af, "joints")
        eef = _link(tree, af, "end_effector")
        _check_chain(tree, af, "joints", joints, "end_effector", eef)
        first_joint = tree.tree_joint_names.index(joints[0])
        shoulder = int(tree.parent_link[first_joint])
        arms[arm_name] = ArmSpec(arm_name, tuple(joints), idx, eef, af.string("end_effector"), shoulder)
    head = None
    if rf.has("head"):
        hf = rf.table("head")
        hf.reject_unknown(["pan", "tilt", "camera"])
        pan = _q_indices(tree, [hf.string("pan")], hf, "pan")[0]
        tilt = _q_indices(tree, [hf.string("tilt")], hf, "tilt")[0]
        head = HeadSpec(pan, tilt, _link(tree, hf, "camera"))
    legs: dict[str, LegSpec] = {}
    legged = rf.boolean("legged", False)
    if rf.has("legs"):
        lf = rf.table("legs")
        for leg_name in lf.keys():
            g = lf.table(leg_name)
            g.reject_unknown(["joints", "sole"])
            joints = g.strings("joints")
            if len(joints) != 6:
                raise g.error("joints", "6 leg joints (hip yaw, roll, pitch, knee, ankle pitch, roll)", joints)
            sole = _link(tree, g, "sole")
            q_idx = _q_indices(tree, joints, g, "joints")
            _check_chain(tree, g, "joints", joints, "sole", sole)
            shared = [j for a in arms.values() for j in a.joint_names if j in joints]
            if shared:
                raise g.error("joints", "leg joints that are in no arm", f"{shared[0]!r} is in an arm too")
            legs[leg_name] = LegSpec(leg_name, tuple(joints), q_idx, sole)
    if legged and len(legs) != 2:
        raise rf.error("legs", "two leg tables ([robot.legs.left], [robot.legs.right]) for a legged robot",
                       f"{len(legs)} found")
    steps = None
    if rf.has("steps"):
        sf = rf.table("steps")
        m = MAX_STEP_M  # a step, a stance or a foot lift longer than a metre is not a servo humanoid's
        steps = StepLimits(sf.number("max_length_m", positive=True, maximum=m),
                           sf.number("max_width_m", positive=True, maximum=m),
                           sf.number("min_width_m", positive=True, maximum=m),
                           sf.number("max_turn_rad", positive=True, maximum=math.pi),
                           sf.number("period_s", positive=True, maximum=MAX_STEP_PERIOD_S),
                           sf.number("double_support_ratio", minimum=0.0, maximum=0.9),
                           sf.number("foot_lift_m", positive=True, maximum=m))
        if steps.min_width_m > steps.max_width_m:
            raise sf.error("min_width_m", f"a value <= max_width_m ({steps.max_width_m})", steps.min_width_m)
    base_h = rf.number("base_height_m", 0.0, minimum=0.0)
    all_arm_joints = [j for a in arms.values() for j in a.joint_names]
    if len(set(all_arm_joints)) != len(all_arm_joints):
        raise ConfigError(p, "robot.arms", "each joint in at most one arm", "a joint appears twice")
    home: dict[str, float] = {}
    if rf.has("home_posture"):
        hp = rf.table("home_posture")
        for joint in hp.keys():
            _q_indices(tree, [joint], hp, joint)
            home[joint] = hp.number(joint, minimum=-2 * math.pi, maximum=2 * math.pi)
    return Robot(rf.string("name"), model, arms, head, legs, base_h, steps, p, _mesh_bounds(model), home)
