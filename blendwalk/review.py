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
from .log import is_complete, read_log_checked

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
    missed_cycles: int = 0  # over every phase's stream
    retries: int = 0  # exchanges the bus retried (missed or corrupt status packets), over every phase
    # exchanges whose status packet was missed or corrupt, by servo ("?": not known, a fast sync read's packet)
    exchange_faults: dict[str, int] = field(default_factory=dict)
    missed_reads: dict[str, int] = field(default_factory=dict)  # cycles whose state read failed, by servo
    stop_reason: str = ""
    run_completed: bool = False  # the stream reached the end of the trajectory (the stop event says so)
    torque_at_stop: str = ""
    errors: list[str] = field(default_factory=list)
    damage: list[str] = field(default_factory=list)  # what of the file could not be read (see read_log_checked)
    pictures: list[str] = field(default_factory=list)
    body: dict[str, Any] | None = None  # the physics twin's verdict (a dry run with the body), or None
    feedforward: str = ""  # how far the legs' fed-forward sag put the goals from the plan ("" when it was off)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @property
    def ok(self) -> bool:
        """The run completed, the log is whole, nothing in it is wrong, and the body (if any) stood and touched
        nothing it should not."""
        body_ok = self.body is None or bool(self.body.get("ok", False))
        return self.complete and self.run_completed and self.limit_violations == 0 and not self.errors and body_ok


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
    try:
        data, damage = read_log_checked(path)
    except OSError as exc:
        raise UserError(f"{path}: cannot read the log ({exc.strerror or exc})") from None
    events = data.get("/events", [])
    maps = [e for e in events if e.get("kind") == "servo_map"]
    if not maps:
        raise UserError(f"{path}: no servo map in the log (was it written by 'blendwalk dry-run' or 'execute'?)")
    servos = maps[0]["data"]["servos"]
    rate = float(maps[0]["data"]["rate_hz"])
    cmds, states = data.get("/joint_commands", []), data.get("/joint_states", [])
    summary = ReviewSummary(str(path), is_complete(path) and not damage, len(cmds), len(states),
                            float(cmds[-1]["t_s"] - cmds[0]["t_s"]) if cmds else 0.0)
    stops = [e for e in events if e.get("kind") == "stop"]
    if stops:
        last = stops[-1]["data"]
        summary.stop_reason = str(last.get("reason", ""))
        summary.missed_cycles = sum(int(e["data"].get("missed_cycles", 0)) for e in stops)
        summary.retries = sum(int(e["data"].get("retries", 0)) for e in stops)
        summary.torque_at_stop = str(last.get("torque", ""))
        summary.run_completed = bool(last.get("completed", summary.stop_reason == "completed"))
    else:
        summary.stop_reason = "no stop event: the run was interrupted before it ended"
    if any(e.get("kind") == "feedforward" for e in events):
        phases = [e["data"] for e in events if e.get("kind") == "phase" and e["data"].get("feedforward_joint")]
        worst = max(phases, key=lambda d: float(d.get("feedforward_max_rad", 0.0)), default=None)
        summary.feedforward = "the legs' sag fed forward" + (
            f": goals up to {float(worst['feedforward_max_rad']):.3f} rad from the plan ({worst['feedforward_joint']}, "
            f"{worst['name']})" if worst else "")
    skipped = [e for e in events if e.get("kind") == "phase_skipped"]
    if skipped:  # a planned phase never streamed: the run did not do what was planned
        summary.run_completed = False
        summary.stop_reason = str(skipped[-1]["data"].get("why", "a planned phase was not run"))
    for kind, into in (("exchange_fault", summary.exchange_faults), ("read_missed", summary.missed_reads)):
        for e in events:
            if e.get("kind") == kind:
                who = e["data"].get("servo")
                key = "?" if who is None else str(who)
                into[key] = into.get(key, 0) + 1
    summary.errors = [f"{e['t_s']:.3f} s {e['kind']}: {e['data']}" for e in events if _is_error(e)]
    summary.errors += _mismatches(data.get("/plan", []), servos, cmds)
    summary.damage = damage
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
    verdicts = data.get("/body/verdict", [])
    summary.body = verdicts[-1] if verdicts else None
    plan = data.get("/plan", [{}])[0] if data.get("/plan") else {}
    if out_dir is not None and cmds:
        summary.pictures = _plots(out_dir, path.stem, t_cmd, t_state, per_servo, events, plan.get("limbs", {}))
        tracks = data.get("/body/track", [])
        if tracks and plan.get("planned_track"):
            summary.pictures.append(_planned_versus_simulated(out_dir, path.stem, plan, tracks[-1],
                                                              data.get("/footsteps", []), summary.body or {}))
    return summary


