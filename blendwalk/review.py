"""Reviewing a trajectory log: commanded against measured, tracking error, velocity against the limit, events."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .errors import UserError
from .log import is_complete, read_log

__all__ = ["ReviewSummary", "review_log", "format_summary"]


@dataclass
class ReviewSummary:
    log: str
    complete: bool
    commands: int
    states: int
    duration_s: float
    max_tracking_error_deg: dict[str, float] = field(default_factory=dict)
    max_temperature_c: dict[str, float] = field(default_factory=dict)  # NaN where the log has no temperatures
    limit_violations: int = 0
    missed_cycles: int = 0
    stop_reason: str = ""
    run_completed: bool = False  # the stream reached the end of the trajectory (the stop event says so)
    torque_at_stop: str = ""
    errors: list[str] = field(default_factory=list)
    pictures: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @property
    def ok(self) -> bool:
        """The run completed, the log is whole, and nothing in it is wrong."""
        return self.complete and self.run_completed and self.limit_violations == 0 and not self.errors


def _is_error(event: dict[str, Any]) -> bool:
    """An event that reports a failure: a refusal, a failed stop, or anything mentioning an error."""
    return event.get("kind") in ("refused", "stop_failed") or "error" in str(event.get("data", {})).lower()


def _series(states: list[dict[str, Any]], servo: str, item: str) -> np.ndarray:
    """One state item of one servo over the log (NaN where a read lacks it)."""
    return np.array([st["servos"].get(servo, {}).get(item, np.nan) for st in states], dtype=float)


def _mismatches(plans: list[dict[str, Any]], servos: list[dict[str, Any]], cmds: list[dict[str, Any]]) -> list[str]:
    """What in the log does not match its own servo map: the plan's joints, the servo IDs commanded."""
    out = []
    mapped = [str(s["joint"]) for s in servos]
    for plan in plans[:1]:
        names = [str(n) for n in plan.get("joint_names", [])]
        unknown = [n for n in names if n not in mapped]
        missing = [j for j in mapped if j not in names]
        if unknown or missing or len(set(names)) != len(names):
            out.append(f"the plan's joints do not match the servo map: no servo for {unknown or 'none'}, "
                       f"no column for {missing or 'none'}" + (", names repeated" if len(set(names)) != len(names) else ""))
    ids = {str(s["id"]) for s in servos}
    stray = sorted({k for c in cmds for k in c.get("goals", {}) if k not in ids})
    if stray:
        out.append(f"commands to servo IDs the servo map does not have: {', '.join(stray)}")
    return out


def review_log(path: Path, out_dir: Path | None = None) -> ReviewSummary:
    """Read a log, check it, and draw its plots (when ``out_dir`` is given)."""
    if not path.is_file():
        raise UserError(f"{path}: no such log file")
    data = read_log(path)
    events = data.get("/events", [])
    maps = [e for e in events if e.get("kind") == "servo_map"]
    if not maps:
        raise UserError(f"{path}: no servo map in the log (was it written by 'blendwalk dry-run' or 'execute'?)")
    servos = maps[0]["data"]["servos"]
    rate = float(maps[0]["data"]["rate_hz"])
    cmds, states = data.get("/joint_commands", []), data.get("/joint_states", [])
    summary = ReviewSummary(str(path), is_complete(path), len(cmds), len(states),
                            float(cmds[-1]["t_s"] - cmds[0]["t_s"]) if cmds else 0.0)
    stops = [e for e in events if e.get("kind") == "stop"]
    if stops:
        last = stops[-1]["data"]
        summary.stop_reason = str(last.get("reason", ""))
        summary.missed_cycles = int(last.get("missed_cycles", 0))
        summary.torque_at_stop = str(last.get("torque", ""))
        summary.run_completed = bool(last.get("completed", summary.stop_reason == "completed"))
    else:
        summary.stop_reason = "no stop event: the run was interrupted before it ended"
    summary.errors = [f"{e['t_s']:.3f} s {e['kind']}: {e['data']}" for e in events if _is_error(e)]
    summary.errors += _mismatches(data.get("/plan", []), servos, cmds)
    t_cmd = np.array([c["t_s"] for c in cmds])
    t_state = np.array([s["t_s"] for s in states])
    per_servo = {}
    for s in servos:
        key = str(s["id"])
        goal = np.array([c["goals"].get(key, np.nan) for c in cmds], dtype=float)
        meas = _series(states, key, "present_position")
        steps = np.abs(np.diff(goal))
        bound = max(1, int(s["max_ticks_per_s"] / rate))
        violations = int(np.sum((goal < s["min_tick"]) | (goal > s["max_tick"])) + np.sum(steps > bound))
        summary.limit_violations += violations
        err = np.abs(np.interp(t_state, t_cmd, goal) - meas) if len(t_state) and len(t_cmd) else np.zeros(0)
        summary.max_tracking_error_deg[s["joint"]] = float(np.degrees(np.nanmax(err) * s["rad_per_tick"])) \
            if err.size else float("nan")
        temp = _series(states, key, "present_temperature")
        summary.max_temperature_c[s["joint"]] = float(np.nanmax(temp)) if np.isfinite(temp).any() else float("nan")
        per_servo[s["joint"]] = (goal, meas, err, steps * rate, s, temp)
    if out_dir is not None and cmds:
        summary.pictures = _plots(out_dir, path.stem, t_cmd, t_state, per_servo, events)
    return summary


