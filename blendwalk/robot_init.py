"""``blendwalk robot init``: a robot TOML and its servo map from a maker's URDF (or xacro).

What it does, in order:

1. **Expands xacro** with PyPI's ``xacro``. ``$(find NAME)`` is resolved from ``--package-dir NAME=DIR`` or from
   the ``package.xml`` found above the file (PyPI's xacro resolves it only through ROS 2's ament index): the
   package's xacro files are read from a temporary copy in which ``$(find NAME)`` is the copy's folder.
2. **Resolves mesh paths** (``package://NAME/...``, ``file://``, relative to the URDF) and writes a URDF that
   refers to them relative to the output folder. A collision mesh that is missing becomes a box with the link's
   mass and inertia (a uniform solid box has the same principal moments), and says so; a missing visual is left
   out.
3. **Proposes the robot's parts** from the kinematic tree and the joint names: a limb is the chain of movable joints
   from the nearest link where the tree branches out to an end; a limb named like a leg (or ending well below where
   it branches) is a leg, a 2-joint chain with yaw and pitch axes the head, the others arms; joints between two
   branch links (a waist, a spine) stay at home. Legs other than two of six joints in the walking pattern's closed
   form make the robot an upper body on a stand, and say so; left and right by name (``l_``, ``left``) or by side.
   A frame that is not Z up (a CAD export's) gets a new root turning it upright. It adds the links the planner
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
from planner.model.geometry import segment_segment_distance
from planner.model.transforms import matrix_to_rpy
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
LEG_DROP_M = 0.1  # a limb ending this far below the link it branches from hangs like a leg
LEG_JOINTS = 6
UPRIGHT_TOLERANCE_DEG = 5.0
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


def _case_insensitive(path: Path) -> Path:
    """``path``, or the one file of its folder whose name differs only in case (a URDF exported on Windows says
    ``.STL`` for ``.stl``); ``path`` itself when there is none."""
    if path.exists() or not path.parent.is_dir():
        return path
    same = [p for p in path.parent.iterdir() if p.name.lower() == path.name.lower()]
    return same[0] if len(same) == 1 else path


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


# -- the parts --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Limb:
    joints: tuple[str, ...]
    last_link: str
    end_in_root_m: np.ndarray  # the last link's origin at zero
    base_link: str  # the link it branches from
    base_in_root_m: np.ndarray


def _side(names: str, y_m: float) -> str:
    if LEFT_RE.search(names) and not RIGHT_RE.search(names):
        return "left"
    if RIGHT_RE.search(names) and not LEFT_RE.search(names):
        return "right"
    return "left" if y_m > 0 else "right"


def _score(names: str, words: tuple[str, ...]) -> int:
    low = names.lower()
    return sum(low.count(w) for w in words)


def _limbs(model: planner.UrdfModel, tree: planner.KinematicTree) -> tuple[list[_Limb], list[str]]:
    """The limbs: for each end of the tree, the movable joints from the nearest link where the tree branches (two
    or more children with movable joints below) out to that end. The movable joints between two branch links (a
    spine, a waist) are in no limb; they are returned too."""
    by_parent: dict[str, list[UrdfJoint]] = {}
    parent_joint: dict[str, UrdfJoint] = {}
    for j in model.joints:
        by_parent.setdefault(j.parent, []).append(j)
        parent_joint[j.child] = j
    memo: dict[str, int] = {}

    def movable_below(link: str) -> int:
        if link not in memo:
            memo[link] = sum((j.type != "fixed") + movable_below(j.child) for j in by_parent.get(link, []))
        return memo[link]

    def branches(link: str) -> int:
        return sum(1 for j in by_parent.get(link, []) if j.type != "fixed" or movable_below(j.child))

    poses = tree.fk(np.zeros(tree.n_q))
    limbs: list[_Limb] = []
    in_limb: set[str] = set()
    for link in tree.link_names:
        if movable_below(link) or link not in parent_joint:  # not an end of the tree's movable part
            continue
        names: list[str] = []
        last = None
        here = link
        while here in parent_joint:
            j = parent_joint[here]
            if j.type != "fixed":
                names.append(j.name)
                last = last or j.child
            here = j.parent
            if branches(here) >= 2 or here not in parent_joint:
                break
        if not names or last is None or tuple(reversed(names)) in {li.joints for li in limbs}:
            continue
        names.reverse()
        in_limb.update(names)
        limbs.append(_Limb(tuple(names), last, poses[tree.link_index(last), :3, 3].copy(), here,
                           poses[tree.link_index(here), :3, 3].copy()))
    spine = [j.name for j in model.joints if j.type != "fixed" and j.name not in in_limb]
    return limbs, spine


def _upright(tree: planner.KinematicTree, limbs: list[_Limb]) -> tuple[np.ndarray, str] | None:
    """The roll, pitch, yaw (quarter turns) that turn the URDF's root frame into blendwalk's (Z up, facing +X, left
    +Y), judged from the limbs' names and ends at zero: up is from the legs' ends to where they branch (else from
    the root to the head), left from the right limbs' ends to the left ones'. None when the frame is already so or
    there is nothing to judge by."""
    def named(words: tuple[str, ...]) -> list[_Limb]:
        return [li for li in limbs if _score(" ".join(li.joints) + " " + li.last_link, words) > 0]

    legs, heads = named(LEG_WORDS), named(HEAD_WORDS)
    if legs:
        up = np.mean([li.base_in_root_m - li.end_in_root_m for li in legs], axis=0)
        basis = "the legs hang down"
    elif heads:
        up = np.mean([li.end_in_root_m for li in heads], axis=0)
        basis = "the head is up"
    else:
        return None
    left = [li.end_in_root_m for li in limbs if _side(" ".join(li.joints), 0.0) == "left" and
            LEFT_RE.search(" ".join(li.joints))]
    right = [li.end_in_root_m for li in limbs if RIGHT_RE.search(" ".join(li.joints)) and
             not LEFT_RE.search(" ".join(li.joints))]
    if np.linalg.norm(up) < 1e-6:
        return None
    lateral = (np.mean(left, axis=0) - np.mean(right, axis=0)) if left and right else np.array([0.0, 1.0, 0.0])
    # a CAD export turns the frame by quarter turns: snap up and left to the nearest of the URDF's axes (a leg
    # whose ankle sits behind its hip, as the OP3's, then reads as the straight leg it is)
    k = int(np.argmax(np.abs(up)))
    z = np.zeros(3)
    z[k] = np.sign(up[k])
    others = [i for i in range(3) if i != k]
    m = others[int(np.argmax(np.abs(lateral[others])))]
    if abs(lateral[m]) < 1e-6:
        return None
    y = np.zeros(3)
    y[m] = np.sign(lateral[m])
    x = np.cross(y, z)
    R = np.stack([x, y, z])  # rows: blendwalk's axes in the URDF's frame, so v_blendwalk = R @ v_urdf
    angle = math.degrees(math.acos(min(1.0, max(-1.0, (np.trace(R) - 1.0) / 2.0))))
    if angle < UPRIGHT_TOLERANCE_DEG:
        return None
    return matrix_to_rpy(R), f"{basis}, left limbs named l_/left: turned {angle:.0f} deg"


def _axis_in_root(tree: planner.KinematicTree, joint: str, poses: np.ndarray) -> np.ndarray:
    k = tree.tree_joint_names.index(joint)
    return poses[k + 1, :3, :3] @ tree.axis[k]


def _classify(tree: planner.KinematicTree, limbs: list[_Limb]) -> tuple[
        dict[str, _Limb], dict[str, _Limb], _Limb | None, list[str]]:
    poses = tree.fk(np.zeros(tree.n_q))
    undecided: list[str] = []
    legs, arms, heads = [], [], []
    for limb in limbs:
        names = " ".join(limb.joints) + " " + limb.last_link
        leg_score, arm_score = _score(names, LEG_WORDS), _score(names, ARM_WORDS)
        below = limb.end_in_root_m[2] < limb.base_in_root_m[2] - LEG_DROP_M
        axes = [_axis_in_root(tree, j, poses) for j in limb.joints]
        yaw_pitch = len(axes) == 2 and abs(axes[0][2]) > 0.9 and abs(axes[1][1]) > 0.9
        if leg_score > arm_score or (leg_score == arm_score and below and len(limb.joints) >= 5):
            legs.append(limb)
        elif len(limb.joints) in (2, 3) and (_score(names, HEAD_WORDS) > arm_score
                                             or (yaw_pitch and abs(limb.end_in_root_m[1]) < 0.01)):
            heads.append(limb)
        elif len(limb.joints) >= 2:
            arms.append(limb)
        else:
            undecided.append(f"chain {', '.join(limb.joints)} (ending at {limb.last_link}) is neither an arm, a leg "
                             "nor the head: its joints stay at home")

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
    walkable = [leg for leg in legs if len(leg.joints) == LEG_JOINTS]
    if legs and (len(legs) != 2 or len(walkable) != 2):
        undecided.append(f"legs {'; '.join(', '.join(leg.joints) for leg in legs)}: blendwalk's walking pattern needs "
                         f"two legs of {LEG_JOINTS} joints (hip yaw, roll, pitch, knee, ankle pitch, roll), so the "
                         "robot is written as an upper body on a stand; the legs' servos hold them at home")
        legs = []
    return sided(arms, "arm"), sided(legs, "leg"), (heads[0] if heads else None), undecided


def _add_fixed_link(root: ET.Element, parent: str, name: str, xyz: np.ndarray) -> None:
    link = ET.SubElement(root, "link", {"name": name})
    link.text = None
    joint = ET.SubElement(root, "joint", {"name": f"{name}_fixed", "type": "fixed"})
    ET.SubElement(joint, "origin", {"xyz": " ".join(f"{v:.5f}" for v in xyz), "rpy": "0 0 0"})
    ET.SubElement(joint, "parent", {"link": parent})
    ET.SubElement(joint, "child", {"link": name})


def _unique_name(root: ET.Element, name: str) -> str:
    """``name``, or ``name_2``, ``name_3``... if the URDF has a link of that name already."""
    taken = {link.get("name") for link in root.findall("link")}
    k, out = 2, name
    while out in taken:
        out, k = f"{name}_{k}", k + 1
    return out


def _fixed_child_named(model: planner.UrdfModel, link: str, words: tuple[str, ...]) -> str | None:
    for j in model.joints:
        if j.parent == link and j.type == "fixed" and any(w in j.child.lower() for w in words):
            return j.child
    return None


# -- home posture -----------------------------------------------------------------------------------------------
def _arm_links(tree: planner.KinematicTree, first_joint: str) -> set[int]:
    start = tree.tree_joint_names.index(first_joint) + 1
    return {k for k in range(len(tree.link_names)) if tree.is_below(k, start)}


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
            clear = min((segment_segment_distance(a[i], b[i], a[j], b[j]) - caps.radius_m[i] - caps.radius_m[j]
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
    case_fixed: list[str] = []
    for link in root.findall("link"):
        lname = link.get("name", "")
        for kind in ("collision", "visual"):
            for elem in list(link.findall(kind)):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                fname = mesh.get("filename", "")
                named = _resolve_mesh(fname, urdf_dir, pkgs, f"{src}: link {lname!r}")
                path = _case_insensitive(named)
                if path != named and kind == "collision":
                    case_fixed.append(path.name)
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

    if case_fixed:
        decided.append(f"{len(case_fixed)} mesh file names differ from the URDF's in case only (e.g. {case_fixed[0]}): "
                       "those files are used")
    model0 = planner.parse_urdf_string(ET.tostring(root, encoding="unicode"), src)
    tree = planner.KinematicTree(model0)
    turn = _upright(tree, _limbs(model0, tree)[0])
    if turn is not None:  # blendwalk's frame is Z up, facing +X, left +Y: a new root turns the maker's into it
        rpy, why = turn
        new_root = _unique_name(root, f"{robot_name}_upright")
        ET.SubElement(root, "link", {"name": new_root})
        joint = ET.SubElement(root, "joint", {"name": f"{new_root}_fixed", "type": "fixed"})
        ET.SubElement(joint, "origin", {"xyz": "0 0 0", "rpy": " ".join(f"{v:.6f}" for v in rpy)})
        ET.SubElement(joint, "parent", {"link": new_root})
        ET.SubElement(joint, "child", {"link": model0.root})
        decided.append(f"the URDF's frame is turned upright by a new root link {new_root} ({why})")
        model0 = planner.parse_urdf_string(ET.tostring(root, encoding="unicode"), src)
        tree = planner.KinematicTree(model0)
    poses = tree.fk(np.zeros(tree.n_q))
    limbs, spine = _limbs(model0, tree)
    arms, legs, head, notes = _classify(tree, limbs)
    undecided += notes
    if spine:
        decided.append(f"joints in no limb (a waist or spine): {', '.join(spine)}; the planner keeps them at home")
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
            tip = _unique_name(root, f"{side[0]}_hand_tip")
            _add_fixed_link(root, limb.last_link, tip, far)
            decided.append(f"arm {side}: {', '.join(limb.joints)}; hand tip {tip} added at the far end of "
                           f"{limb.last_link} ({np.linalg.norm(far) * 100:.1f} cm from its joint)")
        else:
            decided.append(f"arm {side}: {', '.join(limb.joints)}; hand tip {tip}")
        arm_out[side] = (limb.joints, tip)
    if not arm_out:
        raise UserError(f"{src}: no arm found (limbs: "
                        + "; ".join(", ".join(li.joints) for li in limbs) + "); the planner needs at least one arm")

    leg_out: dict[str, tuple[tuple[str, ...], str]] = {}
    for side, limb in sorted(legs.items()):
        existing = _fixed_child_named(model0, limb.last_link, ("sole", "foot"))
        if existing is not None:
            leg_out[side] = (limb.joints, existing)
            decided.append(f"leg {side}: {', '.join(limb.joints)}; sole {existing}")
            continue
        pts = _shape_points(links[limb.last_link], out, pkgs)
        foot_pose = poses[tree.link_index(limb.last_link)]
        sole = _unique_name(root, f"{side[0]}_sole")
        if len(pts):
            world = pts @ foot_pose[:3, :3].T + foot_pose[:3, 3]
            lo, hi = world.min(axis=0), world.max(axis=0)
            sole_w = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
        else:
            sole_w = foot_pose[:3, 3].copy()
            undecided.append(f"leg {side}: {limb.last_link} has no shape; the sole is put at its origin (move "
                             f"{sole} in the URDF to the sole)")
        sole_local = foot_pose[:3, :3].T @ (sole_w - foot_pose[:3, 3])
        _add_fixed_link(root, limb.last_link, sole, sole_local)
        leg_out[side] = (limb.joints, sole)
        decided.append(f"leg {side}: {', '.join(limb.joints)}; sole {sole} added "
                       f"{-sole_local[2] * 100:.1f} cm under {limb.last_link}")

    head_out = None
    if head is not None:
        last = head.last_link
        cam = next((j.child for j in model0.joints if j.parent == last and "cam" in j.child.lower()), None)
        if cam is None:
            cam = _unique_name(root, "head_camera")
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
        for leg_name in robot.legs:
            try:
                planner.leg_geometry(robot, leg_name)
            except planner.RobotModelError as exc:
                undecided.append(f"{exc}: blendwalk's walking pattern cannot drive it, so the robot is written as "
                                 "an upper body on a stand")
                leg_out.clear()
                steps = None
                break
    if leg_out:
        p = robot.tree.fk(robot.home())
        base_h = -min(float(p[robot.legs[s].sole_link, 2, 3]) for s in robot.legs)
        decided.append(f"base height {base_h * 100:.1f} cm (soles on the floor, legs straight)")
    else:  # on a stand: the lowest point at the floor, so that legs it cannot walk with do not sink into it
        robot = planner.load_robot(write(0.0, home))
        a, b = robot.capsules.world_segments(robot.tree.fk(robot.home()))
        lowest = float(min(np.minimum(a[:, 2], b[:, 2]) - robot.capsules.radius_m)) if len(a) else 0.0
        if lowest < 0.0:
            base_h = -lowest
            decided.append(f"base height {base_h * 100:.1f} cm: the robot's lowest point on the floor (set "
                           "base_height_m to put it on a stand or a table)")
    toml = write(base_h, home)
    planner.load_robot(toml)  # what was written loads
    return RobotInit(toml, urdf_file, tuple(decided), tuple(undecided))