def _limbs_of(per_servo: dict[str, Any], limbs: dict[str, list[str]]) -> dict[str, list[str]]:
    """Joints by limb as the log names them; joints no limb lists (or an old log without limbs) go to "other"."""
    out = {name: [j for j in joints if j in per_servo] for name, joints in limbs.items()}
    out = {k: v for k, v in out.items() if v}
    rest = [j for j in per_servo if not any(j in v for v in out.values())]
    if rest:
        out["other"] = rest
    return out


def _plots(out_dir: Path, stem: str, t_cmd: np.ndarray, t_state: np.ndarray, per_servo: dict[str, Any],
           events: list[dict[str, Any]], limbs: dict[str, list[str]]) -> list[str]:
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
    groups = _limbs_of(per_servo, limbs)
    fig, axes = plt.subplots(len(groups) + 1, 3, figsize=(16, 2.6 * (len(groups) + 1)), squeeze=False)
    for row, (limb, joints) in enumerate(groups.items()):
        a_err, a_vel, a_temp = axes[row]
        worst_err, worst_speed = ("", 0.0), ("", 0.0)
        for joint in joints:
            _goal, _meas, err, vel, s, temp = per_servo[joint]
            deg = np.degrees(err * s["rad_per_tick"]) if err.size else np.zeros(0)
            share = vel / s["max_ticks_per_s"] if vel.size else np.zeros(0)
            if deg.size:
                a_err.plot(t_state, deg, lw=0.9, label=joint)
                if np.nanmax(deg) > worst_err[1]:
                    worst_err = (joint, float(np.nanmax(deg)))
            if share.size:
                a_vel.plot(t_cmd[1:], share, lw=0.9, label=joint)
                if np.nanmax(share) > worst_speed[1]:
                    worst_speed = (joint, float(np.nanmax(share)))
            if np.isfinite(temp).any():
                a_temp.plot(t_state, temp, lw=0.9, label=joint)
        a_err.set_title(f"{limb}: tracking error, worst {worst_err[0]} {worst_err[1]:.1f} deg", fontsize=9)
        a_vel.set_title(f"{limb}: commanded speed / limit, highest {worst_speed[0]} {worst_speed[1]:.2f}", fontsize=9)
        a_vel.axhline(1.0, color="r", lw=1.0)
        a_temp.set_title(f"{limb}: temperature [deg C]", fontsize=9)
        a_err.set_ylabel("deg")
        for ax in (a_err, a_vel, a_temp):
            ax.tick_params(labelsize=7)
            if ax.lines:
                ax.legend(fontsize=6, ncol=2, loc="upper right")
    a3 = axes[-1, 0]
    kinds = sorted({e["kind"] for e in events})
    for e in events:
        a3.scatter([e["t_s"]], [kinds.index(e["kind"])], s=25, color="r" if _is_error(e) else "k")
    a3.set_yticks(range(len(kinds)))
    a3.set_yticklabels(kinds, fontsize=8)
    a3.set_xlabel("time [s]")
    a3.set_title("bus events and errors (red)", fontsize=9)
    for ax in axes[-1, 1:]:
        ax.axis("off")
    fig.tight_layout()
    p2 = out_dir / f"{stem}_tracking.png"
    fig.savefig(p2, dpi=80)
    plt.close(fig)
    return [str(p1.resolve()), str(p2.resolve())]


