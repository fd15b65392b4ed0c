"""Every malformed or inconsistent input yields one line naming the file, the field and what is expected."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import planner
from blendwalk.config import load_robot_config
from tests.conftest import ROBOTS, ROOT, SCENES


def _copy_robot(tmp_path: Path, name: str = "bw_humanoid") -> Path:
    shutil.copy(ROBOTS / f"{name}.urdf", tmp_path / f"{name}.urdf")
    dst = tmp_path / f"{name}.toml"
    shutil.copy(ROBOTS / f"{name}.toml", dst)
    return dst


def _edit(path: Path, old: str, new: str, count: int = 1) -> Path:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, count))
    return path


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    assert "\n" not in text
    return text


# -- robot TOML and servo map --------------------------------------------------------------

ROBOT_CASES = [
    ("missing field", 'name = "bw_humanoid"\n', "", r"robot\.name: expected this field to be present \(got missing\)"),
    ("wrong type", "base_height_m = 0.2900", 'base_height_m = "tall"', r"robot\.base_height_m: expected a number"),
    ("NaN", "max_velocity_rad_s = 3.854", "max_velocity_rad_s = nan",
     r"servos\.r_sho_pitch\.max_velocity_rad_s: expected a finite number"),
    ("unknown joint in an arm", '"l_sho_pitch", "l_sho_roll"', '"l_sho_pitchh", "l_sho_roll"',
     r"robot\.arms\.left\.joints: expected names of movable URDF joints .* \(got 'l_sho_pitchh'\)"),
    ("unknown joint in the servo map", "[servos.l_el]", "[servos.l_elbow]",
     r"servos\.l_elbow: expected the name of a movable URDF joint"),
    ("duplicate servo ID", "[servos.l_sho_pitch]\nid = 2", "[servos.l_sho_pitch]\nid = 1",
     r"servos\.l_sho_pitch\.id: expected an ID not used by another servo \(joint 'r_sho_pitch' has 1\)"),
    ("min above max", "min_position_rad = -0.880", "min_position_rad = 3.5",
     r"min_position_rad: expected a value below max_position_rad"),
    ("limit outside the URDF", "max_position_rad = 3.080", "max_position_rad = 3.12",
     r"max_position_rad: expected limits within the URDF's"),
    ("unknown model", 'model = "XM430-W350"', 'model = "XM999"', r"model: expected one of 'XM430-W350'"),
    ("servo limit beyond the servo's range", "max_position_rad = 3.080", "max_position_rad = 3.3",
     r"max_position_rad: expected an angle the XM430-W350 can reach \(ticks 0\.\.4095\)"),
    ("typo in a field name", "direction = 1", "directoin = 1", r"directoin: expected a known field"),
    ("bad protocol", "protocol = 2.0", "protocol = 3.0", r"bus\.protocol: expected 1\.0 or 2\.0"),
    ("missing URDF", 'urdf = "bw_humanoid.urdf"', 'urdf = "nope.urdf"', r"robot\.urdf: expected a path to an existing file"),
    # what the files mean, not only their syntax (check runs what the later stages rely on)
    ("end effector off the arm", 'end_effector = "r_hand_tip"', 'end_effector = "torso"',
     r"robot\.arms\.right\.end_effector: expected a link at the end of the chain, below joint 'r_el' \(got 'torso'\)"),
    ("arm joints out of order", '["r_sho_pitch", "r_sho_roll", "r_sho_yaw", "r_el"]',
     '["r_sho_pitch", "r_el", "r_sho_yaw", "r_sho_roll"]', r"robot\.arms\.right\.joints: expected joints in order"),
    ("a leg joint in an arm", '["l_sho_pitch", "l_sho_roll", "l_sho_yaw", "l_el"]',
     '["l_sho_pitch", "l_sho_roll", "l_sho_yaw", "l_el", "l_knee"]', r"robot\.arms\.left\.joints: expected joints in order"),
    ("a foot lift of a kilometre", "foot_lift_m = 0.03", "foot_lift_m = 1e9",
     r"robot\.steps\.foot_lift_m: expected a number <= 1"),
    ("a baud rate the servo cannot be set to", "baud_rate = 1000000", "baud_rate = 123",
     r"bus\.baud_rate: expected a rate the XM430-W350 .* can be set to: 9600, 57600"),
    ("protocol 1.0 with X-series servos", "protocol = 2.0", "protocol = 1.0",
     r"model: expected a model that speaks protocol 1\.0 \(XM430-W350 speaks 2\.0\)"),
    ("a velocity limit that never ends", "max_velocity_rad_s = 3.854", "max_velocity_rad_s = 1e-9",
     r"servos\.r_sho_pitch\.max_velocity_rad_s: expected a number >= 0\.05"),
]


@pytest.mark.parametrize(("label", "old", "new", "pattern"), ROBOT_CASES, ids=[c[0] for c in ROBOT_CASES])
def test_robot_config_errors(tmp_path: Path, label: str, old: str, new: str, pattern: str) -> None:
    path = _edit(_copy_robot(tmp_path), old, new)
    with pytest.raises(planner.ConfigError) as info:
        load_robot_config(path)
    text = _one_line(info.value)
    assert text.startswith(str(path)), text
    assert re.search(pattern, text), text


def test_files_that_are_not_utf8_or_not_files_at_all(tmp_path: Path) -> None:
    path = _copy_robot(tmp_path)
    path.write_bytes(path.read_bytes().replace(b'name = "bw_humanoid"', b'name = "bw_humano\xff"'))
    with pytest.raises(planner.ConfigError, match=r"<line 5>: expected UTF-8 text \(got byte 0xff at offset \d+"):
        load_robot_config(path)
    other = tmp_path / "other"
    other.mkdir()
    robot = _copy_robot(other)
    urdf = other / "bw_humanoid.urdf"
    urdf.write_bytes(urdf.read_bytes().replace(b"<robot", b"<!-- \xfe -->\n<robot", 1))
    with pytest.raises(planner.ConfigError, match=r"bw_humanoid\.urdf: <line \d+>: expected UTF-8 text"):
        load_robot_config(robot)
    for bad, why in ((str(tmp_path / "a\0b.toml"), "the path contains a NUL byte"),
                     (str(tmp_path / ("x" * 5000)), "the path is too long"), (str(tmp_path), "not a regular file")):
        with pytest.raises(planner.ConfigError, match=why):
            load_robot_config(bad)


# -- URDF ---------------------------------------------------------------------------------

URDF_CASES = [
    ("malformed XML", "</robot>", "", r"<xml>: expected well-formed XML"),
    ("lower above upper", 'lower="0.0000" upper="2.5000"', 'lower="2.6" upper="2.5"',
     r"joint\[l_el\]\.limit: expected lower <= upper"),
    ("NaN origin", '<origin xyz="0.0000 0.0000 0.1200"', '<origin xyz="0.0 nan 0.12"',
     r"joint\[head_pan\]\.origin\.xyz: expected 3 finite numbers"),
    ("unknown parent link", '<parent link="l_forearm"/>', '<parent link="l_forarm"/>',
     r"joint\[l_wrist_fixed\]\.parent\.link: expected the name of a <link>"),
    ("missing limit", '<limit lower="-1.6000" upper="1.6000" velocity="4.8" effort="4.1"/>', "",
     r"joint\[head_pan\]\.limit: expected a <limit> element"),
    ("bad joint type", 'name="head_pan" type="revolute"', 'name="head_pan" type="ball"',
     r"joint\[head_pan\]\.type: expected one of revolute, continuous, prismatic, fixed"),
    ("origin of 1e308", '<origin xyz="0.0000 0.0000 0.1200"', '<origin xyz="0.0 1e308 0.12"',
     r"joint\[head_pan\]\.origin\.xyz: expected offsets within \+-10 m"),
    ("a prismatic joint", 'name="head_pan" type="revolute"', 'name="head_pan" type="prismatic"',
     r"joint\[head_pan\]\.type: expected revolute, continuous or fixed"),
    ("missing mesh", '<geometry><sphere radius="0.0400"/></geometry>',
     '<geometry><mesh filename="meshes/head.stl"/></geometry>',
     r"link\[head\]\.collision\[0\]\.geometry\.mesh\.filename: expected a mesh file that exists"),
]


@pytest.mark.parametrize(("label", "old", "new", "pattern"), URDF_CASES, ids=[c[0] for c in URDF_CASES])
def test_urdf_errors(tmp_path: Path, label: str, old: str, new: str, pattern: str) -> None:
    robot_toml = _copy_robot(tmp_path)
    urdf = tmp_path / "bw_humanoid.urdf"
    _edit(urdf, old, new)
    with pytest.raises(planner.ConfigError) as info:
        load_robot_config(robot_toml)
    text = _one_line(info.value)
    assert text.startswith(str(urdf)), text
    assert re.search(pattern, text), text


def test_empty_mesh_in_urdf(tmp_path: Path) -> None:
    robot_toml = _copy_robot(tmp_path)
    (tmp_path / "head.stl").write_text("solid empty\nendsolid empty\n")
    _edit(tmp_path / "bw_humanoid.urdf", '<geometry><sphere radius="0.0400"/></geometry>',
          '<geometry><mesh filename="head.stl"/></geometry>')
    with pytest.raises(planner.ConfigError, match=r"expected a mesh with at least one triangle"):
        load_robot_config(robot_toml)


# -- scenes -------------------------------------------------------------------------------

def _copy_scene(tmp_path: Path, name: str) -> Path:
    shutil.copytree(SCENES / "assets", tmp_path / "assets")
    (tmp_path / "robots").mkdir()
    dst = tmp_path / "scenes"
    dst.mkdir()
    shutil.copy(SCENES / f"{name}.toml", dst / f"{name}.toml")
    text = (dst / f"{name}.toml").read_text().replace('"assets/', '"../assets/')
    (dst / f"{name}.toml").write_text(text)
    _copy_robot(tmp_path / "robots")
    return dst / f"{name}.toml"


SCENE_CASES = [
    ("unknown action", 'action = "pour"', 'action = "juggle"',
     r"target\.action: expected one of 'point', 'reach', 'press', 'pour' \(got 'juggle'\)"),
    ("missing target position", "position_m = [0.90, -0.08, 0.40]     # above the cup", "",
     r"target\.position_m: expected this field to be present"),
    ("NaN in a position", "xyz_m = [1.05, 0.0, 0.28]", "xyz_m = [1.05, nan, 0.28]",
     r"obstacle\[0\]\.xyz_m: expected a list of 3 finite numbers"),
    ("wrong vector size", "size_m = [0.5, 0.8, 0.02]", "size_m = [0.5, 0.8]",
     r"obstacle\[0\]\.size_m: expected a list of 3 numbers"),
    ("negative size", "radius_m = 0.03\nheight_m = 0.06", "radius_m = -0.03\nheight_m = 0.06",
     r"obstacle\[3\]\.radius_m: expected a number > 0"),
    ("missing mesh file", 'file = "../assets/mug.stl"', 'file = "../assets/cup.stl"',
     r"obstacle\[5\]\.file: expected a path to an existing file .*cup\.stl"),
    ("unknown obstacle type", 'type = "pointcloud"', 'type = "cloud"',
     r"obstacle\[6\]\.type: expected one of 'box', 'sphere', 'cylinder', 'mesh', 'pointcloud'"),
    ("duplicate obstacle name", 'name = "bottle"', 'name = "cup"', r"obstacle\[4\]\.name: expected unique obstacle names"),
    ("bad TOML", "[target]", "[target", r"<syntax>: expected valid TOML"),
    ("a coordinate of 1e308", "xyz_m = [1.05, 0.0, 0.28]", "xyz_m = [1.05, 1e308, 0.28]",
     r"obstacle\[0\]\.xyz_m: expected a list of 3 numbers within \+-100"),
    ("a target a kilometre away", "position_m = [0.90, -0.08, 0.40]", "position_m = [1000.0, -0.08, 0.40]",
     r"target\.position_m: expected a list of 3 numbers within \+-100"),
]


@pytest.mark.parametrize(("label", "old", "new", "pattern"), SCENE_CASES, ids=[c[0] for c in SCENE_CASES])
def test_scene_errors(tmp_path: Path, label: str, old: str, new: str, pattern: str) -> None:
    path = _edit(_copy_scene(tmp_path, "pour_table"), old, new)
    with pytest.raises(planner.ConfigError) as info:
        planner.load_scene(path)
    text = _one_line(info.value)
    assert text.startswith(str(path)), text
    assert re.search(pattern, text), text


def _ply(vertices: int, faces: list[list[int]], binary: bool = True) -> bytes:
    import struct

    head = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\nelement vertex {vertices}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(faces)}\nproperty list uchar uint vertex_indices\nend_header\n").encode()
    points = [(0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.1, 0.0)]
    if not binary:
        return head + "".join(f"{x} {y} {z}\n" for x, y, z in points).encode() + "".join(
            f"{len(f)} {' '.join(map(str, f))}\n" for f in faces).encode()
    return head + b"".join(struct.pack("<3f", *p) for p in points) + b"".join(
        struct.pack(f"<B{len(f)}I", len(f), *f) for f in faces)


@pytest.mark.parametrize(("data", "pattern"), [
    (_ply(3, [[0, 1, 4_000_000_000]]), r"face\[0\] of cabinet\.ply\) \(got 4000000000\)"),  # open3d: a segfault
    (_ply(1_000_000_000, [[0, 1, 2]], binary=False), r"at most 5,000,000 .*\(got 1,000,000,000\)"),  # open3d: 23 GB
    (_ply(400_000, [[0, 1, 2]]), r"expected at least 4,800,001 bytes for the elements the header announces"),
    (_ply(3, [[0, 1]]), r"expected at least 3 vertex indices \(face\[0\] of cabinet\.ply\)"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n", r"a PLY header ending in 'end_header'"),
])
def test_a_bad_ply_is_refused_before_anything_reads_it(tmp_path: Path, data: bytes, pattern: str) -> None:
    scene = _copy_scene(tmp_path, "point_over")
    (tmp_path / "assets" / "cabinet.ply").write_bytes(data)
    with pytest.raises(planner.ConfigError) as info:
        planner.load_scene(scene)
    text = _one_line(info.value)
    assert text.startswith(f"{scene}: obstacle[0].file: expected"), text
    assert re.search(pattern, text), text


def test_a_good_ply_of_triangles_and_quads_is_read_whole(tmp_path: Path) -> None:
    scene = _copy_scene(tmp_path, "point_over")
    (tmp_path / "assets" / "cabinet.ply").write_bytes(_ply(3, [[0, 1, 2], [0, 1, 2, 1]]))  # a quad: two triangles
    obstacle = planner.load_scene(scene).obstacles[0]
    assert obstacle.triangle_count == 3


def test_empty_mesh_and_empty_cloud_files(tmp_path: Path) -> None:
    path = _copy_scene(tmp_path, "pour_table")
    (tmp_path / "assets" / "mug.stl").write_text("solid empty\nendsolid empty\n")
    with pytest.raises(planner.ConfigError, match=r"obstacle\[5\]\.file: expected a mesh with at least one triangle"):
        planner.load_scene(path)
    (tmp_path / "assets" / "mug.stl").unlink()
    shutil.copy(SCENES / "assets" / "mug.stl", tmp_path / "assets" / "mug.stl")
    (tmp_path / "assets" / "fruit_bowl.pcd").write_text(
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA ascii\n")
    with pytest.raises(planner.ConfigError, match=r"obstacle\[6\]\.file: expected a point cloud with at least one point"):
        planner.load_scene(path)


# -- the CLI: exit code 2, one line, no traceback -------------------------------------------

def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "blendwalk", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)


def test_cli_reports_bad_robot_in_one_line(tmp_path: Path) -> None:
    path = _edit(_copy_robot(tmp_path), "[servos.l_sho_pitch]\nid = 2", "[servos.l_sho_pitch]\nid = 1")
    proc = _run_cli("check", str(path))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "servos.l_sho_pitch.id" in lines[0] and str(path) in lines[0]


def test_cli_reports_missing_and_malformed_scene(tmp_path: Path) -> None:
    proc = _run_cli("check", "--kind", "scene", str(tmp_path / "missing.toml"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "no such file" in proc.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene]\nname = 'x'\n[target]\naction = 'dance'\nposition_m = [1, 2, 3]\n")
    proc = _run_cli("check", "--kind", "scene", str(bad))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "target.action: expected one of 'point', 'reach', 'press', 'pour'" in proc.stderr


def test_cli_check_accepts_the_shipped_files() -> None:
    proc = _run_cli("check", str(ROBOTS / "bw_humanoid.toml"), str(ROBOTS / "bw_upper.toml"), str(ROBOTS / "op3.toml"),
                    str(SCENES / "light_switch.toml"), str(SCENES / "point_over.toml"), str(SCENES / "pour_table.toml"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count(": OK") == 6
