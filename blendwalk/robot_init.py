"""``blendwalk robot init``: a robot TOML and its servo map from a maker's URDF (or xacro).

What it does, in order:

1. **Expands xacro** with PyPI's ``xacro``. ``$(find NAME)`` is resolved from ``--package-dir NAME=DIR`` or from
   the ``package.xml`` found above the file (PyPI's xacro resolves it only through ROS 2's ament index): the
   package's xacro files are read from a temporary copy in which ``$(find NAME)`` is the copy's folder.
2. **Resolves mesh paths** (``package://NAME/...``, ``file://``, relative to the URDF) and writes a URDF that
   refers to them relative to the output folder. A collision mesh that is missing becomes a box with the link's
   mass and inertia (a uniform solid box has the same principal moments), and says so; a missing visual is left
   out.
3. **Proposes the robot's parts** from the kinematic tree and the joint names: the torso is the link the limbs
   branch from; a 6-joint chain that ends below it is a leg, a 2-joint chain above it with yaw and pitch axes the
   head, the others arms; left and right by name (``l_``, ``left``) or by side. It adds the links the planner
   needs where the URDF has none: a hand tip at the far end of each arm's last link, a sole under each foot and a
   camera on the head. What it could not decide is listed with the choices.
4. **Chooses a home posture** (the calibration's reference posture too): legs straight, arms hanging down. A
   maker's zero often holds the arms out; the arm joints are then set so the arm points down with 1 cm of
   clearance to the body.
5. **Writes the servo map**: one servo per movable joint, IDs from ``--ids FILE`` (``joint = id``), from the bus
   (IDs in ascending order to the joints in the URDF's order, the model each servo reports), or 1..N; position
   limits from the URDF within the servo's range, the velocity limit from the servo's no-load speed
   (:func:`blendwalk.limits.velocity_limit_source`), zero offsets 0 and directions +1 until ``blendwalk
   calibrate`` measures them.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import planner
from planner.collision import read_mesh
from planner.model.config_fields import read_utf8
from planner.model.urdf import UrdfJoint

from .errors import UserError
from .limits import DUTY_SHARE, velocity_limit_source

__all__ = ["RobotInit", "find_packages", "expand_xacro", "init_robot"]

PACKAGE_PREFIX = "package://"
XACRO_TEXT_SUFFIXES = (".xacro", ".urdf", ".xml", ".gazebo", ".transmission", ".yaml")
FIND_RE = re.compile(r"\$\(find\s+([A-Za-z0-9_\-]+)\)")
LIMIT_MARGIN_RAD = 0.02  # servo limits sit just inside the URDF's (except at 0, the home of a knee or elbow)
HOME_CLEARANCE_M = 0.01  # an arm at home keeps this far from the body
HOME_GRID_STEP_RAD = math.radians(5.0)
HOME_DOWN_TOLERANCE_DEG = 5.0  # this close to straight down is down
HOME_TURN_COST = 0.1  # degrees of "not straight down" worth a degree less of joint turn (no arm twisted over)
PACKAGE_SEARCH_DEPTH = 4  # folders above the URDF searched for its package.xml
LEG_WORDS = ("hip", "knee", "ank", "leg", "foot", "thigh", "shin", "tibia", "femur", "sole")
ARM_WORDS = ("sho", "elbow", "_el", "arm", "wrist", "hand", "forearm", "clav")
HEAD_WORDS = ("head", "neck", "pan", "tilt", "cam", "gaze")
LEFT_RE = re.compile(r"(^|[_\W])(l|left)([_\W]|$)|^left|left$|^l(?=[A-Z_])", re.IGNORECASE)
RIGHT_RE = re.compile(r"(^|[_\W])(r|right)([_\W]|$)|^right|right$|^r(?=[A-Z_])", re.IGNORECASE)


@dataclass(frozen=True)
class RobotInit:
    """What ``robot init`` wrote and decided."""

    robot_toml: Path
    urdf: Path
    decided: tuple[str, ...]  # one line per proposal
    undecided: tuple[str, ...]  # what the user must settle, with the choices


# -- packages and xacro -----------------------------------------------------------------------------------------
def _package_name(package_xml: Path) -> str | None:
    try:
        name = ET.parse(package_xml).getroot().findtext("name")
    except (ET.ParseError, OSError):
        return None
    return name.strip() if name else None


def find_packages(start: Path, given: Mapping[str, Path] | None = None) -> dict[str, Path]:
    """ROS package folders by name: ``given`` first, then the ``package.xml`` in a folder above ``start``."""
    out = {name: Path(d).resolve() for name, d in (given or {}).items()}
    here = start.resolve().parent
    for _ in range(PACKAGE_SEARCH_DEPTH):
        xml = here / "package.xml"
        if xml.is_file():
            name = _package_name(xml)
            if name and name not in out:
                out[name] = here
            break
        if here.parent == here:
            break
        here = here.parent
    for name, d in out.items():
        if not d.is_dir():
            raise UserError(f"--package-dir {name}={d}: no such folder")
    return out


def expand_xacro(path: Path, packages: Mapping[str, Path]) -> str:
    """The URDF text of a xacro file, ``$(find NAME)`` resolved from ``packages``."""
    try:
        import xacro
    except ImportError as exc:  # a dependency in pyproject; say what to do if it is not installed
        raise UserError(f"{path}: reading xacro needs PyPI's xacro ({exc}); pip install xacro") from None
    text = read_utf8(path, "an existing xacro file")
    wanted = set(FIND_RE.findall(text))
    with tempfile.TemporaryDirectory(prefix="blendwalk-xacro-") as tmp:
        copies: dict[str, Path] = {}
        pending = list(wanted)
        while pending:  # the packages the included files find, too
            name = pending.pop()
            if name in copies:
                continue
            if name not in packages:
                raise UserError(f"{path}: xacro finds package {name!r}, which is not known; give --package-dir "
                                f"{name}=DIR (known: {', '.join(packages) or 'none'})")
            copies[name] = Path(tmp) / name
            for src in packages[name].rglob("*"):
                if src.is_file() and src.suffix.lower() in XACRO_TEXT_SUFFIXES:
                    body = src.read_text(encoding="utf-8", errors="replace")
                    pending += [n for n in FIND_RE.findall(body) if n not in copies]
        for name, dst in copies.items():
            for src in packages[name].rglob("*"):
                if src.is_file() and src.suffix.lower() in XACRO_TEXT_SUFFIXES:
                    out = dst / src.relative_to(packages[name])
                    out.parent.mkdir(parents=True, exist_ok=True)
                    body = src.read_text(encoding="utf-8", errors="replace")
                    out.write_text(FIND_RE.sub(lambda m: str(copies.get(m.group(1), m.group(0))), body),
                                   encoding="utf-8")
        top = path.resolve()
        owner = next((n for n, d in packages.items() if n in copies and top.is_relative_to(d)), None)
        if owner is not None:
            top = copies[owner] / top.relative_to(packages[owner])
        else:
            top = Path(tmp) / "top" / path.name
            top.parent.mkdir(parents=True)
            top.write_text(FIND_RE.sub(lambda m: str(copies[m.group(1)]), text), encoding="utf-8")
        try:
            doc = xacro.process_file(str(top))
        except Exception as exc:  # xacro raises its own and any Python error of the macros: one line naming it
            raise UserError(f"{path}: xacro could not expand it: {type(exc).__name__}: {exc}") from None
        urdf = doc.toprettyxml(indent="  ")
        for name, d in copies.items():  # paths into the temporary copies point at the real package again
            urdf = urdf.replace(str(d), str(packages[name]))
    return str(urdf)


def _resolve_mesh(filename: str, urdf_dir: Path, packages: Mapping[str, Path], where: str) -> Path:
    if filename.startswith(PACKAGE_PREFIX):
        name, _, rest = filename[len(PACKAGE_PREFIX):].partition("/")
        if name not in packages:
            raise UserError(f"{where}: mesh {filename!r} is in package {name!r}, which is not known; give "
                            f"--package-dir {name}=DIR (known: {', '.join(packages) or 'none'})")
        return packages[name] / rest
    rel = filename.removeprefix("file://")
    return Path(rel) if Path(rel).is_absolute() else urdf_dir / rel


# -- geometry helpers -------------------------------------------------------------------------------------------
def _box_from_inertia(link: ET.Element) -> tuple[np.ndarray, np.ndarray] | None:
    """(origin xyz, size xyz) of the uniform box with the link's mass and principal moments; None without one."""
    inertial = link.find("inertial")
    if inertial is None or inertial.find("mass") is None or inertial.find("inertia") is None:
        return None
    mass = float(inertial.find("mass").get("value", "0"))  # type: ignore[union-attr]
    inertia = inertial.find("inertia")
    assert inertia is not None
    ixx, iyy, izz = (float(inertia.get(k, "0")) for k in ("ixx", "iyy", "izz"))
    if mass <= 0:
        return None
    sq = 6.0 / mass * np.array([iyy + izz - ixx, ixx + izz - iyy, ixx + iyy - izz])
    if np.any(sq <= 0):
        return None
    origin = inertial.find("origin")
    xyz = np.array([float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
    return xyz, np.sqrt(sq)


def _shape_points(link: ET.Element, urdf_dir: Path, packages: Mapping[str, Path]) -> np.ndarray:
    """Points of the link's collision shapes in the link's frame (mesh vertices, box corners), (n, 3)."""
    pts = []
    for col in link.findall("collision"):
        o = col.find("origin")
        xyz = np.array([float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
        rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
        R = planner.rpy_to_matrix(np.array(rpy))
        geom = col.find("geometry")
        if geom is None:
            continue
        mesh, box = geom.find("mesh"), geom.find("box")
        local = None
        if mesh is not None:
            scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
            path = _resolve_mesh(mesh.get("filename", ""), urdf_dir, packages, "")
            if path.is_file():
                local = read_mesh(path)[0] * scale
        elif box is not None:
            size = np.array([float(v) for v in box.get("size", "0 0 0").split()])
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
            local = corners * size / 2.0
        if local is not None and len(local):
            pts.append(local @ R.T + xyz)
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray, samples: int = 9) -> float:
    """Distance between two segments, sampled (good to a few millimetres for capsule clearances)."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    a = p0 + t * (p1 - p0)
    b = q0 + t * (q1 - q0)
    return float(np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)))


# -- the parts --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Limb:
    joints: tuple[str, ...]
    last_link: str
    end_in_root_m: np.ndarray  # the last link's origin at zero


def _side(names: str, y_m: float) -> str:
    if LEFT_RE.search(names) and not RIGHT_RE.search(names):
        return "left"
    if RIGHT_RE.search(names) and not LEFT_RE.search(names):
        return "right"
    return "left" if y_m > 0 else "right"


def _score(names: str, words: tuple[str, ...]) -> int:
    low = names.lower()
    return sum(low.count(w) for w in words)


def _limbs(model: planner.UrdfModel, tree: planner.KinematicTree) -> tuple[str, list[_Limb]]:
    """The torso (the link the most movable chains branch from) and the chain of each branch."""
    by_parent: dict[str, list[UrdfJoint]] = {}
    for j in model.joints:
        by_parent.setdefault(j.parent, []).append(j)

    def movable_below(link: str) -> int:
        return sum((j.type != "fixed") + movable_below(j.child) for j in by_parent.get(link, []))

    def chain(joint: UrdfJoint) -> tuple[list[str], str]:
        names = [joint.name] if joint.type != "fixed" else []
        link = joint.child
        while True:
            nxt = sorted(by_parent.get(link, []), key=lambda j: -movable_below(j.child) - (j.type != "fixed"))
            if not nxt or movable_below(link) == 0:
                return names, link
            joint = nxt[0]
            if joint.type != "fixed":
                names.append(joint.name)
            link = joint.child

    def branches(link: str) -> int:
        return sum(1 for j in by_parent.get(link, []) if (j.type != "fixed") or movable_below(j.child))

    torso = max(tree.link_names, key=lambda n: (branches(n), -tree.link_names.index(n)))
    poses = tree.fk(np.zeros(tree.n_q))
    limbs = []
    for j in by_parent.get(torso, []):
        names, _ = chain(j)
        if not names:
            continue
        last = model.joints[[x.name for x in model.joints].index(names[-1])].child
        limbs.append(_Limb(tuple(names), last, poses[tree.link_index(last), :3, 3].copy()))
    return torso, limbs


def _axis_in_root(tree: planner.KinematicTree, joint: str, poses: np.ndarray) -> np.ndarray:
    k = tree.tree_joint_names.index(joint)
    return poses[k + 1, :3, :3] @ tree.axis[k]


def _classify(tree: planner.KinematicTree, torso: str, limbs: list[_Limb]) -> tuple[
        dict[str, _Limb], dict[str, _Limb], _Limb | None, list[str]]:
    poses = tree.fk(np.zeros(tree.n_q))
    torso_z = poses[tree.link_index(torso), 2, 3]
    undecided: list[str] = []
    legs, arms, heads = [], [], []
    for limb in limbs:
        names = " ".join(limb.joints) + " " + limb.last_link
        below = limb.end_in_root_m[2] < torso_z
        axes = [_axis_in_root(tree, j, poses) for j in limb.joints]
        yaw_pitch = len(axes) == 2 and abs(axes[0][2]) > 0.9 and abs(axes[1][1]) > 0.9
        if len(limb.joints) == 6 and (below or _score(names, LEG_WORDS) > _score(names, ARM_WORDS)):
            legs.append(limb)
        elif yaw_pitch and (_score(names, HEAD_WORDS) > 0 or abs(limb.end_in_root_m[1]) < 0.01):
            heads.append(limb)
        elif len(limb.joints) >= 2:
            arms.append(limb)
        else:
            undecided.append(f"chain {', '.join(limb.joints)} (ending at {limb.last_link}) is neither an arm, a leg "
                             "nor the head: left out")

    def sided(group: list[_Limb], kind: str) -> dict[str, _Limb]:
        out: dict[str, _Limb] = {}
        for limb in group:
            side = _side(" ".join(limb.joints), float(limb.end_in_root_m[1]))
            if side in out:
                undecided.append(f"two {kind}s on the {side}: {', '.join(out[side].joints)} and "
                                 f"{', '.join(limb.joints)}; the first kept (edit [robot.{kind}s.{side}] to choose)")
                continue
            out[side] = limb
        return out

    if len(heads) > 1:
        undecided.append("several head chains: " + "; ".join(", ".join(h.joints) for h in heads) + "; the first kept")
    if legs and len(legs) != 2:
        undecided.append(f"{len(legs)} leg chains found, a legged robot needs 2: the robot is written as upper-body "
                         "only")
        arms += [leg for leg in legs if len(leg.joints) >= 2]
        legs = []
    return sided(arms, "arm"), sided(legs, "leg"), (heads[0] if heads else None), undecided


def _add_fixed_link(root: ET.Element, parent: str, name: str, xyz: np.ndarray) -> None:
    link = ET.SubElement(root, "link", {"name": name})
    link.text = None
    joint = ET.SubElement(root, "joint", {"name": f"{name}_fixed", "type": "fixed"})
    ET.SubElement(joint, "origin", {"xyz": " ".join(f"{v:.5f}" for v in xyz), "rpy": "0 0 0"})
    ET.SubElement(joint, "parent", {"link": parent})
    ET.SubElement(joint, "child", {"link": name})


def _fixed_child_named(model: planner.UrdfModel, link: str, words: tuple[str, ...]) -> str | None:
    for j in model.joints:
        if j.parent == link and j.type == "fixed" and any(w in j.child.lower() for w in words):
            return j.child
    return None


# -- home posture -----------------------------------------------------------------------------------------------
def _arm_links(tree: planner.KinematicTree, first_joint: str) -> set[int]:
    start = tree.tree_joint_names.index(first_joint) + 1
    return {k for k in range(len(tree.link_names)) if _is_below(tree, k, start)}


def _is_below(tree: planner.KinematicTree, link: int, ancestor: int) -> bool:
    while link >= 0:
        if link == ancestor:
            return True
        link = tree.parent_of_link(link) if link > 0 else -1
    return False


def _grid(lower: float, upper: float) -> np.ndarray:
    """Angles from 0 outward in both directions every ``HOME_GRID_STEP_RAD``, within the limits (a turn at most)."""
    up = np.arange(0.0, min(upper, math.pi) + 1e-9, HOME_GRID_STEP_RAD)
    down = -np.arange(HOME_GRID_STEP_RAD, min(-lower, math.pi) + 1e-9, HOME_GRID_STEP_RAD)
    g = np.concatenate([up, down])
    return g[(g >= lower) & (g <= upper)] if len(g[(g >= lower) & (g <= upper)]) else np.array([np.clip(0.0, lower, upper)])


def _home_posture(robot: planner.Robot) -> tuple[dict[str, float], list[str]]:
    """Arm joint angles that hang each arm down, clear of the body; the rest of the robot at zero."""
    tree = robot.tree
    caps = robot.capsules
    home: dict[str, float] = {}
    notes = []
    for arm in robot.arms.values():
        i0, i1 = arm.q_indices[0], arm.q_indices[1]
        g0, g1 = _grid(tree.lower[i0], tree.upper[i0]), _grid(tree.lower[i1], tree.upper[i1])
        a0, a1 = np.meshgrid(g0, g1, indexing="ij")
        Q = np.tile(np.clip(np.zeros(tree.n_q), tree.lower, tree.upper), (a0.size, 1))
        Q[:, i0], Q[:, i1] = a0.ravel(), a1.ravel()
        poses = tree.fk_batch(Q)
        shoulder = poses[:, robot.shoulder_centre_link(arm.name), :3, 3]
        tip = poses[:, arm.end_effector_link, :3, 3]
        d = tip - shoulder
        down = np.degrees(np.arccos(np.clip(-d[:, 2] / np.maximum(np.linalg.norm(d, axis=1), 1e-9), -1, 1)))
        turn_deg = np.degrees(np.abs(Q[:, i0]) + np.abs(Q[:, i1]))
        cost = np.maximum(down, HOME_DOWN_TOLERANCE_DEG) + HOME_TURN_COST * turn_deg
        arm_links = _arm_links(tree, arm.joint_names[0])
        mine = [k for k in range(len(caps)) if int(caps.link[k]) in arm_links]
        others = [k for k in range(len(caps))  # the link the arm hangs from keeps its distance whatever the arm does
                  if int(caps.link[k]) not in arm_links and int(caps.link[k]) != arm.shoulder_link]
        chosen = None
        for n in np.argsort(cost)[:400]:
            a, b = caps.world_segments(poses[n])
            clear = min((_segment_distance(a[i], b[i], a[j], b[j]) - caps.radius_m[i] - caps.radius_m[j]
                         for i in mine for j in others), default=math.inf)
            if clear >= HOME_CLEARANCE_M:
                chosen = n
                break
        if chosen is None:
            notes.append(f"arm {arm.name}: no posture with the arm down and {HOME_CLEARANCE_M * 100:.0f} cm clear of "
                         "the body; home is the URDF's zero (edit [robot.home_posture])")
            continue
        home[tree.joint_names[i0]] = float(Q[chosen, i0])
        home[tree.joint_names[i1]] = float(Q[chosen, i1])
        notes.append(f"arm {arm.name} at home: {arm.joint_names[0]} {math.degrees(Q[chosen, i0]):.0f} deg, "
                     f"{arm.joint_names[1]} {math.degrees(Q[chosen, i1]):.0f} deg (hanging {down[chosen]:.0f} deg "
                     "from straight down)")
    return {k: v for k, v in home.items() if abs(v) > 1e-9}, notes


# -- writing ----------------------------------------------------------------------------------------------------
def _toml_list(names: tuple[str, ...] | list[str]) -> str:
    return "[" + ", ".join(f'"{n}"' for n in names) + "]"


def _servo_block(joint: str, sid: int, model: str, lower: float, upper: float, urdf_velocity: float) -> str:
    import retarget
    import sim

    m = retarget.servo_model(model)
    half = m.rad_per_tick * min(m.center_tick, m.max_tick - m.center_tick)  # the servo's own range about its centre
    lo = max(lower, -half) if np.isfinite(lower) else -half
    hi = min(upper, half) if np.isfinite(upper) else half
    lo = lo if lo == 0.0 else lo + LIMIT_MARGIN_RAD
    hi = hi if hi == 0.0 else hi - LIMIT_MARGIN_RAD
    vel = DUTY_SHARE * sim.motor_spec(model).no_load_speed_rad_s
    source = velocity_limit_source(model)
    if np.isfinite(urdf_velocity) and urdf_velocity < vel:
        vel, source = urdf_velocity, "the URDF's velocity limit"
    return (f"[servos.{joint}]\nid = {sid}\nmodel = \"{model}\"\n"
            f"zero_offset_ticks = 0  # until blendwalk calibrate measures it\n"
            f"direction = 1          # until blendwalk calibrate measures it\n"
            f"min_position_rad = {lo:.3f}  # the URDF's limit within the servo's range, {LIMIT_MARGIN_RAD} rad inside\n"
            f"max_position_rad = {hi:.3f}\n"
            f"max_velocity_rad_s = {vel:.3f}  # {source}\n"
            "# no max_acceleration_rad_s2: the firmware's profile is off, the torque left over bounds acceleration\n")


def _robot_section(name: str, urdf: str, base_height_m: float, arms: Mapping[str, tuple[tuple[str, ...], str]],
                   head: tuple[str, str, str] | None, legs: Mapping[str, tuple[tuple[str, ...], str]],
                   steps: Mapping[str, float] | None, home: Mapping[str, float]) -> list[str]:
    out = ["[robot]", f'name = "{name}"', f'urdf = "{urdf}"', f"base_height_m = {base_height_m:.4f}",
           f"legged = {'true' if legs else 'false'}", ""]
    for side, (joints, tip) in arms.items():
        out += [f"[robot.arms.{side}]", f"joints = {_toml_list(joints)}", f'end_effector = "{tip}"', ""]
    if head is not None:
        out += ["[robot.head]", f'pan = "{head[0]}"', f'tilt = "{head[1]}"', f'camera = "{head[2]}"', ""]
    for side, (joints, sole) in legs.items():
        out += [f"[robot.legs.{side}]", f"joints = {_toml_list(joints)}", f'sole = "{sole}"', ""]
    if steps:
        out += ["[robot.steps]  # proposed from the leg length: tune them on the physics twin (blendwalk dry-run)"]
        out += [f"{k} = {v:.3f}" for k, v in steps.items()] + [""]
    if home:
        out += ["[robot.home_posture]  # rad; the rest posture, and calibrate's reference posture (arms down, legs "
                "straight)"]
        out += [f"{k} = {v:.4f}" for k, v in home.items()] + [""]
    return out


def init_robot(urdf_path: str | Path, out_dir: str | Path, *, packages: Mapping[str, Path] | None = None,
               name: str | None = None, model: str = "XM430-W350", ids: Mapping[str, int] | None = None,
               found_models: Mapping[int, str] | None = None, port: str = "/dev/ttyUSB0", baud_rate: int = 1_000_000,
               ) -> RobotInit:
    """Write ``NAME.urdf`` and ``NAME.toml`` into ``out_dir`` from a maker's URDF or xacro (see the module text).

    ``ids`` maps joint names to servo IDs; ``found_models`` are the servos found on the bus (ID -> model name).
    """
    import retarget

    src = Path(urdf_path)
    if not src.is_file():
        raise UserError(f"--urdf {src}: no such file")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pkgs = find_packages(src, packages)
    text = expand_xacro(src, pkgs) if src.suffix.lower() == ".xacro" or "xmlns:xacro" in src.read_text(
        encoding="utf-8", errors="replace")[:4096] else read_utf8(src, "an existing URDF file")
    first = planner.parse_urdf_string(text, src)  # the maker's file checked before anything is written
    robot_name = name or re.sub(r"[^A-Za-z0-9_]+", "_", first.name).strip("_") or "robot"
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:  # parse_urdf_string read it, so this is unexpected, but keep it one line
        raise UserError(f"{src}: not XML: {exc}") from None
    decided: list[str] = []
    undecided: list[str] = []
    urdf_dir = src.resolve().parent

    # meshes: resolve, rewrite relative to the output, box a missing collision mesh
    for link in root.findall("link"):
        lname = link.get("name", "")
        for kind in ("collision", "visual"):
            for elem in list(link.findall(kind)):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                fname = mesh.get("filename", "")
                path = _resolve_mesh(fname, urdf_dir, pkgs, f"{src}: link {lname!r}")
                if path.is_file():
                    mesh.set("filename", os.path.relpath(path.resolve(), out.resolve()))
                    continue
                link.remove(elem)
                if kind == "visual":
                    continue
                box = _box_from_inertia(link)
                if box is None:
                    undecided.append(f"link {lname!r}: collision mesh {fname} is missing and the link has no inertia "
                                     "to size a box from: it has no collision shape (add one to the URDF)")
                    continue
                col = ET.SubElement(link, "collision")
                ET.SubElement(col, "origin", {"xyz": " ".join(f"{v:.5f}" for v in box[0]), "rpy": "0 0 0"})
                ET.SubElement(ET.SubElement(col, "geometry"), "box", {"size": " ".join(f"{v:.4f}" for v in box[1])})
                decided.append(f"link {lname!r}: collision mesh {fname} is missing; a box of "
                               f"{' x '.join(f'{v * 100:.1f}' for v in box[1])} cm from the link's mass and inertia "
                               "stands in for it")

    model0 = planner.parse_urdf_string(ET.tostring(root, encoding="unicode"), src)
    tree = planner.KinematicTree(model0)
    poses = tree.fk(np.zeros(tree.n_q))
    torso, limbs = _limbs(model0, tree)
    arms, legs, head, notes = _classify(tree, torso, limbs)
    undecided += notes
    decided.append(f"torso: {torso}")
    links = {link.get("name", ""): link for link in root.findall("link")}

    arm_out: dict[str, tuple[tuple[str, ...], str]] = {}
    for side, limb in sorted(arms.items()):
        tip = _fixed_child_named(model0, limb.last_link, ("tip", "hand", "eef", "end"))
        if tip is None:
            pts = _shape_points(links[limb.last_link], out, pkgs)
            if len(pts):
                far = pts[int(np.argmax(np.linalg.norm(pts, axis=1)))]
            else:
                far = np.asarray(model0.link(limb.last_link).com_in_link_m) * 2.0
            tip = f"{side[0]}_hand_tip"
            _add_fixed_link(root, limb.last_link, tip, far)
            decided.append(f"arm {side}: {', '.join(limb.joints)}; hand tip {tip} added at the far end of "
                           f"{limb.last_link} ({np.linalg.norm(far) * 100:.1f} cm from its joint)")
        else:
            decided.append(f"arm {side}: {', '.join(limb.joints)}; hand tip {tip}")
        arm_out[side] = (limb.joints, tip)
    if not arm_out:
        raise UserError(f"{src}: no arm found (chains from {torso}: "
                        + "; ".join(", ".join(li.joints) for li in limbs) + "); the planner needs at least one arm")

    leg_out: dict[str, tuple[tuple[str, ...], str]] = {}
    for side, limb in sorted(legs.items()):
        pts = _shape_points(links[limb.last_link], out, pkgs)
        foot_pose = poses[tree.link_index(limb.last_link)]
        if len(pts):
            world = pts @ foot_pose[:3, :3].T + foot_pose[:3, 3]
            lo, hi = world.min(axis=0), world.max(axis=0)
            sole_w = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
        else:
            sole_w = foot_pose[:3, 3].copy()
            undecided.append(f"leg {side}: {limb.last_link} has no shape; the sole is put at its origin (move "
                             f"{side[0]}_sole in the URDF to the sole)")
        sole_local = foot_pose[:3, :3].T @ (sole_w - foot_pose[:3, 3])
        sole = f"{side[0]}_sole"
        _add_fixed_link(root, limb.last_link, sole, sole_local)
        leg_out[side] = (limb.joints, sole)
        decided.append(f"leg {side}: {', '.join(limb.joints)}; sole {sole} added "
                       f"{-sole_local[2] * 100:.1f} cm under {limb.last_link}")

    head_out = None
    if head is not None:
        last = head.last_link
        cam = next((j.child for j in model0.joints if j.parent == last and "cam" in j.child.lower()), None)
        if cam is None:
            cam = "head_camera"
            _add_fixed_link(root, last, cam, np.zeros(3))
            decided.append(f"head: pan {head.joints[0]}, tilt {head.joints[1]}; camera {cam} added at {last}")
        else:
            decided.append(f"head: pan {head.joints[0]}, tilt {head.joints[1]}; camera {cam}")
        head_out = (head.joints[0], head.joints[1], cam)

    urdf_file = out / f"{robot_name}.urdf"
    ET.indent(root)
    urdf_file.write_text(f"<?xml version=\"1.0\"?>\n<!-- written by blendwalk robot init from {src.name} -->\n"
                         + ET.tostring(root, encoding="unicode") + "\n", encoding="utf-8")
    model1 = planner.parse_urdf(urdf_file)
    movable = [j for j in model1.joints if j.type != "fixed"]

    # steps from the leg length
    steps = None
    if leg_out:
        t1 = planner.KinematicTree(model1)
        p1 = t1.fk(np.zeros(t1.n_q))
        lj = leg_out["left"][0] if "left" in leg_out else next(iter(leg_out.values()))[0]
        hip = p1[t1.tree_joint_names.index(lj[1]) + 1, :3, 3]
        ankle = p1[t1.tree_joint_names.index(lj[4]) + 1, :3, 3]
        leg_m = float(hip[2] - ankle[2])
        hips = [p1[t1.tree_joint_names.index(j[1]) + 1, 1, 3] for j, _ in leg_out.values()]
        hip_width = float(abs(hips[0] - hips[-1]))
        steps = {"max_length_m": 0.35 * leg_m, "max_width_m": hip_width + 0.2 * leg_m, "min_width_m": hip_width,
                 "max_turn_rad": 0.35, "period_s": 0.7, "double_support_ratio": 0.2, "foot_lift_m": 0.13 * leg_m}
        decided.append(f"steps proposed from the leg length ({leg_m * 100:.1f} cm) and hip width "
                       f"({hip_width * 100:.1f} cm)")

    # servo IDs and models
    names = [j.name for j in movable]
    if ids is not None:
        unknown = [j for j in ids if j not in names]
        missing = [j for j in names if j not in ids]
        if unknown or missing:
            raise UserError("--ids: " + "; ".join(
                ([f"no movable joint {', '.join(unknown)}"] if unknown else [])
                + ([f"no ID for {', '.join(missing)}"] if missing else [])) + f" (joints: {', '.join(names)})")
        id_of = dict(ids)
    elif found_models is not None:
        if len(found_models) != len(names):
            raise UserError(f"{len(found_models)} servos answered on {port} ({', '.join(map(str, sorted(found_models)))}) "
                            f"but the URDF has {len(names)} movable joints; give --ids FILE (joint = id per line)")
        id_of = dict(zip(names, sorted(found_models), strict=True))
        decided.append("servo IDs in ascending order to the joints in the URDF's order (check them with blendwalk "
                       "calibrate, or give --ids FILE)")
    else:
        id_of = {n: k + 1 for k, n in enumerate(names)}
        decided.append(f"servo IDs 1..{len(names)} in the URDF's joint order and every servo a {model} (no bus "
                       "scanned; give --port, or --ids FILE)")
    if len(set(id_of.values())) != len(id_of):
        raise UserError("--ids: each joint needs its own servo ID")
    model_of = {}
    for j in names:
        m = (found_models or {}).get(id_of[j]) or model
        if m not in retarget.SERVO_MODELS:
            raise UserError(f"servo {id_of[j]} ({j}) is a {m!r}, which blendwalk has no model of; known: "
                            f"{', '.join(retarget.SERVO_MODELS)}")
        model_of[j] = m
    protocols = {retarget.servo_model(m).protocols[0] for m in model_of.values()}
    if len(protocols) > 1:
        raise UserError("the servos speak different protocols (" + ", ".join(map(str, sorted(protocols)))
                        + "); one bus needs one protocol")
    protocol = protocols.pop()

    def write(base_height_m: float, home: Mapping[str, float]) -> Path:
        lines = [f"# {robot_name}: written by blendwalk robot init from {src.name}.",
                 "# Zero offsets and directions are placeholders until blendwalk calibrate measures them.", ""]
        lines += _robot_section(robot_name, urdf_file.name, base_height_m, arm_out, head_out, leg_out, steps, home)
        on = "hold" if leg_out else "release"
        lines += ["[bus]", f'port = "{port}"', f"baud_rate = {baud_rate}", f"protocol = {protocol:.1f}",
                  f'on_exit = "{on}"   # torque after a completed motion: "release" or "hold"',
                  f'on_fault = "{on}"  # torque on Ctrl-C or a fault mid-motion: "release" or "hold"', ""]
        for j in movable:
            lines.append(_servo_block(j.name, id_of[j.name], model_of[j.name], j.lower, j.upper, j.velocity_limit))
        path = out / f"{robot_name}.toml"
        path.write_text("\n".join(lines), encoding="utf-8")
        return path

    toml = write(0.0, {})
    robot = planner.load_robot(toml)
    home, home_notes = _home_posture(robot)
    decided += home_notes
    base_h = 0.0
    if leg_out:
        robot = planner.load_robot(write(0.0, home))
        q = robot.home()
        p = robot.tree.fk(q)
        base_h = -min(float(p[robot.legs[s].sole_link, 2, 3]) for s in robot.legs)
        for leg_name in robot.legs:
            try:
                planner.leg_geometry(robot, leg_name)
            except planner.RobotModelError as exc:
                undecided.append(f"{exc}: it cannot walk with blendwalk's walking pattern")
        decided.append(f"base height {base_h * 100:.1f} cm (soles on the floor, legs straight)")
    toml = write(base_h, home)
    planner.load_robot(toml)  # what was written loads
    return RobotInit(toml, urdf_file, tuple(decided), tuple(undecided))
