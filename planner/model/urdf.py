"""URDF reader: links, joints, limits, masses and collision shapes.

Only the parts a kinematic planner needs are read; visual geometry is ignored.
Every problem is reported as :class:`~planner.errors.ConfigError` naming the file,
the element and what was expected.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .config_fields import read_utf8
from .transforms import make_transform

__all__ = ["JOINT_TYPES", "CollisionShape", "UrdfJoint", "UrdfLink", "UrdfModel", "parse_urdf", "parse_urdf_string"]

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MAX_ORIGIN_M = 10.0  # a joint or link offset beyond this is a unit mistake (millimetres) or garbage
MAX_ORIGIN_RAD = 100.0
SHAPE_KINDS = ("box", "cylinder", "sphere", "capsule", "mesh")


@dataclass(frozen=True)
class CollisionShape:
    """One ``<collision>`` element: a primitive in the link frame.

    ``size_m`` holds: box (x, y, z); cylinder/capsule (radius, length, 0);
    sphere (radius, 0, 0); mesh (scale x, y, z) with ``mesh_path``.
    """

    kind: str
    origin_in_link: np.ndarray  # 4x4
    size_m: tuple[float, float, float]
    mesh_path: str = ""


@dataclass(frozen=True)
class UrdfLink:
    name: str
    mass_kg: float = 0.0
    com_in_link_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    collisions: tuple[CollisionShape, ...] = ()


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    origin_in_parent: np.ndarray  # 4x4
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    lower: float = -math.inf
    upper: float = math.inf
    velocity_limit: float = math.inf
    effort_limit: float = math.inf


@dataclass(frozen=True)
class UrdfModel:
    name: str
    links: tuple[UrdfLink, ...]
    joints: tuple[UrdfJoint, ...]
    root: str
    path: Path | None = field(default=None, compare=False)

    def link(self, name: str) -> UrdfLink:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(name)


def _floats(text: str | None, n: int, where: str, path: Path | None, default: tuple[float, ...]) -> tuple[float, ...]:
    if text is None:
        return default
    parts = text.split()
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise ConfigError(path, where, f"{n} numbers", repr(text)) from None
    if len(values) != n:
        raise ConfigError(path, where, f"{n} numbers", repr(text))
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(path, where, f"{n} finite numbers", repr(text))
    return values


def _origin(elem: ET.Element | None, where: str, path: Path | None) -> np.ndarray:
    if elem is None:
        return np.eye(4)
    xyz = _floats(elem.get("xyz"), 3, f"{where}.origin.xyz", path, (0.0, 0.0, 0.0))
    if max(abs(v) for v in xyz) > MAX_ORIGIN_M:
        raise ConfigError(path, f"{where}.origin.xyz", f"offsets within +-{MAX_ORIGIN_M:g} m (metres, a robot's size)",
                          repr(elem.get("xyz")))
    rpy = _floats(elem.get("rpy"), 3, f"{where}.origin.rpy", path, (0.0, 0.0, 0.0))
    if max(abs(v) for v in rpy) > MAX_ORIGIN_RAD:
        raise ConfigError(path, f"{where}.origin.rpy", f"angles within +-{MAX_ORIGIN_RAD:g} rad", repr(elem.get("rpy")))
    return make_transform(np.array(xyz), np.array(rpy))


def _attr_float(elem: ET.Element, name: str, where: str, path: Path | None, default: float | None = None) -> float:
    text = elem.get(name)
    if text is None:
        if default is None:
            raise ConfigError(path, f"{where}.{name}", "this attribute to be present", "missing")
        return default
    return _floats(text, 1, f"{where}.{name}", path, (default or 0.0,))[0]


def _parse_geometry(geom: ET.Element, where: str, path: Path | None) -> tuple[str, tuple[float, float, float], str]:
    children = list(geom)
    if len(children) != 1 or children[0].tag not in SHAPE_KINDS:
        raise ConfigError(path, f"{where}.geometry", "exactly one of " + ", ".join(SHAPE_KINDS),
                          ", ".join(c.tag for c in children) or "empty")
    shape = children[0]
    w = f"{where}.geometry.{shape.tag}"
    if shape.tag == "box":
        size = _floats(shape.get("size"), 3, f"{w}.size", path, ())
        if min(size) <= 0:
            raise ConfigError(path, f"{w}.size", "3 numbers > 0", repr(shape.get("size")))
        return "box", (size[0], size[1], size[2]), ""
    if shape.tag in ("cylinder", "capsule"):
        r = _attr_float(shape, "radius", w, path)
        length = _attr_float(shape, "length", w, path)
        if r <= 0 or length < 0:
            raise ConfigError(path, w, "radius > 0 and length >= 0", f"radius={r}, length={length}")
        return shape.tag, (r, length, 0.0), ""
    if shape.tag == "sphere":
        r = _attr_float(shape, "radius", w, path)
        if r <= 0:
            raise ConfigError(path, f"{w}.radius", "a number > 0", str(r))
        return "sphere", (r, 0.0, 0.0), ""
    filename = shape.get("filename")
    if not filename:
        raise ConfigError(path, f"{w}.filename", "a mesh file name", "missing")
    scale = _floats(shape.get("scale"), 3, f"{w}.scale", path, (1.0, 1.0, 1.0))
    return "mesh", (scale[0], scale[1], scale[2]), filename


def parse_urdf(path: str | Path) -> UrdfModel:
    """Read a URDF file. Raises :class:`ConfigError` on any malformed or inconsistent content."""
    return parse_urdf_string(read_utf8(path, "an existing URDF file"), Path(path))


def parse_urdf_string(text: str, path: Path | None = None) -> UrdfModel:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ConfigError(path, "<xml>", "well-formed XML", str(exc)) from None
    if root.tag != "robot":
        raise ConfigError(path, "<root>", "a <robot> element", f"<{root.tag}>")
    name = root.get("name") or "robot"

    links: list[UrdfLink] = []
    seen_links: set[str] = set()
    for elem in root.findall("link"):
        lname = elem.get("name")
        if not lname:
            raise ConfigError(path, "link", "a name attribute", "missing")
        if lname in seen_links:
            raise ConfigError(path, f"link[{lname}]", "unique link names", "duplicate")
        seen_links.add(lname)
        where = f"link[{lname}]"
        mass, com = 0.0, (0.0, 0.0, 0.0)
        inertial = elem.find("inertial")
        if inertial is not None:
            m = inertial.find("mass")
            if m is not None:
                mass = _attr_float(m, "value", f"{where}.inertial.mass", path)
                if mass < 0:
                    raise ConfigError(path, f"{where}.inertial.mass.value", "a mass >= 0", str(mass))
            o = inertial.find("origin")
            if o is not None:
                com = _floats(o.get("xyz"), 3, f"{where}.inertial.origin.xyz", path, (0.0, 0.0, 0.0))  # type: ignore[assignment]
        shapes = []
        for i, col in enumerate(elem.findall("collision")):
            cw = f"{where}.collision[{i}]"
            geom = col.find("geometry")
            if geom is None:
                raise ConfigError(path, f"{cw}.geometry", "a <geometry> element", "missing")
            kind, size, mesh = _parse_geometry(geom, cw, path)
            shapes.append(CollisionShape(kind, _origin(col.find("origin"), cw, path), size, mesh))
        links.append(UrdfLink(lname, mass, (com[0], com[1], com[2]), tuple(shapes)))

    if not links:
        raise ConfigError(path, "link", "at least one <link>", "none")

    joints: list[UrdfJoint] = []
    seen_joints: set[str] = set()
    children: set[str] = set()
    for elem in root.findall("joint"):
        jname = elem.get("name")
        if not jname:
            raise ConfigError(path, "joint", "a name attribute", "missing")
        where = f"joint[{jname}]"
        if jname in seen_joints:
            raise ConfigError(path, where, "unique joint names", "duplicate")
        seen_joints.add(jname)
        jtype = elem.get("type") or ""
        if jtype not in JOINT_TYPES:
            raise ConfigError(path, f"{where}.type", "one of " + ", ".join(JOINT_TYPES), repr(jtype))
        pe, ce = elem.find("parent"), elem.find("child")
        parent = pe.get("link") if pe is not None else None
        child = ce.get("link") if ce is not None else None
        if not parent or parent not in seen_links:
            raise ConfigError(path, f"{where}.parent.link", "the name of a <link>", repr(parent))
        if not child or child not in seen_links:
            raise ConfigError(path, f"{where}.child.link", "the name of a <link>", repr(child))
        if child in children:
            raise ConfigError(path, f"{where}.child.link", "a link with a single parent joint", f"{child!r} has two")
        children.add(child)
        axis = (1.0, 0.0, 0.0)
        ae = elem.find("axis")
        if ae is not None:
            axis = _floats(ae.get("xyz"), 3, f"{where}.axis.xyz", path, axis)  # type: ignore[assignment]
        norm = math.sqrt(sum(a * a for a in axis))
        if jtype != "fixed" and norm < 1e-9:
            raise ConfigError(path, f"{where}.axis.xyz", "a non-zero axis", repr(ae.get("xyz") if ae is not None else None))
        if norm > 0:
            axis = (axis[0] / norm, axis[1] / norm, axis[2] / norm)
        lower, upper, vel, eff = -math.inf, math.inf, math.inf, math.inf
        le = elem.find("limit")
        if jtype in ("revolute", "prismatic"):
            if le is None:
                raise ConfigError(path, f"{where}.limit", f"a <limit> element (required for {jtype} joints)", "missing")
            lower = _attr_float(le, "lower", f"{where}.limit", path, 0.0)
            upper = _attr_float(le, "upper", f"{where}.limit", path, 0.0)
            if lower > upper:
                raise ConfigError(path, f"{where}.limit", "lower <= upper", f"lower={lower}, upper={upper}")
        if le is not None:
            vel = _attr_float(le, "velocity", f"{where}.limit", path, math.inf)
            eff = _attr_float(le, "effort", f"{where}.limit", path, math.inf)
            if vel <= 0:
                raise ConfigError(path, f"{where}.limit.velocity", "a number > 0", str(vel))
        joints.append(UrdfJoint(jname, jtype, parent, child, _origin(elem.find("origin"), where, path),
                                axis, lower, upper, vel, eff))

    roots = [link.name for link in links if link.name not in children]
    if len(roots) != 1:
        raise ConfigError(path, "link", "exactly one root link (a link that is no joint's child)",
                          ", ".join(roots) if roots else "none (the joints form a cycle)")
    return UrdfModel(name, tuple(links), tuple(joints), roots[0], path)