def _planned_versus_simulated(out_dir: Path, stem: str, plan: dict[str, Any], track: dict[str, Any],
                              footsteps: list[dict[str, Any]], body: dict[str, Any]) -> str:
    """Top view (root paths, footsteps, target) and side view (hand paths) of the plan against the body."""
    planned = plan["planned_track"]
    p_root, p_hand = np.array(planned["root_xy"]), np.array(planned["hand_m"])
    s_root, s_hand = np.array(track["root_xy_yaw"])[:, :2], np.array(track["hand_m"])
    target = plan.get("target_m")
    fig, (top, side) = plt.subplots(1, 2, figsize=(14, 6))
    for f in footsteps:
        top.plot([f["x_m"]], [f["y_m"]], marker="s", ms=6, ls="", alpha=0.6,
                 color="#9467bd" if f["side"] == "left" else "#17becf")
    top.plot(p_root[:, 0], p_root[:, 1], lw=1.8, label="planned root")
    top.plot(s_root[:, 0], s_root[:, 1], lw=1.4, ls="--", label="simulated root (physics twin)")
    top.plot(p_hand[:, 0], p_hand[:, 1], lw=1.0, color="tab:green", alpha=0.7, label="planned hand")
    top.plot(s_hand[:, 0], s_hand[:, 1], lw=1.0, ls="--", color="tab:red", alpha=0.7, label="simulated hand")
    side.plot(p_hand[:, 0], p_hand[:, 2], lw=1.5, color="tab:green", label="planned hand")
    side.plot(s_hand[:, 0], s_hand[:, 2], lw=1.2, ls="--", color="tab:red", label="simulated hand")
    if target is not None:
        for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
            ax.plot([target[i]], [target[j]], marker="*", ms=14, color="k", ls="", label="target")
    verdict = ("FELL at {:.2f} s".format(body["fell_at_s"]) if body.get("fell") else "stood") if body else ""
    top.set_title(f"top view: {verdict}; placement error at the hand-over "
                  + (f"{body['placement_error_m'] * 1000:.0f} mm" if body.get("placement_error_m") is not None
                     else "n/a"), fontsize=10)
    hand = body.get("hand_error_m")
    side.set_title("side view (x-z): hand to target at the stroke "
                   + (f"{hand * 1000:.1f} mm" if hand is not None else "n/a"), fontsize=10)
    for ax, (xl, yl) in ((top, ("x [m]", "y [m]")), (side, ("x [m]", "z [m]"))):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    out = out_dir / f"{stem}_body.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return str(out.resolve())


def _fault_line(what: str, by_servo: dict[str, int]) -> str:
    order = sorted(by_servo.items(), key=lambda kv: (-kv[1], kv[0]))
    return f"{what}: {sum(by_servo.values())} (by servo: " + ", ".join(
        f"{'fast sync read' if k == '?' else k} {n}" for k, n in order) + ")"


def format_summary(s: ReviewSummary) -> str:
    state = "complete" if s.complete else ("DAMAGED: " + "; ".join(s.damage) if s.damage
                                           else "INCOMPLETE: the run was cut short")
    lines = [f"log {s.log} ({state}): {s.commands} "
             f"commands, {s.states} state reads over {s.duration_s:.2f} s",
             f"stop: {s.stop_reason}" + (f" (torque {s.torque_at_stop})" if s.torque_at_stop else "")
             + f"; missed cycles: {s.missed_cycles}; retried exchanges: {s.retries}; limit violations: "
             f"{s.limit_violations}",
             *([_fault_line("status packets missed or corrupt", s.exchange_faults)] if s.exchange_faults else []),
             *([_fault_line("state reads missed", s.missed_reads)] if s.missed_reads else []),
             *([f"{s.feedforward}; the goal-present column below includes it (the body's verdict tracks the "
                  "plan)"] if s.feedforward else []),
             f"{'joint':<16}{'max goal-present [deg]':>26}{'max temperature [C]':>22}"]
    lines += [f"{j:<16}{e:>26.2f}{s.max_temperature_c.get(j, float('nan')):>22.1f}"
              for j, e in s.max_tracking_error_deg.items()]
    lines += [f"error: {e}" for e in s.errors]
    if s.body is not None:
        from .physics import format_verdict, verdict_from_dict

        lines.append(format_verdict(verdict_from_dict(s.body)))
    lines += [f"picture: {p}" for p in s.pictures]
    return "\n".join(lines)
