"""ROBOTIS's own DynamixelSDK Protocol 2.0 Python examples against ``blendwalk sim serve``.

Not shipped with blendwalk: give a checkout of ROBOTIS-GIT/DynamixelSDK (``--sdk DIR``). Each example is copied to a
temporary folder with only its port name changed (``DEVICENAME`` or ``SERIAL_PORT``), then run on a pseudo-terminal
against a fresh simulated bus (servos at the example's own ``BAUDRATE``) while keys are pressed the way a person
would: any key to go on, SPACE where the example asks for it, ESC to quit. An example passes when it exits
0, printed no communication or packet error of the SDK (``[TxRxResult]``, ``[RxPacketError]``) and printed what it
reports on success. ``multi_port`` needs two ports and is left out, as the issue allows.

    .venv/bin/python bench/robotis_examples.py --sdk /path/to/DynamixelSDK --json out/bench/robotis.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ESC, SPACE = "\x1b", " "
ERRORS = ("[TxRxResult]", "[RxPacketError]", "addparam failed", "getdata failed", "data unavailable", "Failed to")
LOOP = ((0.5, "a"), (1.0, "a"), (1.0, ESC))  # go on twice (two goals), then quit
PROMPT = "Press any key to continue"
# example -> (keys: (seconds to wait, key) in order, text it prints on success, prompts seen at least)
SCRIPTS: dict[str, tuple[tuple[tuple[float, str], ...], str, int]] = {
    "ping": ((), "ping Succeeded", 0),
    "broadcast_ping": ((), "Detected Dynamixel", 0),
    "factory_reset": ((), "factoryReset Success", 0),
    "reboot": (((0.5, "a"), (1.0, "a")), "reboot Succeeded", 0),
    "read_write": (LOOP, "PresPos", 3),
    "sync_read_write": (LOOP, "PresPos", 3),
    "bulk_read_write": (LOOP, "Present Position :", 3),
    "fast_sync_read": (LOOP, "successfully connected", 3),
    "fast_bulk_read": (LOOP, "Present Position:", 3),
    "indirect_address": (LOOP, "successfully connected", 3),
    "clear_multi_turn": (((0.5, "a"), (2.0, SPACE), (1.0, ESC)), "Present Position has been reset", 2),
}
EXAMPLE_TIMEOUT_S = 60.0


def _serve(robot: str, baud: int) -> tuple[subprocess.Popen[str], str]:
    server = subprocess.Popen([sys.executable, "-m", "blendwalk", "sim", "serve", "--robot", robot, "--baud", str(baud)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert server.stdout is not None
    server.stdout.readline()
    return server, server.stdout.readline().strip()


def _copy_with_port(src: Path, dst: Path, device: str) -> None:
    text = src.read_text(encoding="utf-8")
    text, n = re.subn(r"^(DEVICENAME|SERIAL_PORT)\s*=.*$", lambda m: f"{m.group(1)} = '{device}'", text, count=1,
                      flags=re.MULTILINE)
    if n != 1:
        raise SystemExit(f"{src}: no DEVICENAME or SERIAL_PORT line to point at the simulator")
    dst.write_text(text, encoding="utf-8")


def run_example(path: Path, robot: str) -> dict[str, object]:
    keys, success, prompts = SCRIPTS[path.stem]
    found = re.search(r"^\s*BAUDRATE\s*=\s*(\d+)", path.read_text(encoding="utf-8"), flags=re.MULTILINE)
    server, device = _serve(robot, int(found.group(1)) if found else 57600)  # the servos at the example's rate
    try:
        with tempfile.TemporaryDirectory(prefix="robotis-") as tmp:
            copy = Path(tmp) / path.name
            _copy_with_port(path, copy, device)
            master, slave = os.openpty()
            proc = subprocess.Popen([sys.executable, str(copy)], stdin=slave, stdout=slave, stderr=slave, cwd=tmp,
                                    close_fds=True)
            os.close(slave)
            out = bytearray()
            t0 = time.monotonic()
            pending = list(keys)
            sent = 0
            next_at = t0 + (pending[0][0] if pending else 0.0)
            while proc.poll() is None and time.monotonic() - t0 < EXAMPLE_TIMEOUT_S:
                ready, _, _ = select.select([master], [], [], 0.05)
                if ready:
                    try:
                        out += os.read(master, 65536)
                    except OSError:
                        break
                asked = out.count(b"Press")  # a key goes in only once the example has asked for one more
                if pending and time.monotonic() >= next_at and asked > sent:
                    os.write(master, pending.pop(0)[1].encode())
                    sent += 1
                    next_at = time.monotonic() + (pending[0][0] if pending else 0.0)
            try:  # the pty reports EIO as the example exits: give it the rest of its time to be reaped
                proc.wait(timeout=max(0.1, EXAMPLE_TIMEOUT_S - (time.monotonic() - t0)))
                timed_out = False
            except subprocess.TimeoutExpired:
                timed_out = True
                proc.kill()
                proc.wait()
            while True:
                ready, _, _ = select.select([master], [], [], 0.05)
                if not ready:
                    break
                try:
                    chunk = os.read(master, 65536)
                except OSError:
                    break
                if not chunk:
                    break
                out += chunk
            os.close(master)
    finally:
        server.terminate()
        server.wait(timeout=10)
    text = out.decode("utf-8", errors="replace")
    errors = [line.strip() for line in text.splitlines() if any(e in line for e in ERRORS)]
    ok = not timed_out and proc.returncode == 0 and not errors and success in text and text.count(PROMPT) >= prompts
    if os.environ.get("ROBOTIS_SHOW"):
        print(text[-1500:])
    return {"example": path.stem, "passed": ok, "exit": proc.returncode, "timed_out": timed_out,
            "errors": errors[:5], "success_text_seen": success in text, "prompts": text.count(PROMPT),
            "seconds": round(time.monotonic() - t0, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sdk", required=True, help="a checkout of ROBOTIS-GIT/DynamixelSDK (or its python/tests/"
                                                 "protocol2_0 folder)")
    ap.add_argument("--robot", default="bw_humanoid", help="the servo map served (IDs 1 and 2 must be X series)")
    ap.add_argument("--only", help="comma-separated example names")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args()
    folder = Path(args.sdk)
    if (folder / "python" / "tests" / "protocol2_0").is_dir():
        folder = folder / "python" / "tests" / "protocol2_0"
    names = args.only.split(",") if args.only else list(SCRIPTS)
    results = []
    for name in names:
        path = folder / f"{name}.py"
        if not path.is_file():
            raise SystemExit(f"{path}: no such example")
        r = run_example(path, args.robot)
        results.append(r)
        if not r["passed"] and os.environ.get("ROBOTIS_SHOW"):
            print(r)
        print(f"{name:18s} {'PASS' if r['passed'] else 'FAIL'}  exit {r['exit']}  {r['seconds']:5.1f} s  "
              + ("; ".join(str(e) for e in r["errors"]) if r["errors"] else "")
              + ("" if r["success_text_seen"] else "  (success text not seen)") + f"  prompts {r['prompts']}")
    passed = sum(bool(r["passed"]) for r in results)
    print(f"{passed} of {len(results)} examples passed (multi_port left out: it needs two ports)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"results": results, "passed": passed, "run": len(results)}, indent=2))
    return 0 if passed == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
