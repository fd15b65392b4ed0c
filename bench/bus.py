"""Benchmark: streaming 20 servos over the simulated bus with wire timing.

    python bench/bus.py --json PATH [--seconds S]

For 1, 2 and 4 Mbps: the achieved rate of a tight loop of one sync write of goal
positions plus one fast sync read of present positions (the real dynamixel-sdk driving
the byte-level simulator through a pyserial URL), the wire limit of that cycle computed
from its bytes (10 bits a byte, return delay set to 0), their ratio, and the p99 period
jitter of the streamer at 100 Hz on the monotonic clock. The plain sync read (20 status
packets) is measured too, as the baseline.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from drivers import DynamixelBus, Item, ServoLimits, Streamer  # noqa: E402
from retarget.servo_mapping import ServoTrajectory  # noqa: E402

N_SERVOS = 20
DATA_BYTES = 4
SYNC_WRITE_B = 7 + 1 + 4 + N_SERVOS * (1 + DATA_BYTES) + 2
SYNC_READ_TX_B = 7 + 1 + 4 + N_SERVOS + 2
STATUS_B = 7 + 1 + 1 + DATA_BYTES + 2
FAST_REPLY_B = 8 + N_SERVOS * (DATA_BYTES + 4)


def make_bus(baud: int, name: str) -> tuple[sim.SimBus, DynamixelBus]:
    simbus = sim.SimBus([(i, "XM430-W350") for i in range(1, N_SERVOS + 1)], 2.0, baud, wire_timing=True)
    for s in simbus.servos.values():
        s.write_item(Item.RETURN_DELAY_TIME, 0)
    bus = DynamixelBus(sim.register(name, simbus), 2.0, baud, models={i: "XM430-W350" for i in simbus.servos}).open()
    return simbus, bus


def loop_rate(bus: DynamixelBus, seconds: float, fast: bool) -> float:
    ids = list(range(1, N_SERVOS + 1))
    goals = {i: 2048 for i in ids}
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        bus.sync_write_goals(goals)
        bus.read_items(ids, (Item.PRESENT_POSITION,), fast=fast)
        n += 1
    return n / (time.perf_counter() - t0)


def jitter_p99_ms(bus: DynamixelBus, seconds: float) -> tuple[float, int]:
    ids = tuple(range(1, N_SERVOS + 1))
    limits = [ServoLimits(i, 0, 4095, 3000.0) for i in ids]
    t = np.linspace(0.0, seconds, 50)
    goals = np.stack([2048 + 300 * np.sin(2 * np.pi * t / seconds)] * N_SERVOS, axis=1)
    streamer = Streamer(bus, limits, 100.0, error_check_every=0)
    report = streamer.play(ServoTrajectory(t, ids, goals))
    periods = np.array(report.periods_s[2:])
    return float(np.percentile(np.abs(periods - 0.01), 99) * 1e3), report.missed_cycles


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--seconds", type=float, default=3.0, help="per measurement (default 3)")
    args = ap.parse_args()
    out: dict[str, dict[str, dict[str, float]]] = {"bauds": {}}
    print(f"{'baud':>9} {'achieved_hz':>12} {'wire_limit_hz':>14} {'ratio':>7} {'p99_jitter_ms':>14} "
          f"{'sync_read_hz':>13} {'sync_limit_hz':>14} {'missed':>7}")
    for baud in (1_000_000, 2_000_000, 4_000_000):
        bt = 10.0 / baud
        fast_limit = 1.0 / ((SYNC_WRITE_B + SYNC_READ_TX_B + FAST_REPLY_B) * bt)
        plain_limit = 1.0 / ((SYNC_WRITE_B + SYNC_READ_TX_B + N_SERVOS * STATUS_B) * bt)
        _, bus = make_bus(baud, f"bench{baud}")
        loop_rate(bus, 0.3, True)  # warm up
        fast_hz = loop_rate(bus, args.seconds, True)
        plain_hz = loop_rate(bus, args.seconds, False)
        jitter, missed = jitter_p99_ms(bus, args.seconds)
        row = {"achieved_hz": fast_hz, "wire_limit_hz": fast_limit, "ratio": fast_hz / fast_limit,
               "p99_jitter_ms": jitter, "sync_read_achieved_hz": plain_hz, "sync_read_wire_limit_hz": plain_limit,
               "sync_read_ratio": plain_hz / plain_limit, "missed_cycles_at_100hz": missed}
        out["bauds"][str(baud)] = row
        print(f"{baud:>9} {fast_hz:>12.1f} {fast_limit:>14.1f} {fast_hz / fast_limit:>7.3f} {jitter:>14.3f} "
              f"{plain_hz:>13.1f} {plain_limit:>14.1f} {missed:>7}")
        bus.close()
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
