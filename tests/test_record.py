"""Kinesthetic teaching: a scripted hand moves the released servos of the simulated bus; the clip joins the database."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

import sim
from blendwalk.config import load_robot_config
from blendwalk.databases import ACTIONS_DIR, load_action_database
from blendwalk.record import hand_travel_m, load_recorded_clip, record_clip, save_recorded_clip
from drivers import DynamixelBus, Item, ManualClock
from tests.test_cli import _serve, one_clear_line, run


def test_a_taught_motion_is_recorded_and_joins_the_database(tmp_path: Path) -> None:
    cfg = load_robot_config("bw_humanoid")
    robot, smap = cfg.robot, cfg.servo_map
    clock = ManualClock()
    simbus = sim.SimBus([(s.id, s.model.name) for s in smap.servos], smap.bus.protocol, smap.bus.baud_rate,
                        clock=clock)
    bus = DynamixelBus(sim.register("teach", simbus), smap.bus.protocol, smap.bus.baud_rate,
                       models={s.id: s.model.name for s in smap.servos}).open()
    arm = robot.arm("right")
    bus.torque([s.id for s in smap.servos], True)
    # the person's hand: raises the right shoulder and bends the elbow with a bell-shaped speed profile
    taught = {"r_sho_pitch": 1.0, "r_el": 0.8}

    def hand(k: int, t: float) -> None:
        u = min(t / 1.5, 1.0)
        s = u * u * u * (10 - 15 * u + 6 * u * u)
        for joint, amplitude in taught.items():
            spec = smap.by_joint(joint)
            servo = simbus.servos[spec.id]
            assert servo.raw_item(Item.TORQUE_ENABLE) == 0  # released while recording
            servo.position = float(spec.rad_to_tick(amplitude * s))

    try:
        clip = record_clip(bus, smap, robot, list(arm.joint_names), 2.0, 25.0, clock, on_sample=hand)
        held = {j: simbus.servos[smap.by_joint(j).id].raw_item(Item.TORQUE_ENABLE) for j in arm.joint_names}
    finally:
        bus.close()
        sim.unregister("teach")
    assert all(v == 1 for v in held.values())  # holding again after the recording
    assert clip.q_rad.shape == (51, robot.tree.n_q) and clip.frame_time_s == 0.04
    for joint, amplitude in taught.items():
        j = robot.joint_names.index(joint)
        assert abs(clip.q_rad[-1, j] - amplitude) < 0.01 and abs(clip.q_rad[0, j]) < 0.01
    assert hand_travel_m(robot, clip, "right") > 0.05
    # into a copy of the press examples: the database rebuilds with one example more
    folder = tmp_path / "actions"
    shutil.copytree(ACTIONS_DIR / "press", folder / "press")
    before = load_action_database(robot, "press", "right", folder=folder, cache_dir=None).n_examples
    path = save_recorded_clip(folder / "press" / "taught_01.robot.npz", clip)
    assert load_recorded_clip(path).released == tuple(arm.joint_names)
    db = load_action_database(robot, "press", "right", folder=folder, cache_dir=None)
    assert db.n_examples == before + 1 and "taught_01" in db.example_names


def test_record_through_the_cli_on_a_backdriven_pty_simulator(tmp_path: Path) -> None:
    cfg = load_robot_config("bw_humanoid")
    robot = cfg.robot
    t = np.linspace(0.0, 1.0, 26)
    q = np.tile(robot.home(), (len(t), 1))
    u = np.clip(t / 0.8, 0, 1)
    q[:, robot.joint_names.index("r_sho_pitch")] = 1.0 * u * u * (3 - 2 * u)  # the person raises the arm
    from blendwalk.record import RecordedClip

    guide = save_recorded_clip(tmp_path / "guide.robot.npz",
                               RecordedClip(robot.name, tuple(robot.joint_names), t, q, ("r_sho_pitch",)))
    folder = tmp_path / "actions"
    shutil.copytree(ACTIONS_DIR / "point", folder / "point")
    server, device = _serve("bw_humanoid", "--backdrive", str(guide))
    try:
        proc = run("record", "point", "--port", device, "--seconds", "1.2", "--rate", "25", "--yes", "--name", "t1",
                   "--out", str(folder), "--quiet")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "the point database now has 81 examples" in proc.stdout, proc.stdout
        rec = load_recorded_clip(folder / "point" / "t1.robot.npz")
        assert abs(rec.q_rad[-1, robot.joint_names.index("r_sho_pitch")] - 1.0) < 0.02
        again = one_clear_line(run("record", "point", "--port", device, "--yes", "--name", "t1", "--out", str(folder)))
        assert "exists" in again
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_record_on_the_pty_simulator_refuses_when_nothing_was_taught(tmp_path: Path) -> None:
    server, device = _serve("bw_humanoid")
    try:
        no_yes = one_clear_line(run("record", "press", "--port", device, "--seconds", "0.2", "--out", str(tmp_path)))
        assert "refusing to release torque without confirmation" in no_yes
        line = one_clear_line(run("record", "press", "--port", device, "--seconds", "0.4", "--rate", "20", "--yes",
                                  "--out", str(tmp_path), "--quiet"))
        assert "nothing was taught, nothing saved" in line
        assert not list(tmp_path.rglob("*.robot.npz"))
        bad = one_clear_line(run("record", "wave", "--port", device, "--yes"))
        assert "unknown action 'wave'" in bad
    finally:
        server.terminate()
        server.wait(timeout=10)