def _plots(out_dir: Path, stem: str, t_cmd: np.ndarray, t_state: np.ndarray, per_servo: dict[str, Any],
           events: list[dict[str, Any]]) -> list[str]:
    out_dir.mkdir(parents=True, exist_ok=True)
    n = len(per_servo)
    cols = 4
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(16, 2.4 * rows), squeeze=False)
    for ax, (joint, (goal, meas, _err, _vel, s, _temp)) in zip(axes.ravel(), per_servo.items(), strict=False):
        k = np.degrees(s["rad_per_tick"])
        centre = 0.5 * (s["min_tick"] + s["max_tick"])
        ax.plot(t_cmd, (goal - centre) * k, lw=1.2, label="commanded")
        ax.plot(t_state, (meas - centre) * k, lw=1.0, ls="--", label="measured")
        ax.axhline((s["min_tick"] - centre) * k, color="r", lw=0.6)
        ax.axhline((s["max_tick"] - centre) * k, color="r", lw=0.6)
        ax.set_title(f"{joint} (ID {s['id']})", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.supxlabel("time [s]")
    fig.supylabel("position about the centre of the limits [deg]")
    fig.tight_layout()
    p1 = out_dir / f"{stem}_positions.png"
    fig.savefig(p1, dpi=80)
    plt.close(fig)
    fig, (a1, a2, a4, a3) = plt.subplots(4, 1, figsize=(12, 12), sharex=True)
    for joint, (_goal, _meas, err, vel, s, temp) in per_servo.items():
        if err.size:
            a1.plot(t_state, np.degrees(err * s["rad_per_tick"]), lw=0.8, label=joint)
        if vel.size:
            a2.plot(t_cmd[1:], vel / s["max_ticks_per_s"], lw=0.8)
        if np.isfinite(temp).any():
            a4.plot(t_state, temp, lw=0.8)
    a4.set_ylabel("temperature [deg C]")
    a1.set_ylabel("tracking error [deg]")
    a2.axhline(1.0, color="r", lw=1.0, label="velocity limit")
    a2.set_ylabel("commanded speed / limit")
    a2.legend(fontsize=8)
    kinds = sorted({e["kind"] for e in events})
    for e in events:
        a3.scatter([e["t_s"]], [kinds.index(e["kind"])], s=25, color="r" if _is_error(e) else "k")
    a3.set_yticks(range(len(kinds)))
    a3.set_yticklabels(kinds, fontsize=8)
    a3.set_xlabel("time [s]")
    a3.set_title("bus events and errors")
    fig.tight_layout()
    p2 = out_dir / f"{stem}_tracking.png"
    fig.savefig(p2, dpi=80)
    plt.close(fig)
    return [str(p1.resolve()), str(p2.resolve())]


def format_summary(s: ReviewSummary) -> str:
    lines = [f"log {s.log} ({'complete' if s.complete else 'INCOMPLETE: the run was cut short'}): {s.commands} "
             f"commands, {s.states} state reads over {s.duration_s:.2f} s",
             f"stop: {s.stop_reason}" + (f" (torque {s.torque_at_stop})" if s.torque_at_stop else "")
             + f"; missed cycles: {s.missed_cycles}; limit violations: {s.limit_violations}",
             f"{'joint':<16}{'max tracking error [deg]':>26}{'max temperature [C]':>22}"]
    lines += [f"{j:<16}{e:>26.2f}{s.max_temperature_c.get(j, float('nan')):>22.1f}"
              for j, e in s.max_tracking_error_deg.items()]
    lines += [f"error: {e}" for e in s.errors]
    lines += [f"picture: {p}" for p in s.pictures]
    return "\n".join(lines)
