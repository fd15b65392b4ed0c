"""Writes the three shipped robot descriptions (URDF + robot/servo-map TOML).

Run from the repository root: ``python configs/robots/make_robots.py``. The files it
writes are committed; edit the numbers here and re-run rather than editing the
outputs by hand, so that URDF and servo map stay consistent.

Frames: Z up, the robot faces +X, its left is +Y. Zero pose: standing straight,
arms hanging down, elbows straight. Sign conventions: positive shoulder pitch
raises the arm forward, positive roll abducts (both sides), positive elbow flexes, positive shoulder yaw rotates the upper arm outward (external rotation),
positive hip pitch swings the thigh forward, positive knee bends, positive head
tilt looks down.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))  # the servo limits come from sim.motors and blendwalk.limits

# A link without a collision shape is a servo's body: the XM430's case, 28.5 x 34 x 46.5 mm (e-manual).
SERVO_CASE_M = (0.0285, 0.034, 0.0465)


@dataclass(frozen=True)
class Shape:
    """A collision shape: its URDF snippet, and what its inertia needs (solid, uniform density)."""

    xml: str
    kind: str  # "box" (dims: x, y, z), "cylinder" (radius, length along z), "sphere" (radius)
    center: tuple[float, float, float]
    dims: tuple[float, ...]

    @property
    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.dims))
        if self.kind == "cylinder":
            return float(np.pi * self.dims[0] ** 2 * self.dims[1])
        return float(4.0 / 3.0 * np.pi * self.dims[0] ** 3)

    def inertia_about_center(self, mass: float) -> np.ndarray:
        if self.kind == "box":
            x, y, z = self.dims
            return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])
        if self.kind == "cylinder":
            r, h = self.dims
            side = mass * (3 * r * r + h * h) / 12.0
            return np.diag([side, side, mass * r * r / 2.0])
        return np.eye(3) * 0.4 * mass * self.dims[0] ** 2


def link_inertia(mass: float, com: tuple[float, float, float], shapes: list[Shape]) -> np.ndarray:
    """The inertia tensor about the link's centre of mass: its mass spread over its shapes by volume, each a
    uniform solid, moved to the centre of mass by the parallel-axis theorem (a servo's case where it has none)."""
    if mass <= 0.0:
        return np.zeros((3, 3))
    solids = shapes or [Shape("", "box", com, SERVO_CASE_M)]
    total = sum(s.volume for s in solids)
    inertia = np.zeros((3, 3))
    for s in solids:
        m = mass * s.volume / total
        d = np.asarray(s.center) - np.asarray(com)
        inertia += s.inertia_about_center(m) + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return inertia


@dataclass
class Link:
    name: str
    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shapes: list[Shape] = field(default_factory=list)


@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 4.8
    effort: float = 4.1


def capsule_z(z0: float, z1: float, radius: float) -> Shape:
    """A cylinder along the link's z axis between z0 and z1 (read as a capsule)."""
    mid, length = 0.5 * (z0 + z1), abs(z1 - z0)
    return Shape(f'<collision><origin xyz="0 0 {mid:.4f}" rpy="0 0 0"/>'
                 f'<geometry><cylinder radius="{radius:.4f}" length="{length:.4f}"/></geometry></collision>',
                 "cylinder", (0.0, 0.0, mid), (radius, length))


def box(center: tuple[float, float, float], size: tuple[float, float, float]) -> Shape:
    return Shape(f'<collision><origin xyz="{center[0]:.4f} {center[1]:.4f} {center[2]:.4f}" rpy="0 0 0"/>'
                 f'<geometry><box size="{size[0]:.4f} {size[1]:.4f} {size[2]:.4f}"/></geometry></collision>',
                 "box", center, size)


def sphere(center: tuple[float, float, float], radius: float) -> Shape:
    return Shape(f'<collision><origin xyz="{center[0]:.4f} {center[1]:.4f} {center[2]:.4f}" rpy="0 0 0"/>'
                 f'<geometry><sphere radius="{radius:.4f}"/></geometry></collision>', "sphere", center, (radius,))


class Builder:
    def __init__(self, name: str) -> None:
        self.name = name
        self.links: list[Link] = []
        self.joints: list[Joint] = []

    def link(self, name: str, mass: float, com=(0.0, 0.0, 0.0), shapes=()) -> str:
        self.links.append(Link(name, mass, com, list(shapes)))
        return name

    def joint(self, *args, **kwargs) -> None:
        self.joints.append(Joint(*args, **kwargs))

    def urdf(self, comment: str) -> str:
        out = ['<?xml version="1.0"?>', f"<!-- {comment} -->", f'<robot name="{self.name}">']
        for lk in self.links:
            out.append(f'  <link name="{lk.name}">')
            i = link_inertia(lk.mass, lk.com, lk.shapes)
            out.append(f'    <inertial><origin xyz="{lk.com[0]:.4f} {lk.com[1]:.4f} {lk.com[2]:.4f}"/>'
                       f'<mass value="{lk.mass:.4f}"/>'
                       f'<inertia ixx="{i[0, 0]:.4e}" ixy="{i[0, 1]:.4e}" ixz="{i[0, 2]:.4e}" iyy="{i[1, 1]:.4e}" '
                       f'iyz="{i[1, 2]:.4e}" izz="{i[2, 2]:.4e}"/></inertial>')
            for s in lk.shapes:
                out.append(f"    {s.xml}")
            out.append("  </link>")
        for j in self.joints:
            out.append(f'  <joint name="{j.name}" type="{j.type}">')
            out.append(f'    <parent link="{j.parent}"/><child link="{j.child}"/>')
            out.append(f'    <origin xyz="{j.xyz[0]:.4f} {j.xyz[1]:.4f} {j.xyz[2]:.4f}" rpy="0 0 0"/>')
            if j.type != "fixed":
                out.append(f'    <axis xyz="{j.axis[0]:g} {j.axis[1]:g} {j.axis[2]:g}"/>')
                out.append(f'    <limit lower="{j.lower:.4f}" upper="{j.upper:.4f}" velocity="{j.velocity:g}" effort="{j.effort:g}"/>')
            out.append("  </joint>")
        out.append("</robot>")
        return "\n".join(out) + "\n"


@dataclass
class Dims:
    shoulder_xyz: tuple[float, float, float]  # left shoulder pitch axis in the torso frame
    roll_offset_y: float
    upper_arm_m: float
    forearm_m: float
    hand_m: float
    arm_radius: float
    neck_z: float
    tilt_z: float
    head_radius: float
    torso_box: tuple[tuple[float, float, float], tuple[float, float, float]]
    hip_y: float
    hip_yaw_z: float
    hip_roll_z: float
    thigh_m: float
    shin_m: float
    ankle_to_sole_m: float


BW = Dims(shoulder_xyz=(0.0, 0.065, 0.110), roll_offset_y=0.015, upper_arm_m=0.090, forearm_m=0.085,
          hand_m=0.040, arm_radius=0.016, neck_z=0.120, tilt_z=0.015, head_radius=0.040,
          torso_box=((0.0, 0.0, 0.050), (0.090, 0.100, 0.160)), hip_y=0.037, hip_yaw_z=-0.030,
          hip_roll_z=-0.030, thigh_m=0.100, shin_m=0.100, ankle_to_sole_m=0.030)
OP3 = Dims(shoulder_xyz=(0.0, 0.060, 0.111), roll_offset_y=0.0285, upper_arm_m=0.090, forearm_m=0.090,
           hand_m=0.040, arm_radius=0.017, neck_z=0.1365, tilt_z=0.0285, head_radius=0.050,
           torso_box=((0.0, 0.0, 0.050), (0.090, 0.110, 0.170)), hip_y=0.035, hip_yaw_z=0.0,
           hip_roll_z=-0.0285, thigh_m=0.110, shin_m=0.110, ankle_to_sole_m=0.0305)

ARM_LIMITS = {"sho_pitch": (-0.9, 3.1), "sho_roll": (-0.25, 2.8), "sho_yaw": (-1.6, 1.6), "el": (0.0, 2.5)}
LEG_LIMITS = {"hip_yaw": (-0.8, 0.8), "hip_roll": (-0.4, 0.8), "hip_pitch": (-1.0, 1.8), "knee": (0.0, 2.4),
              "ank_pitch": (-1.2, 1.2), "ank_roll": (-0.6, 0.6)}
HEAD_LIMITS = {"head_pan": (-1.6, 1.6), "head_tilt": (-0.6, 1.0)}


def add_torso_and_head(b: Builder, d: Dims, torso: str) -> None:
    b.link(torso, 1.1, (0.0, 0.0, 0.05), [box(*d.torso_box)])
    b.link("neck", 0.05)
    b.joint("head_pan", "revolute", torso, "neck", (0.0, 0.0, d.neck_z), (0, 0, 1), *HEAD_LIMITS["head_pan"])
    b.link("head", 0.25, (0.0, 0.0, 0.035), [sphere((0.0, 0.0, 0.035), d.head_radius)])
    b.joint("head_tilt", "revolute", "neck", "head", (0.0, 0.0, d.tilt_z), (0, 1, 0), *HEAD_LIMITS["head_tilt"])
    b.link("camera", 0.0)
    b.joint("camera_fixed", "fixed", "head", "camera", (0.03, 0.0, 0.035))


def add_arm(b: Builder, d: Dims, torso: str, side: str, with_yaw: bool) -> list[str]:
    s = 1.0 if side == "l" else -1.0
    x, y, z = d.shoulder_xyz
    joints = []
    b.link(f"{side}_shoulder", 0.03)
    b.joint(f"{side}_sho_pitch", "revolute", torso, f"{side}_shoulder", (x, s * y, z), (0, -1, 0), *ARM_LIMITS["sho_pitch"])
    joints.append(f"{side}_sho_pitch")
    yaw_drop = 0.02 if with_yaw else 0.0
    b.link(f"{side}_upper_arm_root", 0.03)
    b.joint(f"{side}_sho_roll", "revolute", f"{side}_shoulder", f"{side}_upper_arm_root", (0.0, s * d.roll_offset_y, 0.0),
            (s, 0, 0), *ARM_LIMITS["sho_roll"])
    joints.append(f"{side}_sho_roll")
    upper_len = d.upper_arm_m - yaw_drop
    upper_shape = [capsule_z(0.0, -upper_len, d.arm_radius)]
    if with_yaw:
        b.link(f"{side}_upper_arm", 0.10, (0.0, 0.0, -upper_len / 2), upper_shape)
        b.joint(f"{side}_sho_yaw", "revolute", f"{side}_upper_arm_root", f"{side}_upper_arm", (0.0, 0.0, -yaw_drop),
                (0, 0, s), *ARM_LIMITS["sho_yaw"])
        joints.append(f"{side}_sho_yaw")
        parent = f"{side}_upper_arm"
    else:
        # no yaw servo: the upper arm is the roll link itself
        b.links[-1].shapes.extend(upper_shape)
        b.links[-1].mass = 0.13
        b.links[-1].com = (0.0, 0.0, -upper_len / 2)
        parent = f"{side}_upper_arm_root"
    b.link(f"{side}_forearm", 0.08, (0.0, 0.0, -d.forearm_m / 2), [capsule_z(0.0, -d.forearm_m, d.arm_radius - 0.001)])
    b.joint(f"{side}_el", "revolute", parent, f"{side}_forearm", (0.0, 0.0, -upper_len), (0, -1, 0), *ARM_LIMITS["el"])
    joints.append(f"{side}_el")
    b.link(f"{side}_hand", 0.03, (0.0, 0.0, -d.hand_m / 2), [capsule_z(-0.005, -(d.hand_m - 0.012), d.arm_radius - 0.003)])
    b.joint(f"{side}_wrist_fixed", "fixed", f"{side}_forearm", f"{side}_hand", (0.0, 0.0, -d.forearm_m))
    b.link(f"{side}_hand_tip", 0.0)
    b.joint(f"{side}_tip_fixed", "fixed", f"{side}_hand", f"{side}_hand_tip", (0.0, 0.0, -d.hand_m))
    return joints


def add_leg(b: Builder, d: Dims, torso: str, side: str) -> list[str]:
    s = 1.0 if side == "l" else -1.0
    names = []
    b.link(f"{side}_hip_yaw_link", 0.03)
    b.joint(f"{side}_hip_yaw", "revolute", torso, f"{side}_hip_yaw_link", (0.0, s * d.hip_y, d.hip_yaw_z), (0, 0, 1),
            *LEG_LIMITS["hip_yaw"])
    b.link(f"{side}_hip_roll_link", 0.08)
    b.joint(f"{side}_hip_roll", "revolute", f"{side}_hip_yaw_link", f"{side}_hip_roll_link", (0.0, 0.0, d.hip_roll_z),
            (s, 0, 0), *LEG_LIMITS["hip_roll"])
    b.link(f"{side}_thigh", 0.18, (0.0, 0.0, -d.thigh_m / 2), [capsule_z(-0.012, -d.thigh_m + 0.012, 0.020)])
    b.joint(f"{side}_hip_pitch", "revolute", f"{side}_hip_roll_link", f"{side}_thigh", (0.0, 0.0, 0.0), (0, -1, 0),
            *LEG_LIMITS["hip_pitch"])
    b.link(f"{side}_shin", 0.15, (0.0, 0.0, -d.shin_m / 2), [capsule_z(-0.012, -d.shin_m + 0.012, 0.019)])
    b.joint(f"{side}_knee", "revolute", f"{side}_thigh", f"{side}_shin", (0.0, 0.0, -d.thigh_m), (0, 1, 0),
            *LEG_LIMITS["knee"])
    b.link(f"{side}_ankle", 0.03)
    b.joint(f"{side}_ank_pitch", "revolute", f"{side}_shin", f"{side}_ankle", (0.0, 0.0, -d.shin_m), (0, -1, 0),
            *LEG_LIMITS["ank_pitch"])
    h = d.ankle_to_sole_m
    b.link(f"{side}_foot", 0.12, (0.01, 0.0, -h / 2), [box((0.01, 0.0, -h + 0.008), (0.11, 0.065, 0.016))])
    b.joint(f"{side}_ank_roll", "revolute", f"{side}_ankle", f"{side}_foot", (0.0, 0.0, 0.0), (s, 0, 0),
            *LEG_LIMITS["ank_roll"])
    b.link(f"{side}_sole", 0.0)
    b.joint(f"{side}_sole_fixed", "fixed", f"{side}_foot", f"{side}_sole", (0.0, 0.0, -h))
    for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ank_pitch", "ank_roll"):
        names.append(f"{side}_{j}")
    return names


def servo_block(joint: str, sid: int, model: str, lower: float, upper: float) -> str:
    """One servo: limits just inside the URDF's, the velocity bound from the servo's speed-torque line (see
    blendwalk/limits.py), and no acceleration limit (the firmware's profile is off)."""
    from blendwalk.limits import DUTY_SHARE, velocity_limit_source
    from sim.motors import motor_spec

    margin = 0.02  # servo limits sit just inside the URDF's, except at 0: the rest pose (elbow, knee) is there
    lo = lower if lower == 0.0 else lower + margin
    hi = upper if upper == 0.0 else upper - margin
    vel = DUTY_SHARE * motor_spec(model).no_load_speed_rad_s
    return (f"[servos.{joint}]\nid = {sid}\nmodel = \"{model}\"\nzero_offset_ticks = 0\ndirection = 1\n"
            f"min_position_rad = {lo:.3f}\nmax_position_rad = {hi:.3f}\n"
            f"max_velocity_rad_s = {vel:.3f}  # {velocity_limit_source(model)}\n"
            f"# no max_acceleration_rad_s2: the firmware's profile is off, the torque left over bounds acceleration\n")


def robot_toml(name: str, urdf: str, description: str, arms: dict[str, list[str]], legs: dict[str, list[str]] | None,
               base_height: float, ids: dict[str, int], model: str, baud: int, limits: dict[str, tuple[float, float]],
               step_limits: bool) -> str:
    out = [f"# {description}", "# Generated by configs/robots/make_robots.py; edit that and re-run.", "",
           "[robot]", f'name = "{name}"', f'urdf = "{urdf}"', f"base_height_m = {base_height:.4f}",
           f"legged = {'true' if legs else 'false'}", ""]
    for side, joints in arms.items():
        s = side[0]
        out += [f"[robot.arms.{side}]", "joints = [" + ", ".join(f'"{j}"' for j in joints) + "]",
                f'end_effector = "{s}_hand_tip"', ""]
    out += ["[robot.head]", 'pan = "head_pan"', 'tilt = "head_tilt"', 'camera = "camera"', ""]
    if legs:
        for side, joints in legs.items():
            s = side[0]
            out += [f"[robot.legs.{side}]", "joints = [" + ", ".join(f'"{j}"' for j in joints) + "]",
                    f'sole = "{s}_sole"', ""]
    if step_limits:
        out += ["[robot.steps]", "max_length_m = 0.08", "max_width_m = 0.12", "min_width_m = 0.07",
                "max_turn_rad = 0.35", "period_s = 0.7", "double_support_ratio = 0.2", "foot_lift_m = 0.03", ""]
    out += ["[bus]", 'port = "/dev/ttyUSB0"', f"baud_rate = {baud}", "protocol = 2.0",
            # a standing robot falls when its torque is released: it holds, at the end and on a fault;
            # one on a stand may let go
            f'on_exit = "{"hold" if legs else "release"}"   # torque after a completed motion: "release" or "hold"',
            f'on_fault = "{"hold" if legs else "release"}"  # torque on Ctrl-C or a fault mid-motion: "release" or "hold"',
            ""]
    for joint, sid in ids.items():
        lo, hi = limits[joint]
        out.append(servo_block(joint, sid, model, lo, hi))
    return "\n".join(out)


def limits_of(b: Builder) -> dict[str, tuple[float, float]]:
    return {j.name: (j.lower, j.upper) for j in b.joints if j.type != "fixed"}


def humanoid(name: str, d: Dims, with_yaw: bool) -> tuple[Builder, dict[str, list[str]], dict[str, list[str]]]:
    b = Builder(name)
    add_torso_and_head(b, d, "torso")
    arms = {"left": add_arm(b, d, "torso", "l", with_yaw), "right": add_arm(b, d, "torso", "r", with_yaw)}
    legs = {"left": add_leg(b, d, "torso", "l"), "right": add_leg(b, d, "torso", "r")}
    return b, arms, legs


def main() -> None:
    # 1. bw_humanoid: OP3-class, 4-DOF arms (redundant elbow), 22 XM430-W350.
    b, arms, legs = humanoid("bw_humanoid", BW, with_yaw=True)
    base_h = -BW.hip_yaw_z - BW.hip_roll_z + BW.thigh_m + BW.shin_m + BW.ankle_to_sole_m
    (HERE / "bw_humanoid.urdf").write_text(b.urdf("blendwalk default humanoid, about 0.49 m tall; generated by make_robots.py"))
    order = ["r_sho_pitch", "l_sho_pitch", "r_sho_roll", "l_sho_roll", "r_sho_yaw", "l_sho_yaw", "r_el", "l_el",
             "r_hip_yaw", "l_hip_yaw", "r_hip_roll", "l_hip_roll", "r_hip_pitch", "l_hip_pitch", "r_knee", "l_knee",
             "r_ank_pitch", "l_ank_pitch", "r_ank_roll", "l_ank_roll", "head_pan", "head_tilt"]
    ids = {j: i + 1 for i, j in enumerate(order)}
    (HERE / "bw_humanoid.toml").write_text(robot_toml(
        "bw_humanoid", "bw_humanoid.urdf", "blendwalk default humanoid: 22 XM430-W350, 4-DOF arms, 6-DOF legs, 2-DOF neck.",
        arms, legs, base_h, ids, "XM430-W350", 1_000_000, limits_of(b), True))

    # 2. bw_upper: the same upper body on a fixed stand (no legs), XL430-W250.
    u = Builder("bw_upper")
    stand_h = 0.30
    u.link("stand", 2.0, (0.0, 0.0, stand_h / 2), [box((0.0, 0.0, stand_h / 2 - 0.04), (0.05, 0.05, stand_h - 0.08))])
    add_torso_and_head(u, BW, "torso")
    u.joint("stand_fixed", "fixed", "stand", "torso", (0.0, 0.0, stand_h))
    uarms = {"left": add_arm(u, BW, "torso", "l", True), "right": add_arm(u, BW, "torso", "r", True)}
    (HERE / "bw_upper.urdf").write_text(u.urdf("blendwalk upper body on a fixed stand; generated by make_robots.py"))
    uorder = ["r_sho_pitch", "l_sho_pitch", "r_sho_roll", "l_sho_roll", "r_sho_yaw", "l_sho_yaw", "r_el", "l_el",
              "head_pan", "head_tilt"]
    (HERE / "bw_upper.toml").write_text(robot_toml(
        "bw_upper", "bw_upper.urdf", "blendwalk upper body (two 4-DOF arms + neck) on a fixed stand, 10 XL430-W250.",
        uarms, None, 0.0, {j: i + 1 for i, j in enumerate(uorder)}, "XL430-W250", 1_000_000, limits_of(u), False))

    # 3. op3: the ROBOTIS OP3 layout, 20 XM430-W350, 3-DOF arms, its published IDs.
    o, oarms, olegs = humanoid("op3", OP3, with_yaw=False)
    o_base = -OP3.hip_yaw_z - OP3.hip_roll_z + OP3.thigh_m + OP3.shin_m + OP3.ankle_to_sole_m
    (HERE / "op3.urdf").write_text(o.urdf("ROBOTIS OP3 layout (approximate published dimensions); generated by make_robots.py"))
    oorder = ["r_sho_pitch", "l_sho_pitch", "r_sho_roll", "l_sho_roll", "r_el", "l_el", "r_hip_yaw", "l_hip_yaw",
              "r_hip_roll", "l_hip_roll", "r_hip_pitch", "l_hip_pitch", "r_knee", "l_knee", "r_ank_pitch",
              "l_ank_pitch", "r_ank_roll", "l_ank_roll", "head_pan", "head_tilt"]
    (HERE / "op3.toml").write_text(robot_toml(
        "op3", "op3.urdf", "ROBOTIS OP3 layout: 20 XM430-W350 with the OP3 IDs (1-20), 3-DOF arms.",
        oarms, olegs, o_base, {j: i + 1 for i, j in enumerate(oorder)}, "XM430-W350", 2_000_000, limits_of(o), True))


if __name__ == "__main__":
    main()
