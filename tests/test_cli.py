"""The CLI in a subprocess: success paths, and bad input as exit code 2 with one clear line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

COMMANDS = ["demo", "check", "examples", "retarget", "database", "plan", "dry-run", "execute", "render", "action",
            "review", "sim", "scan", "bench", "record", "robot", "calibrate"]


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "blendwalk", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def one_clear_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help_with_an_example(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    from blendwalk.cli import main

    with pytest.raises(SystemExit) as done:  # in-process: the same parser the command line gets
        main([command, "--help"])
    out = capsys.readouterr().out
    assert done.value.code == 0 and "example" in out.lower(), out


def test_plan_then_dry_run_then_review(tmp_path: Path) -> None:
    plan = tmp_path / "p.npz"
    proc = run("plan", "point_over", "--out", str(plan), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["success"] and Path(summary["plan_file"]).is_file()
    assert summary["joint_fallback"] is False  # the blending space had a motion: no joint-space fallback
    log = tmp_path / "run.mcap"
    proc = run("dry-run", str(plan), "--log", str(log))
    assert proc.returncode == 0 and "completed" in proc.stdout and "0 limit violations" in proc.stdout, proc.stdout
    proc = run("review", str(log), "--json")
    assert proc.returncode == 0 and json.loads(proc.stdout)["limit_violations"] == 0


def test_bad_inputs_give_one_line_and_exit_2(tmp_path: Path) -> None:
    assert "no such plan file" in one_clear_line(run("dry-run", str(tmp_path / "none.npz")))
    bad = tmp_path / "bad.npz"
    bad.write_text("not a plan")
    assert "not a blendwalk plan file" in one_clear_line(run("dry-run", str(bad)))
    assert "no such file" in one_clear_line(run("plan", str(tmp_path / "none.toml")))
    scene = tmp_path / "s.toml"
    scene.write_text("[scene]\nname = 's'\n[target]\naction = 'wave'\nposition_m = [1, 0, 0.4]\n")
    assert "expected one of 'point', 'reach', 'press', 'pour'" in one_clear_line(run("action", str(scene)))
    assert "cannot open /dev/ttyNOPE" in one_clear_line(run("scan", "--port", "/dev/ttyNOPE", "--last", "2"))
    assert "unknown action 'juggle'" in one_clear_line(run("database", "juggle"))


def _serve(robot: str, *extra: str) -> tuple[subprocess.Popen[str], str]:
    server = subprocess.Popen([sys.executable, "-m", "blendwalk", "sim", "serve", "--robot", robot, *extra],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert server.stdout is not None
    server.stdout.readline()
    return server, server.stdout.readline().strip()


def test_execute_on_the_pty_simulator_and_its_refusals(tmp_path: Path) -> None:
    plan = tmp_path / "p.npz"
    assert run("plan", "point_over", "--out", str(plan), "--no-joint-fallback").returncode == 0
    server, device = _serve("bw_humanoid")
    try:
        refused = run("execute", str(plan), "--port", device)  # no terminal, no --yes
        assert "refusing to move the robot without confirmation" in one_clear_line(refused)
        log = tmp_path / "exec.mcap"
        proc = run("execute", str(plan), "--port", device, "--yes", "--log", str(log))
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "completed" in proc.stdout and "torque held" in proc.stdout  # a standing robot holds
        review = run("review", str(log), "--json")
        assert review.returncode == 0 and json.loads(review.stdout)["limit_violations"] == 0
    finally:
        server.terminate()
        server.wait(timeout=10)
    server, device = _serve("bw_upper")  # ten XL430s where the plan expects 22 XM430s
    try:
        line = one_clear_line(run("execute", str(plan), "--port", device, "--yes"))
        assert "do not match the servo map" in line and "does not answer" in line and "is a XL430-W250" in line
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_render_a_plan_file(tmp_path: Path) -> None:
    plan = tmp_path / "p.npz"
    assert run("plan", "point_over", "--out", str(plan)).returncode == 0
    proc = run("render", str(plan), "--out", str(tmp_path / "pics"))
    assert proc.returncode == 0, proc.stderr
    views, gif = tmp_path / "pics_views.png", tmp_path / "pics.gif"
    assert views.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and views.stat().st_size > 20_000
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames > 10


def test_bench_subcommand(tmp_path: Path) -> None:
    out = tmp_path / "ib.json"
    proc = run("bench", "inverse_blending", "--json", str(out), "--targets", "50", "--baseline-targets", "5")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["n"] == 50 and 0.0 <= data["hit_rate"] <= 1.0
    assert "unknown benchmark 'nope'" in one_clear_line(run("bench", "nope"))


def test_busy_port_is_refused() -> None:
    import serial

    server, device = _serve("bw_upper")
    try:
        holder = serial.Serial(device, 1_000_000, timeout=0, exclusive=True)  # another program has the port
        try:
            line = one_clear_line(run("scan", "--port", device, "--last", "3"))
            assert "the port is busy" in line
        finally:
            holder.close()
        proc = run("scan", "--port", device, "--first", "1", "--last", "3")
        assert proc.returncode == 0 and "ID   1: XL430-W250" in proc.stdout, proc.stdout + proc.stderr
    finally:
        server.terminate()
        server.wait(timeout=10)
