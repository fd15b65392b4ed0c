"""Trajectory logs: MCAP written as the run goes, readable after a clean stop and after kill -9; the review."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from blendwalk.log import TrajectoryLog, is_complete, read_log
from tests.conftest import ROOT

WRITER = """
import sys, time
sys.path.insert(0, {root!r})
from blendwalk.log import TrajectoryLog
log = TrajectoryLog({path!r})
i = 0
while True:
    log.write("/joint_commands", {{"t_s": i * 0.01, "goals": {{str(j): 2048 + i for j in range(20)}}}})
    i += 1
    if i == 300:
        print("ready", flush=True)
    time.sleep(0.001)
"""


def test_log_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    with TrajectoryLog(path) as log:
        log.write("/plan", {"summary": {"scene": "x"}, "joint_names": ["a"], "times_s": [0.0], "q_rad": [[0.0]]})
        for i in range(50):
            log.write("/joint_states", {"t_s": i * 0.01, "servos": {"1": {"present_position": 2048 + i}}})
        log.write("/events", {"t_s": 0.5, "kind": "stop", "data": {"reason": "completed"}})
    assert is_complete(path)
    data = read_log(path)
    assert len(data["/plan"]) == 1 and len(data["/joint_states"]) == 50 and data["/events"][0]["kind"] == "stop"
    from mcap.reader import make_reader

    with path.open("rb") as fh:  # a standard MCAP reader reads it too
        topics = {ch.topic for _, ch, _ in make_reader(fh).iter_messages()}
    assert topics == {"/plan", "/joint_states", "/events"}


def test_kill_9_leaves_everything_but_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER.format(root=str(ROOT), path=str(path))],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        written_before_kill = None
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:  # wait until the writer is well past 300 messages (no sleeps needed)
            if path.stat().st_size > 200_000:
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        written_before_kill = path.stat().st_size
    finally:
        if proc.poll() is None:
            proc.kill()
    assert written_before_kill and not is_complete(path)
    msgs = read_log(path)["/joint_commands"]
    assert len(msgs) >= 300
    # messages are consecutive from the start: nothing in the middle was lost
    assert [m["t_s"] for m in msgs] == [i * 0.01 for i in range(len(msgs))]


def test_review_of_the_demo_log(demo_run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out, proc = demo_run
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run([sys.executable, "-m", "blendwalk", "review", str(out / "light_switch_dryrun.mcap"),
                           "--json"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    import json

    summary = json.loads(proc.stdout)
    body = summary["body"]  # the physics twin's verdict is in the log, and the review judges by it
    assert body is not None and body["engine"].startswith("mujoco")
    assert proc.returncode == (0 if body["ok"] else 1), proc.stderr
    assert summary["complete"] and summary["limit_violations"] == 0 and summary["missed_cycles"] == 0
    assert summary["stop_reason"] == "completed" and len(summary["max_tracking_error_deg"]) == 22
    from blendwalk.log import read_log

    steps = read_log(out / "light_switch_dryrun.mcap").get("/footsteps", [])
    assert len(steps) > 4 and {s["side"] for s in steps} == {"left", "right"}  # the walk's footsteps are logged
    temps = summary["max_temperature_c"]
    assert len(temps) == 22 and all(25.0 <= t <= 80.0 for t in temps.values())  # read back, warmed by the work
    assert all(Path(p).is_file() for p in summary["pictures"])
    assert any(p.endswith("_body.png") for p in summary["pictures"])  # planned against simulated
    missing = subprocess.run([sys.executable, "-m", "blendwalk", "review", str(tmp_path / "none.mcap")], cwd=ROOT,
                             capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and "no such log file" in missing.stderr and "Traceback" not in missing.stderr


def test_review_says_a_run_whose_action_was_not_run_did_not_complete(tmp_path: Path) -> None:
    from blendwalk.review import review_log

    path = tmp_path / "skipped.mcap"
    log = TrajectoryLog(path)
    log.write("/events", {"t_s": 0.0, "kind": "servo_map", "data": {"rate_hz": 100.0, "servos": [
        {"id": 1, "joint": "r_el", "model": "XM430-W350", "min_tick": 1000, "max_tick": 3000,
         "max_ticks_per_s": 2500.0, "rad_per_tick": 0.0015}]}})
    for k in range(3):
        log.write("/joint_commands", {"t_s": k * 0.01, "goals": {"1": 2048}})
        log.write("/joint_states", {"t_s": k * 0.01, "servos": {"1": {"present_position": 2048}}})
    log.write("/events", {"t_s": 0.03, "kind": "stop", "data": {"reason": "completed", "completed": True}})
    why = "the action was not run: the robot stands 80 mm from the planned placement"
    log.write("/events", {"t_s": 0.03, "kind": "phase_skipped", "data": {"name": "action", "why": why}})
    log.close()
    summary = review_log(path)
    assert not summary.run_completed and not summary.ok  # every streamed phase completed, but not the plan
    assert summary.stop_reason == why
