from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

import blendwalk.config  # noqa: F401  (registers the shipped actions, which scenes and databases name)
import planner
import sim
from drivers import DynamixelBus, ManualClock

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
ROBOTS = CONFIGS / "robots"
SCENES = CONFIGS / "scenes"
SHARED = ROOT.parent / "shared"


CROUCH = {"hip_pitch": 0.35, "knee": 0.7, "ank_pitch": 0.35}  # a standing posture with the knees bent


def crouch(robot: planner.Robot) -> np.ndarray:
    """``robot``'s home posture with both legs in :data:`CROUCH`."""
    q = robot.home()
    for side in ("l", "r"):
        for joint, angle in CROUCH.items():
            q[robot.joint_names.index(f"{side}_{joint}")] = angle
    return q


def hold(robot: planner.Robot, q: np.ndarray, seconds: float):  # type: ignore[no-untyped-def]
    """A motion that holds ``q`` for ``seconds`` (100 Hz), standing on the floor at the base pose."""
    from blendwalk.physics import PlannedMotion

    t = np.linspace(0.0, seconds, int(seconds * 100) + 1)
    root = sim.on_the_floor(robot, q, robot.base_pose())
    return PlannedMotion(robot, None, t, np.repeat(q[None], len(t), axis=0), np.repeat(root[None], len(t), axis=0), 0.0)


@pytest.fixture(scope="session")
def humanoid() -> planner.Robot:
    return planner.load_robot(ROBOTS / "bw_humanoid.toml")


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """One run of ``blendwalk demo`` for the tests that look at what it wrote (pictures, plan, log): (folder, the
    finished process)."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("demo") / "demo"
    proc = subprocess.run([sys.executable, "-m", "blendwalk", "demo", "--out", str(out)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
    return out, proc


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(20111)


PROBE_URDF = """<?xml version="1.0"?>
<robot name="probe">
  <link name="world"/>
  <link name="px"/><link name="py"/>
  <link name="ball"><inertial><mass value="0.1"/></inertial>
    <collision><geometry><sphere radius="{radius}"/></geometry></collision></link>
  <joint name="x" type="prismatic"><parent link="world"/><child link="px"/><axis xyz="1 0 0"/>
    <limit lower="-5" upper="5" velocity="1"/></joint>
  <joint name="y" type="prismatic"><parent link="px"/><child link="py"/><axis xyz="0 1 0"/>
    <limit lower="-5" upper="5" velocity="1"/></joint>
  <joint name="z" type="prismatic"><parent link="py"/><child link="ball"/><axis xyz="0 0 1"/>
    <limit lower="-5" upper="5" velocity="1"/></joint>
</robot>
"""


def probe_robot(radius_m: float = 0.02) -> planner.Robot:
    """A free-floating sphere (three prismatic joints) for collision tests with known geometry."""
    model = planner.parse_urdf_string(PROBE_URDF.format(radius=radius_m))
    return planner.Robot("probe", model, {}, None, {}, 0.0, None)


_SIM_NAMES = itertools.count()


def open_sim_bus(ids=(1, 2, 3), model: str = "XM430-W350", protocol: float = 2.0, clock=None,
                 **kw):  # type: ignore[no-untyped-def]
    """A simulated bus with servos ``ids`` of ``model`` on simulated time, and the driver's bus open on it."""
    clock = clock or ManualClock()
    simbus = sim.SimBus([(i, model) for i in ids], protocol, clock=clock, **kw)
    url = sim.register(f"test{next(_SIM_NAMES)}", simbus)
    bus = DynamixelBus(url, protocol, 1_000_000, models={i: model for i in ids}, retries=2).open()
    return simbus, bus, clock
