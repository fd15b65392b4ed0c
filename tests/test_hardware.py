"""The hardware path: protocol framing, the simulated bus, the drivers, the streamer's safety invariants."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sim
from drivers import (
    BaudRateError,
    CommError,
    DynamixelBus,
    HardwareError,
    Item,
    PortError,
    ServoError,
    ServoLimits,
    Streamer,
    StreamHooks,
    latency_warning,
)
from retarget import load_servo_map
from retarget.errors import RetargetError
from retarget.servo_mapping import ServoTrajectory, to_servo_trajectory
from sim import protocol as pr
from tests.conftest import ROBOTS, ROOT, open_sim_bus

XM = "XM430-W350"


# -- framing ---------------------------------------------------------------------------------------

def test_crc_and_checksum_vectors() -> None:
    assert pr.crc16(b"123456789") == 0xFEE8
    ping = pr.build_p2(1, pr.INST.PING)
    assert ping == bytes.fromhex("ff ff fd 00 01 03 00 01 19 4e")
    assert pr.build_p1(1, pr.INST.PING) == bytes.fromhex("ff ff 01 02 01 fb")


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_driver_crc_equals_the_sdks_and_the_simulators(data: bytes, initial: int) -> None:
    from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler

    from drivers.bus import _Protocol2Handler
    ours = _Protocol2Handler().updateCRC(initial, list(data), len(data))
    assert ours == Protocol2PacketHandler().updateCRC(initial, list(data), len(data))
    assert ours == pr.crc16(data, initial)


@given(st.binary(max_size=64))
def test_stuffing_round_trip(data: bytes) -> None:
    stuffed = pr.stuff(data)
    assert b"\xff\xff\xfd\xfd" in stuffed or b"\xff\xff\xfd" not in data
    assert pr.unstuff(stuffed) == data
    packet = pr.build_p2(7, pr.INST.WRITE, data)
    parsed, used, ok = pr.parse_p2(bytearray(packet))
    assert ok and used == len(packet) and parsed is not None and parsed.params == data


# -- helpers ---------------------------------------------------------------------------------------

_bus = open_sim_bus


# -- the bus over the simulator ------------------------------------------------------------------------

def test_scan_read_write_and_group_io() -> None:
    simbus, bus, clock = _bus()
    found = bus.scan(range(0, 5))
    assert sorted(found) == [1, 2, 3] and found[2].model == XM and found[2].model_number == 1020
    bus.torque([1, 2, 3], True)
    bus.set_profile([1, 2, 3], velocity=100, acceleration=20)
    bus.sync_write_goals({1: 2100, 2: 2200, 3: 1900})
    clock.sleep_until(3.0)
    for fast in (True, False):
        state = bus.read_items([1, 2, 3], [Item.PRESENT_POSITION, Item.PRESENT_VELOCITY], fast=fast)
        assert abs(state[2][Item.PRESENT_POSITION] - 2200) <= 1 and state[1][Item.PRESENT_VELOCITY] == 0
    assert bus.read(1, Item.MOVING) == 0
    assert bus.read(3, Item.PRESENT_TEMPERATURE) >= 30
    with pytest.raises(ServoError, match="servo 1.*not available"):  # EEPROM: torque must be off
        bus.set_return_delay([1], 0)
    bus.torque([1], False)
    bus.set_return_delay([1], 0)
    assert bus.read(1, Item.RETURN_DELAY_TIME) == 0


def test_protocol_1_ax12a() -> None:
    simbus, bus, clock = _bus(ids=(4, 5), model="AX-12A", protocol=1.0)
    assert bus.ping(4).model == "AX-12A"
    bus.torque([4, 5], True)
    bus.sync_write_goals({4: 600, 5: 400})
    clock.sleep_until(2.0)
    state = bus.read_items([4, 5], [Item.PRESENT_POSITION])  # one read per servo on Protocol 1
    assert abs(state[4][Item.PRESENT_POSITION] - 600) <= 1 and abs(state[5][Item.PRESENT_POSITION] - 400) <= 1


def test_refuses_baud_rates_the_sdk_cannot_set() -> None:
    simbus = sim.SimBus([(1, XM)])
    url = sim.register("baud", simbus)
    with pytest.raises(BaudRateError, match="4500000 baud; choose one of .*4000000"):
        DynamixelBus(url, 2.0, 4_500_000).open()


def test_absent_port_is_a_port_error() -> None:
    with pytest.raises(PortError, match="cannot open /dev/ttyNOPE"):
        DynamixelBus("/dev/ttyNOPE", 2.0, 1_000_000).open()


def test_missed_status_is_retried_then_a_typed_error() -> None:
    simbus, bus, _ = _bus(seed=3)
    simbus.faults.drop_status_rate = 0.3
    for _ in range(10):
        assert bus.read(1, Item.MODEL_NUMBER) == 1020
    assert bus.retry_count > 0
    simbus.faults.drop_status_rate = 1.0
    with pytest.raises(CommError) as info:
        bus.read(2, Item.PRESENT_POSITION)
    assert info.value.servo_id == 2 and "no status packet" in info.value.sdk_result
    simbus.faults.drop_status_rate = 0.0
    simbus.faults.corrupt_status_rate = 1.0
    with pytest.raises(CommError, match="servo 3.*(corrupt|Incorrect)"):
        bus.read(3, Item.PRESENT_POSITION)


def test_silent_servo_and_vanishing_port() -> None:
    simbus, bus, _ = _bus()
    simbus.set_silent(2)
    with pytest.raises(CommError) as info:
        bus.read_items([1, 2, 3], [Item.PRESENT_POSITION], fast=False)
    assert info.value.servo_id == 2
    simbus.faults.vanished = True
    with pytest.raises(PortError, match="port failed"):
        bus.read(1, Item.PRESENT_POSITION)


def test_watchdog_trips_when_the_host_goes_quiet() -> None:
    simbus, bus, clock = _bus(ids=(1,))
    bus.torque([1], True)
    bus.set_watchdog([1], 100)
    bus.sync_write_goals({1: 3000})
    clock.sleep_until(clock.now() + 0.05)
    simbus.advance()
    clock.sleep_until(clock.now() + 0.5)  # the host is silent for 0.5 s
    simbus.advance()
    servo = simbus.servos[1]
    assert servo.read_item(Item.BUS_WATCHDOG) == 0xFF
    stopped_at = servo.read_item(Item.PRESENT_POSITION)
    assert stopped_at < 2990
    bus.sync_write_goals({1: 3000})  # refused while tripped
    clock.sleep_until(clock.now() + 1.0)
    simbus.advance()
    assert abs(servo.read_item(Item.PRESENT_POSITION) - stopped_at) <= 30  # settles where it was stopped


def test_standalone_sdk_script_against_the_pty_server() -> None:
    server = subprocess.Popen([sys.executable, "-m", "blendwalk", "sim", "serve", "--robot", "bw_upper"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert server.stdout is not None
        server.stdout.readline()
        device = server.stdout.readline().strip()
        assert device.startswith("/dev/")
        script = Path(__file__).parent / "data" / "sdk_standalone.py"
        proc = subprocess.run([sys.executable, str(script), device, "1000000", "1", "2", "9"], capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "[ID:009] ping succeeded, model number 1060" in proc.stdout
        line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("present positions:"))
        present = dict(tuple(int(v) for v in pair.split(":")) for pair in line.split(":", 1)[1].split())
        assert all(abs(present[i] - (2048 + 40 * i)) <= 2 for i in (1, 2, 9)), line
    finally:
        server.terminate()
        server.wait(timeout=10)


# -- servo mapping --------------------------------------------------------------------------------------

def test_radians_to_ticks_and_time_scaling(humanoid) -> None:  # type: ignore[no-untyped-def]
    smap = load_servo_map(ROBOTS / "bw_humanoid.toml")
    spec = smap.by_joint("r_el")
    assert spec.rad_to_tick(0.0) == 2048 and spec.rad_to_tick(math.pi / 2) == 3072
    assert abs(spec.tick_to_rad(spec.rad_to_tick(1.234)) - 1.234) < spec.model.rad_per_tick
    names = list(humanoid.joint_names)
    el, pan = names.index("r_el"), names.index("head_pan")
    t = np.linspace(0.0, 0.5, 51)
    q = np.repeat(humanoid.home()[None], 51, axis=0)
    q[:, el] = 0.1 + 2.0 * (1 - np.cos(np.pi * t / 0.5)) / 2  # 2 rad in 0.5 s: too fast for 4 rad/s
    traj, scaling = to_servo_trajectory(t, q, names, smap)
    assert scaling.stretch > 1.0 and scaling.limiting_joint == "r_el"
    v = np.abs(np.diff(q[:, el]) / np.diff(traj.times_s))
    assert v.max() <= spec.max_velocity_rad_s + 1e-9
    assert traj.ids == smap.ids and traj.joints[traj.ids.index(spec.id)] == "r_el"
    bad = q.copy()
    bad[20, pan] = 3.0  # beyond the head pan's limits
    with pytest.raises(RetargetError, match="'head_pan' leaves its servo limits .* at t=0.200 s"):
        to_servo_trajectory(t, bad, names, smap)


# -- the streamer ---------------------------------------------------------------------------------------------

LIMITS = [ServoLimits(i, 1000, 3000, 1500.0) for i in (1, 2, 3)]


def _check_invariants(simbus: sim.SimBus, limits: list[ServoLimits], rate_hz: float, start: dict[int, int]) -> None:
    by_id = {lim.id: lim for lim in limits}
    last = dict(start)
    for _, dxl_id, goal in simbus.goal_log:
        lim = by_id[dxl_id]
        assert lim.min_tick <= goal <= lim.max_tick
        assert abs(goal - last[dxl_id]) <= max(1, math.floor(lim.max_ticks_per_s / rate_hz))
        last[dxl_id] = goal


def test_streamer_plays_and_releases_torque() -> None:
    simbus, bus, clock = _bus()
    events = []
    hooks = StreamHooks(on_event=lambda t, kind, data: events.append(kind))
    streamer = Streamer(bus, LIMITS, 100.0, clock=clock, hooks=hooks)
    t = np.linspace(0, 1.0, 21)
    goals = np.stack([2048 + 500 * np.sin(2 * t)] * 3, axis=1)
    report = streamer.play(ServoTrajectory(t, (1, 2, 3), goals))
    assert report.completed and report.torque_on_exit == "released" and report.missed_cycles == 0
    assert 100 <= report.cycles <= 104
    assert all(simbus.servos[i].read_item(Item.TORQUE_ENABLE) == 0 for i in (1, 2, 3))
    assert {"start", "watchdog_armed", "trajectory_start", "trajectory_end", "stop"} <= set(events)
    assert np.allclose(report.periods_s[5:], 0.01)  # a fixed rate: no drift
    _check_invariants(simbus, LIMITS, 100.0, {i: 2048 for i in (1, 2, 3)})


@pytest.mark.parametrize("on_fault", ["release", "hold"])
def test_torque_on_an_interruption_follows_the_fault_policy(on_fault: str) -> None:
    simbus, bus, clock = _bus()
    calls = {"n": 0}

    def interrupt_after_ten(t: float, goals: object) -> None:
        calls["n"] += 1
        if calls["n"] == 10:
            raise KeyboardInterrupt

    streamer = Streamer(bus, LIMITS, 100.0, clock=clock, on_exit="hold" if on_fault == "release" else "release",
                        on_fault=on_fault, hooks=StreamHooks(on_command=interrupt_after_ten))
    t = np.linspace(0, 1.0, 11)
    report = streamer.play(ServoTrajectory(t, (1, 2, 3), np.full((11, 3), 2500.0)))
    assert not report.completed and report.stopped_reason == "interrupted (Ctrl-C)"
    torque = [simbus.servos[i].read_item(Item.TORQUE_ENABLE) for i in (1, 2, 3)]
    assert torque == ([0, 0, 0] if on_fault == "release" else [1, 1, 1])
    assert all(simbus.servos[i].read_item(Item.BUS_WATCHDOG) == 0 for i in (1, 2, 3))


def test_hardware_error_stops_safely_with_an_event() -> None:
    simbus, bus, clock = _bus()
    events: list[tuple[str, dict]] = []
    cycles = {"n": 0}

    def overload_later(t: float, goals: object) -> None:
        cycles["n"] += 1
        if cycles["n"] == 15:
            simbus.inject_hardware_error(2, HardwareError.OVERLOAD)

    streamer = Streamer(bus, LIMITS, 100.0, clock=clock, error_check_every=5,
                        hooks=StreamHooks(on_command=overload_later,
                                          on_event=lambda t, k, d: events.append((k, dict(d)))))
    t = np.linspace(0, 1.0, 11)
    report = streamer.play(ServoTrajectory(t, (1, 2, 3), np.full((11, 3), 2300.0)))
    assert not report.completed and "hardware error" in report.stopped_reason and "servo 2" in report.stopped_reason
    assert "OVERLOAD" in report.stopped_reason
    assert report.cycles <= 20
    assert events[-1][0] == "stop" and "hardware error" in events[-1][1]["reason"]


def test_vanishing_port_mid_stream_stops_with_a_reason() -> None:
    simbus, bus, clock = _bus()
    n = {"k": 0}

    def unplug(t: float, goals: object) -> None:
        n["k"] += 1
        if n["k"] == 7:
            simbus.faults.vanished = True

    report = Streamer(bus, LIMITS, 100.0, clock=clock, hooks=StreamHooks(on_command=unplug)).play(
        ServoTrajectory(np.array([0.0, 1.0]), (1, 2, 3), np.full((2, 3), 2100.0)))
    assert not report.completed and report.stopped_reason.startswith("bus error")
    assert report.torque_on_exit.startswith("unknown")


def test_safe_start_ramps_slowly_from_the_present_pose() -> None:
    simbus, bus, clock = _bus(ids=(1,))
    lim = [ServoLimits(1, 0, 4095, 1000.0)]
    report = Streamer(bus, lim, 100.0, clock=clock, start_speed_share=0.2).play(
        ServoTrajectory(np.array([0.0, 0.1]), (1,), np.array([[3048.0], [3048.0]])))
    assert report.completed
    steps = np.diff([2048] + [g for _, _, g in simbus.goal_log])
    assert np.abs(steps[:report.start_cycles]).max() <= 2  # 20 % of 10 ticks per cycle
    assert report.start_cycles >= 450


finite_or_bogus = st.one_of(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
                            st.sampled_from([math.nan, math.inf, -math.inf, 2048.0]))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(samples=st.lists(st.lists(finite_or_bogus, min_size=2, max_size=2), min_size=2, max_size=12),
       below=st.integers(0, 400), above=st.integers(0, 400), speed=st.floats(400.0, 5000.0),
       rate=st.sampled_from([50.0, 100.0, 200.0]), duration=st.floats(0.05, 0.4))
def test_property_no_goal_outside_limits_or_above_the_velocity_limit(samples, below, above, speed, rate,
                                                                     duration) -> None:  # type: ignore[no-untyped-def]
    """Random (and bogus: NaN, inf, far out of range) goals never reach the servos outside the limits
    or faster than the velocity limit. The servos start at tick 2048, inside their limits."""
    simbus, bus, clock = _bus(ids=(1, 2))
    limits = [ServoLimits(1, 2048 - below, 2048 + above, speed), ServoLimits(2, 2048 - above, 2048 + below, speed / 2)]
    goals = np.array(samples, dtype=float)
    times = np.linspace(0.0, duration, len(goals))
    streamer = Streamer(bus, limits, rate, clock=clock, watchdog_ms=0, read_every=3, error_check_every=0,
                        start_speed_share=1.0)
    report = streamer.play(ServoTrajectory(times, (1, 2), goals))
    assert report.completed
    assert simbus.goal_log  # the test saw commands
    _check_invariants(simbus, limits, rate, {1: 2048, 2: 2048})


def test_refuses_to_start_outside_the_limits() -> None:
    simbus, bus, clock = _bus(ids=(1,))
    report = Streamer(bus, [ServoLimits(1, 0, 1000, 2000.0)], 100.0, clock=clock).play(
        ServoTrajectory(np.array([0.0, 1.0]), (1,), np.array([[500.0], [500.0]])))
    assert not report.completed and "servo 1 is at tick 2048, outside its limits [0, 1000]" in report.stopped_reason
    assert simbus.goal_log == [] and simbus.servos[1].read_item(Item.TORQUE_ENABLE) == 0


def test_latency_timer_warning(tmp_path: Path) -> None:
    dev = tmp_path / "ttyUSB7"
    dev.mkdir()
    (dev / "latency_timer").write_text("16\n")
    text = latency_warning("/dev/ttyUSB7", tmp_path)
    assert text is not None and "16 ms" in text and "echo 1 | sudo tee" in text
    (dev / "latency_timer").write_text("1\n")
    assert latency_warning("/dev/ttyUSB7", tmp_path) is None
    assert latency_warning("blendwalksim://x", tmp_path) is None


def test_bulk_io_factory_reset_status_level_and_broadcast_through_the_sdk() -> None:
    from dynamixel_sdk import COMM_SUCCESS, GroupBulkRead, GroupBulkWrite

    simbus, bus, clock = _bus(ids=(1, 2))
    bw = GroupBulkWrite(bus.port, bus.packet)
    assert bw.addParam(1, 65, 1, [1])  # LED on servo 1
    assert bw.addParam(2, 112, 4, list((77).to_bytes(4, "little")))  # profile velocity on servo 2
    assert bw.txPacket() == COMM_SUCCESS
    br = GroupBulkRead(bus.port, bus.packet)
    assert br.addParam(1, 65, 1) and br.addParam(2, 112, 4)
    assert br.txRxPacket() == COMM_SUCCESS
    assert br.getData(1, 65, 1) == 1 and br.getData(2, 112, 4) == 77
    assert br.fastBulkRead() == COMM_SUCCESS
    # broadcast ping: every servo answers
    found, result = bus.packet.broadcastPing(bus.port)
    assert result == COMM_SUCCESS and sorted(found) == [1, 2]
    # status return level 0: writes are executed but not answered (the SDK then reports no status packet)
    bus.write(1, Item.STATUS_RETURN_LEVEL, 0)
    with pytest.raises(CommError):
        bus.write(1, Item.LED, 0)
    assert simbus.servos[1].read_item(Item.LED) == 0
    # factory reset keeping the ID brings the defaults back
    result, _ = bus.packet.factoryReset(bus.port, 2, 0x02)
    assert simbus.servos[2].read_item(Item.PROFILE_VELOCITY) == 0 and simbus.servos[2].id == 2
    # reboot clears a hardware error
    simbus.inject_hardware_error(2, HardwareError.OVERHEATING)
    assert bus.hardware_error(2) == HardwareError.OVERHEATING and 2 in bus.alerts
    bus.reboot(2)
    assert bus.hardware_error(2) == HardwareError(0)


def test_the_simulator_answers_only_at_the_rate_its_servos_are_set_to() -> None:
    from dynamixel_sdk import COMM_SUCCESS

    simbus, bus, _ = _bus(ids=(1, 2))  # servos configured at 1 Mbps, the driver at 1 Mbps
    assert sorted(bus.scan(range(4))) == [1, 2]
    url = bus.port.getPortName()
    slow = DynamixelBus(url, 2.0, 57_600, models={1: "XM430-W350", 2: "XM430-W350"}).open()
    assert slow.scan(range(4)) == {}  # at another rate the bytes are noise to the servos' UARTs
    # a factory reset (all but the ID) puts the firmware's 57,600 bps back: then only a 57,600 host is heard
    _, result, _ = bus.packet.ping(bus.port, 2)
    assert result == COMM_SUCCESS
    bus.packet.factoryReset(bus.port, 2, 0x01)
    assert sorted(slow.scan(range(4))) == [2] and sorted(bus.scan(range(4))) == [1]
    slow.close()
    bus.close()
    # behind a pty (sim serve) the rate is the one the program set on its end of it
    server = sim.PtyServer(sim.SimBus([(3, "XM430-W350")], 2.0, 1_000_000))
    server.start()
    try:
        for baud, found in ((57_600, []), (1_000_000, [3])):
            pty_bus = DynamixelBus(server.device, 2.0, baud, models={3: "XM430-W350"}).open()
            assert sorted(pty_bus.scan(range(2, 5))) == found, baud
            pty_bus.close()
    finally:
        server.stop()


def test_sim_serve_refuses_a_rate_its_servos_cannot_be_set_to(capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.cli import main

    assert main(["sim", "serve", "--baud", "123"]) == 2
    assert "--baud 123: a XM430-W350 cannot be set to it; choose one of 9600, 57600" in capsys.readouterr().err
