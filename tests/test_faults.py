"""Faults and bad input: nothing that does not match the robot is streamed, every port failure is a BusError
that names its true cause, and the safe stop reaches every servo it can."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blendwalk.cli import main
from blendwalk.config import load_robot_config
from blendwalk.planfile import PlanFile, save_plan
from drivers import DriverError, HardwareError, Item, PortError, ServoLimits, Streamer, StreamHooks
from retarget import RetargetError, to_servo_trajectory
from retarget.servo_mapping import ServoTrajectory
from tests.conftest import ROBOTS, SCENES, open_sim_bus

LIMITS = [ServoLimits(i, 1000, 3000, 1500.0) for i in (1, 2, 3)]


def _traj(ids=(1, 2, 3), times=(0.0, 0.5, 1.0)) -> ServoTrajectory:  # type: ignore[no-untyped-def]
    return ServoTrajectory(np.array(times, dtype=float), tuple(ids), np.full((len(times), len(ids)), 2200.0))


# -- 1. never stream the wrong thing -------------------------------------------------------------------

@pytest.mark.parametrize(("traj", "words"), [
    (_traj(ids=(1, 2)), "configured but not in the trajectory: [3]"),
    (_traj(ids=(1, 2, 2)), "servo(s) [2] appear more than once"),
    (_traj(ids=(1, 2, 4)), "not configured: [4]"),
    (_traj(times=(0.0, math.nan, 1.0)), "times_s[1] is nan"),
    (_traj(times=(0.0, 0.5, 0.5)), "times_s must increase"),
    (_traj(times=(0.0, 0.5, math.inf)), "must be finite"),
])
def test_the_streamer_refuses_a_trajectory_that_does_not_match_before_any_packet(traj, words) -> None:  # type: ignore[no-untyped-def]
    simbus, bus, _ = open_sim_bus()
    with pytest.raises(DriverError, match="refusing to stream") as info:
        Streamer(bus, LIMITS, 100.0, clock=simbus.clock).play(traj)  # type: ignore[arg-type]
    assert words in str(info.value)
    assert simbus.received_packets == 0


def test_servo_trajectories_need_exactly_the_servo_maps_joints(humanoid) -> None:  # type: ignore[no-untyped-def]
    smap = load_robot_config("bw_humanoid").servo_map
    names = list(humanoid.joint_names)
    q = np.repeat(humanoid.home()[None], 3, axis=0)
    t = np.array([0.0, 0.1, 0.2])
    renamed = [("r_elbow" if n == "r_el" else n) for n in names]
    with pytest.raises(RetargetError, match="no servo drives: r_elbow; servos with no column: r_el"):
        to_servo_trajectory(t, q, renamed, smap)
    doubled = [("r_sho_pitch" if n == "l_sho_pitch" else n) for n in names]
    with pytest.raises(RetargetError, match="named more than once: r_sho_pitch"):
        to_servo_trajectory(t, q, doubled, smap)
    with pytest.raises(RetargetError, match="servos with no column: l_sho_yaw"):
        to_servo_trajectory(t, q[:, :-1], [n for n in names if n != "l_sho_yaw"][: q.shape[1] - 1], smap)
    with pytest.raises(RetargetError, match="time 1 is nan"):
        to_servo_trajectory(np.array([0.0, math.nan, 0.2]), q, names, smap)
    traj, _ = to_servo_trajectory(t, q[:, ::-1], names[::-1], smap)  # any column order: matched by name
    assert traj.ids == smap.ids


def _plan_file(tmp_path: Path, robot: str = "bw_humanoid", rename: dict[str, str] | None = None,
               times: np.ndarray | None = None) -> Path:
    cfg = load_robot_config(robot)
    names = tuple((rename or {}).get(n, n) for n in cfg.robot.joint_names)
    t = np.linspace(0.0, 0.5, 6) if times is None else times
    q = np.repeat(cfg.robot.home()[None], len(t), axis=0)
    path = tmp_path / f"{robot}_plan.npz"
    save_plan(path, PlanFile(str(ROBOTS / f"{robot}.toml"), str(SCENES / "point_over.toml"), names, t, q,
                             {"scene": "handmade"}))
    return path


def _one_error(capsys, argv: list[str]) -> str:  # type: ignore[no-untyped-def]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_dry_run_execute_and_render_refuse_a_plan_for_another_robot_or_with_a_joint_renamed(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    other = _plan_file(tmp_path)  # bw_humanoid's 22 joints; op3 has no shoulder yaw
    line = _one_error(capsys, ["dry-run", str(other), "--robot", "op3", "--log", str(tmp_path / "x.mcap")])
    assert "does not match robot 'op3'" in line and "no servo drives: l_sho_yaw, r_sho_yaw" in line
    assert not (tmp_path / "x.mcap").exists()  # refused before the log, the bus or a packet
    renamed = _plan_file(tmp_path, rename={"r_el": "r_elbow"})
    for argv in (["dry-run", str(renamed)], ["render", str(renamed), "--no-gif"],
                 ["execute", str(renamed), "--port", "/dev/ttyNOPE", "--yes"]):  # refused before the port opens
        line = _one_error(capsys, argv)
        assert str(renamed) in line and "no servo drives: r_elbow" in line and "servos with no column: r_el" in line


def test_a_plan_file_with_bad_times_is_refused(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    nan = _plan_file(tmp_path, times=np.array([0.0, 0.1, math.nan, 0.3]))
    assert "times_s: time 2 is nan" in _one_error(capsys, ["dry-run", str(nan)])
    back = _plan_file(tmp_path, times=np.array([0.0, 0.2, 0.1, 0.3]))
    assert "times_s: times must increase: sample 2" in _one_error(capsys, ["execute", str(back), "--yes"])


def test_a_misspelt_servo_table_or_a_movable_joint_without_servo_is_refused(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    text = (ROBOTS / "bw_humanoid.toml").read_text()
    typo = tmp_path / "typo.toml"
    typo.write_text(text.replace("[servos.r_el]", "[servo.r_el]").replace('urdf = "', f'urdf = "{ROBOTS}/'))
    assert "servo: expected a known field: bus, robot, servos" in _one_error(capsys, ["check", str(typo)])
    head = text.index("[servos.head_tilt]")
    missing = tmp_path / "missing.toml"
    missing.write_text(text[:head].replace('urdf = "', f'urdf = "{ROBOTS}/'))
    assert "servos.head_tilt: expected a [servos.<joint>] table for every movable URDF joint (missing: head_tilt)" \
        in _one_error(capsys, ["check", str(missing)])


# -- 2. every port failure is a BusError, and later calls report it -----------------------------------------

def test_a_vanished_port_is_a_port_error_with_its_cause_and_stays_so() -> None:
    simbus, bus, _ = open_sim_bus()
    bus.sync_write_goals({1: 2100, 2: 2100, 3: 2100})
    simbus.faults.vanished = True  # the SDK's clearPort -> tcflush: termios.error, which is not an OSError
    with pytest.raises(PortError, match="the port failed.*error: .*Input/output error"):
        bus.sync_write_goals({1: 2100, 2: 2100, 3: 2100})
    for call in (lambda: bus.write(1, Item.TORQUE_ENABLE, 0), lambda: bus.read_items([1, 2], [Item.PRESENT_POSITION])):
        with pytest.raises(PortError) as info:
            call()
        assert "failed earlier" in str(info.value) and "Input/output error" in str(info.value)
        assert "in use" not in str(info.value)
    bus.close()  # closing a failed port does not raise


def test_a_port_that_vanishes_mid_stream_is_logged_as_a_failed_stop() -> None:
    simbus, bus, clock = open_sim_bus()
    events: list[tuple[str, dict]] = []

    def unplug(t: float, goals: object) -> None:
        if len([e for e in events if e[0] == "trajectory_start"]) and not simbus.faults.vanished:
            simbus.faults.vanished = True

    hooks = StreamHooks(on_command=unplug, on_event=lambda t, k, d: events.append((k, dict(d))))
    report = Streamer(bus, LIMITS, 100.0, clock=clock, hooks=hooks).play(_traj())
    assert not report.completed and report.stopped_reason.startswith("bus error")
    assert "Input/output error" in report.stopped_reason
    assert report.torque_on_exit.startswith("unknown: no servo could be reached")
    assert "the bus watchdog (200 ms) stops servo(s) [1, 2, 3]" in report.torque_on_exit
    stop = events[-1]
    assert stop[0] == "stop" and stop[1]["completed"] is False and stop[1]["unreached"] == [1, 2, 3]
    assert [k for k, _ in events].count("stop_failed") == 1


# -- 3. the safe stop reaches every servo it can ---------------------------------------------------------

@pytest.mark.parametrize("policy", ["release", "hold"])
def test_the_safe_stop_goes_on_past_a_silent_servo_and_leaves_its_watchdog_armed(policy: str) -> None:
    simbus, bus, clock = open_sim_bus()
    cycles = {"n": 0}

    def silence_two(t: float, goals: object) -> None:
        cycles["n"] += 1
        if cycles["n"] == 20:
            simbus.set_silent(2)

    report = Streamer(bus, LIMITS, 100.0, clock=clock, on_fault=policy,
                      hooks=StreamHooks(on_command=silence_two)).play(_traj())
    assert not report.completed and "servo 2" in report.stopped_reason
    assert report.stop_policy == policy and sorted(report.unreached) == [2]
    done = "released" if policy == "release" else "held"
    assert report.torque_on_exit.startswith(f"{done} on 2 of 3 servos; not reached: [2]")
    assert "watchdog (200 ms) stops servo(s) [2]" in report.torque_on_exit
    for i in (1, 3):
        s = simbus.servos[i]
        assert s.read_item(Item.TORQUE_ENABLE) == (0 if policy == "release" else 1)
        assert s.read_item(Item.BUS_WATCHDOG) == 0
    assert simbus.servos[2].read_item(Item.BUS_WATCHDOG) != 0  # still armed: it stops the servo


def test_the_default_on_a_fault_is_hold_and_standing_robots_hold_at_the_end() -> None:
    simbus, bus, clock = open_sim_bus()
    n = {"k": 0}

    def interrupt(t: float, goals: object) -> None:
        n["k"] += 1
        if n["k"] == 10:
            raise KeyboardInterrupt

    report = Streamer(bus, LIMITS, 100.0, clock=clock, on_exit="release",
                      hooks=StreamHooks(on_command=interrupt)).play(_traj())
    assert report.stop_policy == "hold" and report.torque_on_exit == "held"
    assert all(simbus.servos[i].read_item(Item.TORQUE_ENABLE) == 1 for i in (1, 2, 3))
    for robot, policy in (("bw_humanoid", "hold"), ("op3", "hold"), ("bw_upper", "release")):
        bus_cfg = load_robot_config(robot).servo_map.bus
        assert (bus_cfg.on_exit, bus_cfg.on_fault) == (policy, policy), robot


FAULTS = st.sampled_from(["silent", "overload", "vanish", "interrupt", "none"])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(fault=FAULTS, victim=st.sampled_from([1, 2, 3]), at_cycle=st.integers(1, 60),
       policy=st.sampled_from(["release", "hold"]), exit_policy=st.sampled_from(["release", "hold"]))
def test_property_every_servo_that_answers_gets_the_stop_policy(fault, victim, at_cycle, policy,
                                                                 exit_policy) -> None:  # type: ignore[no-untyped-def]
    """Whatever fault strikes whichever servo when: each servo the stop reached has its policy applied and its
    watchdog disarmed; each one it did not reach is named, with its watchdog still armed; no goal leaves the
    limits."""
    simbus, bus, clock = open_sim_bus(seed=at_cycle)
    n = {"k": 0}

    def strike(t: float, goals: object) -> None:
        n["k"] += 1
        if n["k"] != at_cycle:
            return
        if fault == "silent":
            simbus.set_silent(victim)
        elif fault == "overload":
            simbus.inject_hardware_error(victim, HardwareError.OVERLOAD)
        elif fault == "vanish":
            simbus.faults.vanished = True
        elif fault == "interrupt":
            raise KeyboardInterrupt

    report = Streamer(bus, LIMITS, 100.0, clock=clock, on_exit=exit_policy, on_fault=policy, error_check_every=5,
                      hooks=StreamHooks(on_command=strike)).play(_traj())
    expected_policy = exit_policy if report.completed else policy
    assert report.stop_policy == expected_policy
    if fault == "vanish" and not report.completed:
        assert sorted(report.unreached) == [1, 2, 3]
        return
    for i, s in simbus.servos.items():
        if i in report.unreached:
            assert fault == "silent" and i == victim
            assert s.raw_item(Item.BUS_WATCHDOG) != 0
            continue
        assert s.read_item(Item.BUS_WATCHDOG) == 0
        faulted = s.hardware_error() != 0  # the firmware keeps an overloaded servo's torque off
        assert s.read_item(Item.TORQUE_ENABLE) == (0 if expected_policy == "release" or faulted else 1)
    for _, _dxl_id, goal in simbus.goal_log:
        assert 1000 <= goal <= 3000


def test_review_says_a_run_that_did_not_complete_failed(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.dryrun import stream_to_bus
    from blendwalk.log import TrajectoryLog

    cfg = load_robot_config("bw_upper")
    ids = [(s.id, s.model.name) for s in cfg.servo_map.servos]
    simbus, bus, clock = open_sim_bus(ids=[i for i, _ in ids], model=ids[0][1])
    simbus.faults.silent_at_s[4] = 0.5  # servo 4 stops answering half a second in
    names = cfg.robot.joint_names
    t = np.linspace(0.0, 1.0, 11)
    q = np.repeat(cfg.robot.home()[None], len(t), axis=0)
    traj, _ = to_servo_trajectory(t, q, names, cfg.servo_map)
    log_path = tmp_path / "run.mcap"
    with TrajectoryLog(log_path) as log:
        log.write("/plan", {"summary": {}, "joint_names": list(names), "times_s": t.tolist(), "q_rad": q.tolist()})
        report = stream_to_bus(bus, traj, cfg.servo_map, log, clock)
    assert not report.completed and "servo 4" in report.stopped_reason
    assert main(["review", str(log_path), "--json"]) == 1
    summary = json.loads(capsys.readouterr().out)
    assert summary["run_completed"] is False and summary["stop_reason"].startswith("bus error")


def test_a_second_phase_ramps_from_the_goal_the_servos_hold() -> None:
    """Between the phases of one run the servos hold their last goal; the next phase's safe start ramps from that
    goal (not from where the servo is), so no goal-to-goal step exceeds the velocity bound across the boundary."""
    simbus, bus, clock = open_sim_bus()
    limits = [ServoLimits(i, 1000, 3000, 1500.0) for i in (1, 2, 3)]
    first = ServoTrajectory(np.array([0.0, 0.3]), (1, 2, 3), np.array([[2048.0] * 3, [2600.0] * 3]))
    Streamer(bus, limits, 100.0, clock=clock, on_exit="hold").play(first)
    second = ServoTrajectory(np.array([0.0, 0.3]), (1, 2, 3), np.array([[2600.0] * 3, [2000.0] * 3]))
    Streamer(bus, limits, 100.0, clock=clock, on_exit="hold").play(second)
    last = {i: 2048 for i in (1, 2, 3)}
    for _, dxl_id, goal in simbus.goal_log:
        assert abs(goal - last[dxl_id]) <= 15  # 1500 ticks/s at 100 Hz
        last[dxl_id] = goal


def test_faults_from_the_command_line_strike_when_asked_and_bad_ones_are_refused(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.log import read_log

    plan = _plan_file(tmp_path, times=np.linspace(0.0, 2.0, 21))  # standing still for 2 s
    log = tmp_path / "overload.mcap"
    assert main(["dry-run", str(plan), "--no-physics", "--log", str(log), "--overload", "14@0.5"]) == 1
    out = capsys.readouterr().out
    assert "stopped" in out and "servo 14" in out and "overload" in out.lower()
    stop = [e for e in read_log(log)["/events"] if e["kind"] == "stop"][-1]
    assert not stop["data"]["completed"] and 0.4 <= stop["t_s"] <= 0.8  # at the time asked, not before
    log = tmp_path / "vanish.mcap"
    assert main(["dry-run", str(plan), "--no-physics", "--log", str(log), "--vanish", "1.0"]) == 1
    assert "port" in capsys.readouterr().out.lower()
    for argv, words in ((["--silent", "99@1"], "no servo with ID 99"), (["--silent", "3"], "expected ID@SECONDS"),
                        (["--overload", "3@soon"], "expected a time in seconds"), (["--drop", "1.5"], "between 0 and 1"),
                        (["--vanish", "-1"], "0 or more")):
        assert words in _one_error(capsys, ["dry-run", str(plan), "--no-physics", *argv])


def test_a_lossy_bus_is_retried_and_the_retries_are_counted_in_the_log(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.review import format_summary, review_log

    plan = _plan_file(tmp_path, times=np.linspace(0.0, 1.0, 11))
    log = tmp_path / "lossy.mcap"
    assert main(["dry-run", str(plan), "--no-physics", "--log", str(log), "--drop", "0.05"]) == 0
    assert "retried exchanges" in capsys.readouterr().out
    summary = review_log(log)
    assert summary.run_completed and summary.retries > 0  # 5 % of the replies lost: retried, counted, completed
    assert sum(summary.exchange_faults.values()) >= summary.retries  # each one logged (fast sync reads: "?")
    assert "status packets missed or corrupt" in format_summary(summary)


@pytest.mark.parametrize("fast", [False, True])
def test_on_a_lossy_bus_the_servo_that_went_silent_is_the_one_named(fast: bool) -> None:
    from drivers import CommError

    simbus, bus, _ = open_sim_bus(ids=tuple(range(1, 9)), seed=3)
    simbus.faults.drop_status_rate = 0.2  # one reply in five lost: a single ping blamed a healthy servo
    simbus.faults.silent_ids = {6}
    named = []
    for _ in range(25):
        with pytest.raises(CommError) as err:
            bus.read_items(tuple(range(1, 9)), (Item.PRESENT_POSITION,), fast=fast)
        named.append(err.value.servo_id)
    assert named.count(6) >= 24, named  # its own missing reply (sync read) or pings with the bus's retries
    bus.close()


def _stream_with_events(simbus, bus, limits, seconds: float = 1.0):  # type: ignore[no-untyped-def]
    events: list[tuple[float, str, dict]] = []  # type: ignore[type-arg]
    hooks = StreamHooks(on_event=lambda t, kind, data: events.append((t, kind, dict(data))))
    ids = tuple(lim.id for lim in limits)
    t = np.linspace(0.0, seconds, 11)
    traj = ServoTrajectory(t, ids, np.linspace(2000.0, 2200.0, len(t))[:, None].repeat(len(ids), axis=1))
    report = Streamer(bus, limits, 100.0, clock=simbus.clock, hooks=hooks).play(traj)
    return report, events


def test_every_lost_or_corrupt_status_packet_is_logged_with_its_servo() -> None:
    simbus, bus, _ = open_sim_bus(ids=(1, 2, 3, 4), seed=5)
    simbus.faults.drop_status_rate, simbus.faults.corrupt_status_rate = 0.05, 0.03
    limits = [ServoLimits(i, 1000, 3000, 1500.0) for i in (1, 2, 3, 4)]
    report, events = _stream_with_events(simbus, bus, limits)
    logged = [(t, d["servo"], d["fault"]) for t, kind, d in events if kind == "exchange_fault"]
    injected = simbus.fault_log
    assert report.completed and len(injected) > 10
    assert report.exchange_faults == len(logged) == len(injected)  # one logged fault per packet lost or garbled
    for fault, (t, servo, kind) in zip(injected, logged, strict=True):
        assert servo == (None if fault.servo_id == 0xFE else fault.servo_id)  # a fast sync read: one packet for all
        assert kind == ("no reply" if fault.kind == "dropped" else "corrupt")
        assert fault.t_s <= t <= fault.t_s + 0.1
    stop = [d for _, kind, d in events if kind == "stop"][-1]
    assert stop["exchange_faults"] == len(injected) and stop["retries"] == report.retries
    bus.close()


def test_a_missed_state_read_costs_one_cycle_a_silent_servo_stops_the_run_by_name() -> None:
    limits = [ServoLimits(i, 1000, 3000, 1500.0) for i in (1, 2, 3)]
    simbus, bus, _ = open_sim_bus(seed=2)
    bus.retries = 0  # every lost reply costs its read
    simbus.faults.drop_status_rate = 0.05
    report, events = _stream_with_events(simbus, bus, limits)
    assert report.completed and sum(report.missed_reads.values()) > 0  # lost now and then: the motion went on
    assert any(kind == "read_missed" for _, kind, _ in events)
    bus.close()
    simbus, bus, _ = open_sim_bus(seed=2)
    simbus.faults.silent_at_s[2] = simbus.t0_s + 0.5
    report, events = _stream_with_events(simbus, bus, limits)
    assert not report.completed and "3 state reads in a row failed (servo 2)" in report.stopped_reason
    misses = [(t, d) for t, kind, d in events if kind == "read_missed"]
    assert [d["servo"] for _, d in misses] == [2, 2, 2] and [d["in_a_row"] for _, d in misses] == [1, 2, 3]
    stop_t = [t for t, kind, _ in events if kind == "stop"][-1] - simbus.t0_s
    assert 0.5 <= stop_t <= 0.8, stop_t
    assert report.unreached.keys() == {2} and report.stop_policy == "hold"  # the others hold, the silent one cannot
    bus.close()


def test_on_a_lossy_bus_the_safe_stop_still_reaches_every_servo() -> None:
    limits = [ServoLimits(i, 1000, 3000, 1500.0) for i in (1, 2, 3, 4)]
    for seed in range(5):  # three replies in ten lost: an acknowledgement lost after all the bus's retries, often
        simbus, bus, _ = open_sim_bus(ids=(1, 2, 3, 4), seed=seed)
        simbus.faults.drop_status_rate = 0.3
        report, _ = _stream_with_events(simbus, bus, limits, seconds=0.3)
        assert report.unreached == {}, (seed, report.unreached)
        assert all(simbus.servos[i].read_item(Item.BUS_WATCHDOG) == 0 for i in (1, 2, 3, 4))  # each one stopped
        bus.close()


# -- 7. bad input never crashes (the fuzzer: tests/test_fuzz.py) -----------------------------------------

def test_a_bvh_without_frames_is_refused_in_one_line() -> None:
    from retarget import RetargetError
    from retarget.bvh import parse_bvh

    text = (Path(__file__).resolve().parent.parent / "configs/actions/point/point_00_straight.bvh").read_text()
    for frames, words in (("Frames: 0", "the clip has no motion"), ("Frames: \u00b2", "in ASCII digits")):
        with pytest.raises(RetargetError, match=words):
            parse_bvh(text.replace(next(ln for ln in text.splitlines() if ln.startswith("Frames:")), frames))


def test_a_plan_file_is_checked_field_by_field(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.planfile import load_plan

    good = load_plan(_plan_file(tmp_path))
    for field, value, words in (("root_in_world", np.zeros((2, 4, 4)), "root_in_world is (2, 4, 4)"),
                                ("footsteps", np.full((1, 5), np.nan), "footsteps must hold finite numbers"),
                                ("handover_t_s", float("nan"), "handover_t_s is nan"),
                                ("summary", [1, 2], "summary: expected a JSON object")):
        path = tmp_path / f"bad_{field}.npz"
        save_plan(path, PlanFile(**{**good.__dict__, field: value}))
        assert words in _one_error(capsys, ["dry-run", str(path), "--no-physics"])


def test_a_trajectory_of_hours_is_refused_not_streamed_for_ever() -> None:
    cfg = load_robot_config("bw_humanoid")
    t = np.array([0.0, 7200.0])
    q = np.repeat(cfg.robot.home()[None], 2, axis=0)
    with pytest.raises(RetargetError, match="would last 7.2e\\+03 s .* more than the 3600 s"):
        to_servo_trajectory(t, q, cfg.robot.joint_names, cfg.servo_map)


def test_a_log_damaged_mid_file_reads_as_damaged_with_what_was_recovered(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from blendwalk.review import review_log

    log = tmp_path / "run.mcap"
    assert main(["dry-run", str(_plan_file(tmp_path, times=np.linspace(0.0, 2.0, 21))), "--no-physics",
                 "--log", str(log)]) == 0
    whole = review_log(log)
    data = bytearray(log.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 16] = bytes(16)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    summary = review_log(damaged)
    assert whole.complete and not whole.damage
    assert not summary.complete and summary.damage and "damaged near byte" in summary.damage[0]
    assert 0 < summary.commands < whole.commands  # what came before the damage is kept
    assert main(["review", str(damaged), "--out", str(tmp_path)]) == 1
    assert "DAMAGED" in capsys.readouterr().out


def test_a_start_too_far_from_the_target_is_refused_before_the_floor_grid_is_built(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    scene = tmp_path / "far.toml"
    scene.write_text((SCENES / "light_switch.toml").read_text().replace("xy_m = [0.0, 0.0]", "xy_m = [-90.0, -90.0]")
                     .replace('robot = "../robots/', f'robot = "{ROBOTS}/').replace('"assets/', f'"{SCENES}/assets/'))
    assert "floor's grid would need 2,385,370 cells (at most 1,000,000); start the robot nearer" in \
        _one_error(capsys, ["plan", str(scene), "--out", str(tmp_path / "far.npz")])
