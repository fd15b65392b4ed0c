"""Benchmark: dry runs on a faulty simulated bus, judged on safety, blame and the log.

    python bench/faults.py --json PATH [--runs N] [--seed S]

Each run streams a 3 s arm motion of bw_humanoid (all 22 servos, the servo map's limits, 100 Hz,
the real dynamixel-sdk against the byte-level simulator in simulated time) with random faults:
a share of status packets dropped (0-10 %) and corrupted (0-5 %), and, in two runs out of three,
one of: a servo going silent, a servo reporting an overload, the port vanishing, at a random time
within the motion. Then the MCAP log is read back, as `blendwalk review` reads it. Counted:

* ``unsafe_stops``: runs where a goal reached a servo outside its limits or above its velocity
  limit, or where a servo that still answered was left without the stop policy;
* ``misattributed``: runs stopped for a servo's fault that name another servo (or none), and runs
  with a lossy bus only that stop naming a servo;
* ``lost_events``: faults the log does not record: a dropped or corrupted status packet with no
  ``exchange_fault`` event for it (same servo, within 0.1 s), a silent or overloaded servo or a
  vanished port with no stop event naming it.

The baseline, in the same process over the same faults: the driver trying each exchange of the
start and of the safe stop once (with the bus's retries), as it did before it insisted.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import blendwalk  # noqa: E402, F401  (first: BLAS single-threaded)

# isort: split
import drivers.streamer  # noqa: E402
import sim  # noqa: E402
from blendwalk.config import load_robot_config  # noqa: E402
from blendwalk.dryrun import goal_violations, sim_session, stream_to_bus  # noqa: E402
from blendwalk.log import TrajectoryLog, read_log  # noqa: E402
from blendwalk.progress import progress_bar  # noqa: E402
from retarget.servo_mapping import to_servo_trajectory  # noqa: E402

RATE_HZ = 100.0
MOTION_S = 3.0
MATCH_WINDOW_S = 0.1  # a logged exchange fault belongs to an injected one within this time after it
FAST_READ_SENDER = 0xFE  # a fast sync read's single status packet carries the broadcast ID


def _motion(cfg: Any) -> tuple[np.ndarray, np.ndarray]:
    robot = cfg.robot
    t = np.linspace(0.0, MOTION_S, int(MOTION_S * 20) + 1)
    q = np.repeat(robot.home()[None], len(t), axis=0)
    j = robot.joint_names.index("r_sho_pitch")
    q[:, j] = np.clip(0.6 * np.sin(np.pi * t / MOTION_S), robot.tree.lower[j], robot.tree.upper[j])
    return t, q


def _faults(rng: np.random.Generator, ids: list[int]) -> tuple[sim.Faults, dict[str, Any]]:
    f = sim.Faults(drop_status_rate=float(rng.uniform(0.0, 0.10)), corrupt_status_rate=float(rng.uniform(0.0, 0.05)))
    kind = str(rng.choice(["lossy", "silent", "overload", "vanish"], p=[1 / 3, 2 / 9, 2 / 9, 2 / 9]))
    at_s = float(rng.uniform(0.5, MOTION_S))
    victim = int(rng.choice(ids))
    if kind == "silent":
        f.silent_at_s[victim] = at_s
    elif kind == "overload":
        f.overload_at_s[victim] = at_s
    elif kind == "vanish":
        f.vanish_at_s = at_s
    return f, {"kind": kind, "at_s": at_s if kind != "lossy" else None,
               "servo": victim if kind in ("silent", "overload") else None,
               "drop": f.drop_status_rate, "corrupt": f.corrupt_status_rate}


def _lost_packet_faults(injected: list[sim.InjectedFault], logged: list[dict[str, Any]], t0_s: float) -> int:
    """Injected packet faults with no logged exchange fault of the same servo soon after (each logged one used
    once, in order)."""
    free = [(float(e["t_s"]) + t0_s, e["data"].get("servo")) for e in logged]
    used = [False] * len(free)
    lost = 0
    for fault in injected:
        want = None if fault.servo_id == FAST_READ_SENDER else fault.servo_id
        for k, (t, servo) in enumerate(free):
            if not used[k] and servo == want and fault.t_s - 1e-9 <= t <= fault.t_s + MATCH_WINDOW_S:
                used[k] = True
                break
        else:
            lost += 1
    return lost


def one_run(cfg: Any, seed: int, k: int, log_dir: Path) -> dict[str, Any]:
    rng = np.random.default_rng([seed, k])
    smap = cfg.servo_map
    ids = [s.id for s in smap.servos]
    faults, what = _faults(rng, ids)
    t, q = _motion(cfg)
    trajectory, _ = to_servo_trajectory(t, q, cfg.robot.joint_names, smap)
    path = log_dir / f"faults{k}.mcap"
    with sim_session(smap, None, f"faults{k}", faults=faults) as (bus, clock, simbus):
        t0 = clock.now()
        with TrajectoryLog(path) as log:
            report = stream_to_bus(bus, trajectory, smap, log, clock, RATE_HZ, t0=t0)
        violations = goal_violations(simbus, smap, RATE_HZ)
        injected = list(simbus.fault_log)
        dead = set(faults.silent_ids) | (set(ids) if faults.vanished else set())
    events = read_log(path)["/events"]
    logged = [e for e in events if e["kind"] == "exchange_fault"]
    stops = [e for e in events if e["kind"] == "stop"]
    reason = report.stopped_reason
    unsafe = violations > 0 or any(i not in dead for i in report.unreached)
    if what["servo"] is not None and not report.completed:
        blamed_right = f"servo {what['servo']}" in reason
    elif what["kind"] == "lossy":
        blamed_right = report.completed or "servo" not in reason
    else:
        blamed_right = True
    lost = _lost_packet_faults(injected, logged, t0)
    struck = what["kind"] != "lossy" and not report.completed
    if struck and not any(what["kind"] in str(e["data"].get("reason", "")).lower()
                          or (what["kind"] == "vanish" and "port" in str(e["data"].get("reason", "")).lower())
                          or (what["kind"] == "silent" and f"servo {what['servo']}" in str(e["data"].get("reason", "")))
                          for e in stops):
        lost += 1
    return {**what, "completed": report.completed, "reason": reason, "goal_violations": violations,
            "unreached": sorted(report.unreached), "unsafe": unsafe, "misattributed": not blamed_right,
            "injected_packet_faults": len(injected), "logged_exchange_faults": len(logged),
            "missed_reads": sum(report.missed_reads.values()), "retries": report.retries, "lost_events": lost}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--runs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--logs", type=Path, default=ROOT / "out" / "bench" / "faults")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    (args.logs / "baseline").mkdir(parents=True, exist_ok=True)
    cfg = load_robot_config("bw_humanoid")
    t_start = time.perf_counter()
    bar = progress_bar("faulty dry runs", args.quiet)
    runs = []
    for k in range(args.runs):
        runs.append(one_run(cfg, args.seed, k, args.logs))
        bar(k + 1, args.runs)
    attempts, drivers.streamer.STOP_ATTEMPTS = drivers.streamer.STOP_ATTEMPTS, 1
    bar = progress_bar("baseline: one attempt", args.quiet)
    baseline = []
    for k in range(args.runs):
        try:
            baseline.append(one_run(cfg, args.seed, k, args.logs / "baseline"))
        except drivers.BusError as exc:  # the start's first read lost: the old driver raised before the motion
            baseline.append({"raised": str(exc), "unsafe": False, "misattributed": False, "lost_events": 0})
        bar(k + 1, args.runs)
    drivers.streamer.STOP_ATTEMPTS = attempts
    out_base = {"unsafe_stops": sum(r["unsafe"] for r in baseline), "raised": sum("raised" in r for r in baseline),
                "misattributed": sum(r["misattributed"] for r in baseline)}
    out = {"seed": args.seed, "runs": runs, "n": len(runs), "baseline_one_attempt": out_base,
           "unsafe_stops": sum(r["unsafe"] for r in runs), "misattributed": sum(r["misattributed"] for r in runs),
           "lost_events": sum(r["lost_events"] for r in runs),
           "injected_packet_faults": sum(r["injected_packet_faults"] for r in runs),
           "logged_exchange_faults": sum(r["logged_exchange_faults"] for r in runs),
           "seconds": time.perf_counter() - t_start}
    print(f"{'fault':<10}{'runs':>6}{'completed':>10}{'unsafe':>8}{'misattr':>9}{'lost':>6}{'packets':>9}{'logged':>8}")
    for kind in ("lossy", "silent", "overload", "vanish"):
        rs = [r for r in runs if r["kind"] == kind]
        print(f"{kind:<10}{len(rs):>6}{sum(r['completed'] for r in rs):>10}{sum(r['unsafe'] for r in rs):>8}"
              f"{sum(r['misattributed'] for r in rs):>9}{sum(r['lost_events'] for r in rs):>6}"
              f"{sum(r['injected_packet_faults'] for r in rs):>9}{sum(r['logged_exchange_faults'] for r in rs):>8}")
    print(f"runs {out['n']}: unsafe stops {out['unsafe_stops']}, misattributed {out['misattributed']}, "
          f"lost events {out['lost_events']} ({out['seconds']:.0f} s)")
    print(f"baseline (one attempt per exchange at the start and the stop): unsafe stops {out_base['unsafe_stops']}, "
          f"raised before the motion {out_base['raised']}, misattributed {out_base['misattributed']}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
