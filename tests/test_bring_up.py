"""Bring up your own robot: `robot init` from a maker's xacro, `calibrate` on the simulated bus with a simulated
person, `check --port` against servos that differ from the map."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

import planner
import sim
from blendwalk.calibrate import calibrate, state_path_for
from blendwalk.cli import main
from blendwalk.config import CONFIG_DIR, load_robot_config
from blendwalk.dryrun import dry_run
from blendwalk.errors import UserError
from blendwalk.robot_init import init_robot
from drivers import DynamixelBus, Item, ManualClock

SHARED = Path(__file__).resolve().parents[2] / "shared"
OP3_XACRO = SHARED / "robots" / "robotis_op3_description" / "urdf" / "robotis_op3.urdf.xacro"


@pytest.fixture(scope="module")
def op3_init(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    return init_robot(OP3_XACRO, tmp_path_factory.mktemp("op3"))


def test_robot_init_reads_the_makers_op3_xacro(op3_init) -> None:  # type: ignore[no-untyped-def]
    robot = planner.load_robot(op3_init.robot_toml)
    assert set(robot.arms) == {"left", "right"} and set(robot.legs) == {"left", "right"} and robot.head is not None
    assert robot.arm("right").joint_names == ("r_sho_pitch", "r_sho_roll", "r_el")
    assert robot.legs["left"].joint_names[3] == "l_knee"
    text = "\n".join(op3_init.decided)
    for mesh in ("body.stl", "ll2.stl", "ll5.stl", "rl2.stl", "rl5.stl"):  # the missing ones, boxed and named
        assert mesh in text
    assert op3_init.undecided == ()
    # the home posture hangs the arms down: each hand well below its shoulder
    poses = robot.tree.fk(robot.home())
    for arm in robot.arms.values():
        shoulder = poses[robot.shoulder_centre_link(arm.name), :3, 3]
        tip = poses[arm.end_effector_link, :3, 3]
        assert shoulder[2] - tip[2] > 0.8 * np.linalg.norm(tip - shoulder)
    # the soles are on the floor at home, and the legs have the closed-form IK (axes meeting only as lines)
    soles = robot.tree.fk(robot.home(), robot.base_pose())[[leg.sole_link for leg in robot.legs.values()], 2, 3]
    assert np.allclose(soles, 0.0, atol=1e-4)
    for name in robot.legs:
        g = planner.leg_geometry(robot, name)
        assert 0.10 < g.thigh_m < 0.12 and 0.10 < g.shank_m < 0.12


def test_robot_init_then_check_and_plan_a_shipped_scene(op3_init, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    toml = str(op3_init.robot_toml)
    assert main(["check", toml]) == 0 and ": OK" in capsys.readouterr().out
    plan = tmp_path / "ls.npz"
    assert main(["plan", "light_switch", "--robot", toml, "--out", str(plan), "--quiet", "--time-limit", "20"]) == 0
    assert "press with the right arm planned" in capsys.readouterr().out and plan.is_file()


def _refusal(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """The one line a refused command prints (exit 2)."""
    assert main(list(argv)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_robot_init_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "o")
    assert "no such file" in _refusal(capsys, "robot", "init", "--urdf", str(tmp_path / "nope.urdf"), "--out", out)
    copy = tmp_path / "urdf"
    shutil.copytree(OP3_XACRO.parent, copy)  # away from its package.xml: $(find op3_description) is unknown
    assert "--package-dir op3_description=DIR" in _refusal(capsys, "robot", "init", "--urdf",
                                                           str(copy / OP3_XACRO.name), "--out", out)
    ids = tmp_path / "ids.toml"
    ids.write_text("l_hip_yaw = 1\n", encoding="utf-8")
    assert "no ID for" in _refusal(capsys, "robot", "init", "--urdf", str(OP3_XACRO), "--ids", str(ids), "--out", out)
    assert "NAME=DIR" in _refusal(capsys, "robot", "init", "--urdf", str(OP3_XACRO), "--package-dir", "x", "--out", out)


# -- calibrate --------------------------------------------------------------------------------------------------
class SimulatedPerson:
    """Holds the robot in its reference posture, watches the joints (through the servos' true mounting) and
    answers; says no for the joints in ``refuse``."""

    def __init__(self, simbus: sim.SimBus, cfg, truth: dict[str, tuple[int, int]], refuse: tuple[str, ...] = ()):  # type: ignore[no-untyped-def]
        self.simbus, self.cfg, self.truth, self.refuse = simbus, cfg, truth, refuse
        self.q_ref = cfg.robot.home()
        self.asked: list[str] = []

    def true_tick(self, joint: str, angle_rad: float) -> float:
        spec = self.cfg.servo_map.by_joint(joint)
        off, d = self.truth[joint]
        return spec.model.center_tick + off + d * angle_rad / spec.model.rad_per_tick

    def true_angle(self, joint: str) -> float:
        spec = self.cfg.servo_map.by_joint(joint)
        off, d = self.truth[joint]
        return d * (self.simbus.servos[spec.id].position - spec.model.center_tick - off) * spec.model.rad_per_tick

    def ready(self, posture: str) -> bool:
        for spec in self.cfg.servo_map.servos:
            self.simbus.servos[spec.id].move_by_hand(self.true_tick(spec.joint, self.q_ref[
                self.cfg.robot.tree.joint_index(spec.joint)]))
        return True

    def go_ahead(self, joint: str, servo_id: int, delta_deg: float) -> bool:
        self.asked.append(joint)
        return joint not in self.refuse

    def moved_positive(self, joint: str, picture: Path | None) -> bool | None:
        return self.true_angle(joint) > self.q_ref[self.cfg.robot.tree.joint_index(joint)]

    def turn_by_hand(self, joint: str, picture: Path | None) -> bool:
        self.asked.append(joint)
        if joint in self.refuse:
            return False
        angle = self.q_ref[self.cfg.robot.tree.joint_index(joint)] + math.radians(4.0)
        self.simbus.servos[self.cfg.servo_map.by_joint(joint).id].move_by_hand(self.true_tick(joint, angle))
        return True


def _robot_copy(tmp_path: Path, name: str = "bw_upper") -> Path:
    for suffix in (".toml", ".urdf"):
        shutil.copy(CONFIG_DIR / "robots" / f"{name}{suffix}", tmp_path / f"{name}{suffix}")
    return tmp_path / f"{name}.toml"


def _bus(cfg, name: str, skip: tuple[int, ...] = ()):  # type: ignore[no-untyped-def]
    smap = cfg.servo_map
    clock = ManualClock()
    simbus = sim.SimBus([(s.id, s.model.name) for s in smap.servos if s.id not in skip], smap.bus.protocol,
                        smap.bus.baud_rate, clock=clock)
    bus = DynamixelBus(sim.register(name, simbus), smap.bus.protocol, smap.bus.baud_rate,
                       models={s.id: s.model.name for s in smap.servos}).open()
    return bus, simbus, clock


def _tracking_error_rad(cfg, truth: dict[str, tuple[int, int]]) -> float:  # type: ignore[no-untyped-def]
    """A dry run of an arm motion through ``cfg``'s servo map, on a body whose servos are mounted as ``truth``
    says: the largest gap between the joint angles the body reached and the plan's."""
    robot = cfg.robot
    times = np.linspace(0.0, 2.0, 201)
    q = np.tile(robot.home(), (len(times), 1))
    s = 0.5 - 0.5 * np.cos(np.pi * times / 2.0)
    for joint, amplitude in (("r_sho_pitch", 0.9), ("r_el", 0.7), ("l_sho_roll", 0.5)):
        q[:, robot.tree.joint_index(joint)] += amplitude * s
    motors = {sp.joint: sim.motor_spec(sp.model.name) for sp in cfg.servo_map.servos}
    body = sim.build_body(robot, motors, None)
    servos = [sim.TwinServo(sp.id, sp.joint, sp.model.name, *truth[sp.joint]) for sp in cfg.servo_map.servos]
    twin = sim.PhysicsTwin(body, servos, q[0], sim.on_the_floor(robot, q[0], robot.base_pose()))
    result = dry_run(times, q, robot.joint_names, cfg.servo_map, twin=twin)
    tr = twin.trace.arrays()
    t = tr["t_s"] - tr["t_s"][0]
    planned = np.stack([np.interp(t, times * result.scaling.stretch, q[:, k]) for k in range(q.shape[1])], axis=1)
    settled = t > 0.3  # the first moments: the body settles on its stand
    return float(np.max(np.abs(tr["q_rad"][settled] - planned[settled])))


def test_calibrate_measures_wrong_offsets_and_directions(tmp_path: Path) -> None:
    toml = _robot_copy(tmp_path)
    cfg = load_robot_config(toml)
    rng = np.random.default_rng(7)
    truth = {}
    for s in cfg.servo_map.servos:  # a horn a few teeth off, within what keeps the joint's range on the servo's ticks
        m = s.model
        reach = max(abs(s.min_position_rad), abs(s.max_position_rad)) / m.rad_per_tick
        slack = int(min(60, m.center_tick - reach, m.max_tick - m.center_tick - reach))
        truth[s.joint] = (int(rng.integers(-slack, slack + 1)), int(rng.choice([-1, 1])))
    bus, simbus, clock = _bus(cfg, "calibrate")
    try:
        person = SimulatedPerson(simbus, cfg, truth)
        report = calibrate(bus, cfg, person, clock, pictures=tmp_path / "pictures")
    finally:
        bus.close()
        sim.unregister("calibrate")
    assert report.unmeasured == ()
    assert {j.outcome for j in report.joints} == {"driven", "by hand"}  # the elbows sit at a limit at home
    assert (tmp_path / "pictures" / "r_el.png").is_file()
    calibrated = load_robot_config(toml)
    for spec in calibrated.servo_map.servos:
        assert (spec.zero_offset_ticks, spec.direction) == truth[spec.joint], spec.joint
    # with the written map a dry run tracks the plan on a body mounted that way as well as the shipped robot's map
    # tracks it on a body mounted as that map says; with the map before calibration it does not
    shipped = _tracking_error_rad(cfg, {s.joint: (s.zero_offset_ticks, s.direction) for s in cfg.servo_map.servos})
    assert _tracking_error_rad(calibrated, truth) < shipped + 0.01
    assert _tracking_error_rad(cfg, truth) > shipped + 0.1
    assert "measured by blendwalk calibrate" in toml.read_text(encoding="utf-8")


def test_calibrate_refuses_and_resumes(tmp_path: Path) -> None:
    toml = _robot_copy(tmp_path)
    cfg = load_robot_config(toml)
    truth = {s.joint: (40, -1) for s in cfg.servo_map.servos}
    # a servo that does not answer: nothing is written
    bus, simbus, clock = _bus(cfg, "silent", skip=(cfg.servo_map.by_joint("r_el").id,))
    try:
        with pytest.raises(UserError, match=r"r_el\) does not answer"):
            calibrate(bus, cfg, SimulatedPerson(simbus, cfg, truth), clock)
    finally:
        bus.close()
        sim.unregister("silent")
    assert not state_path_for(toml).exists()
    # a person who says no for r_sho_pitch, and a turn so large that the shoulder rolls would hit the body
    bus, simbus, clock = _bus(cfg, "refuse")
    try:
        person = SimulatedPerson(simbus, cfg, truth, refuse=("r_sho_pitch",))
        before = simbus.servos[cfg.servo_map.by_joint("r_sho_pitch").id].raw_item(Item.GOAL_POSITION)
        report = calibrate(bus, cfg, person, clock, delta_rad=math.radians(40.0))
        outcome = {j.joint: j.outcome for j in report.joints}
        assert outcome["r_sho_pitch"] == "declined"
        assert simbus.servos[cfg.servo_map.by_joint("r_sho_pitch").id].raw_item(Item.GOAL_POSITION) == before
        assert outcome["r_sho_roll"].startswith("refused:") and "would touch" in outcome["r_sho_roll"]
        assert "r_sho_roll" not in person.asked  # refused before asking: never moved
        # run again: resumes (no offsets re-read), asks only what is left, and the person now agrees
        person2 = SimulatedPerson(simbus, cfg, truth)
        again = calibrate(bus, cfg, person2, clock, joints=["r_sho_pitch"])
        assert person2.asked == ["r_sho_pitch"]
        assert {j.joint: j.outcome for j in again.joints}["r_sho_pitch"] == "driven"
    finally:
        bus.close()
        sim.unregister("refuse")
    assert load_robot_config(toml).servo_map.by_joint("r_sho_pitch").direction == -1


def test_check_port_names_every_difference(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = _robot_copy(tmp_path)
    cfg = load_robot_config(toml)
    smap = cfg.servo_map
    simbus = sim.SimBus([(s.id, s.model.name) for s in smap.servos], smap.bus.protocol, smap.bus.baud_rate,
                        clock=ManualClock())
    url = sim.register("checkport", simbus)
    try:
        assert main(["check", str(toml), "--port", url]) == 0
        assert "match the servo map" in capsys.readouterr().out
        el, sho, roll = (smap.by_joint(j).id for j in ("r_el", "r_sho_pitch", "l_sho_roll"))
        simbus.servos[el].write_item(Item.OPERATING_MODE, 1)  # velocity control
        simbus.servos[sho].write_item(Item.MAX_POSITION_LIMIT, 2100)  # narrower than the map
        simbus.servos[roll].write_item(Item.BAUD_RATE, 1)  # now at 57600 baud
        assert main(["check", str(toml), "--port", url]) == 1
        out = capsys.readouterr().out
    finally:
        sim.unregister("checkport")
    assert f"servo {el} (r_el): operating mode 1" in out and "set Operating Mode (item 11) to 3" in out
    assert f"servo {sho} (r_sho_pitch): the servo map allows ticks" in out and "firmware stops at" in out
    assert f"servo {roll} (l_sho_roll) answers at 57600 baud" in out


def test_robot_init_scans_the_bus_and_takes_other_servo_series(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    # the OP3's 20 servos on a bus: IDs and models come from the scan
    simbus = sim.SimBus([(i, "XM430-W350") for i in range(1, 21)], 2.0, 2_000_000, clock=ManualClock())
    url = sim.register("init-scan", simbus)
    try:
        assert main(["robot", "init", "--urdf", str(OP3_XACRO), "--out", str(tmp_path / "op3"), "--port", url,
                     "--baud", "2000000", "--last-id", "24"]) == 0
    finally:
        sim.unregister("init-scan")
    assert "found 20 servos" in capsys.readouterr().out
    cfg = load_robot_config(tmp_path / "op3" / "robotis_op3.toml")
    assert cfg.servo_map.bus.baud_rate == 2_000_000 and sorted(cfg.servo_map.ids) == list(range(1, 21))
    # another maker's arm pair on Protocol 1.0 AX-12A servos (300 degrees of travel): limits within the servo's
    upper = init_robot(CONFIG_DIR / "robots" / "bw_upper.urdf", tmp_path / "ax", name="ax_upper", model="AX-12A")
    ax = load_robot_config(upper.robot_toml)
    assert ax.servo_map.bus.protocol == 1.0 and {s.model.name for s in ax.servo_map.servos} == {"AX-12A"}
    assert all(-math.radians(150) <= s.min_position_rad < s.max_position_rad <= math.radians(150)
               for s in ax.servo_map.servos)
    assert set(ax.robot.arms) == {"left", "right"} and not ax.robot.legged


def test_robot_init_turns_a_urdf_that_is_not_z_up_upright(tmp_path: Path) -> None:
    # bw_humanoid's URDF under a root link turned so that its up is the root's -Y and its left the root's +X (as
    # a SolidWorks export often has it), mesh-less: robot init must turn it back
    text = (CONFIG_DIR / "robots" / "bw_humanoid.urdf").read_text(encoding="utf-8")
    original_root = planner.parse_urdf(CONFIG_DIR / "robots" / "bw_humanoid.urdf").root
    wrapper = ('<link name="cad_root"/><joint name="cad_fixed" type="fixed"><origin xyz="0 0 0" '
               f'rpy="{-math.pi / 2} 0 {math.pi / 2}"/><parent link="cad_root"/><child link="{original_root}"/></joint>')
    urdf = tmp_path / "tilted.urdf"
    urdf.write_text(text.replace("</robot>", wrapper + "</robot>"), encoding="utf-8")
    result = init_robot(urdf, tmp_path / "out", name="tilted")
    assert any("turned upright" in line for line in result.decided), result.decided
    robot = planner.load_robot(result.robot_toml)
    assert robot.legged and set(robot.arms) == {"left", "right"}
    poses = robot.tree.fk(robot.home(), robot.base_pose())
    assert np.allclose(poses[[leg.sole_link for leg in robot.legs.values()], 2, 3], 0.0, atol=1e-4)
    assert poses[robot.arm("left").end_effector_link, 1, 3] > 0 > poses[robot.arm("right").end_effector_link, 1, 3]
    for name in robot.legs:
        planner.leg_geometry(robot, name)  # upright again: the closed form holds
