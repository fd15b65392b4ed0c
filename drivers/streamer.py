"""Playing a servo trajectory at a fixed rate, with the safety invariants enforced here, whatever it is given.

Invariants, for every goal the streamer sends:

* it lies within the servo's configured position limits [min_tick, max_tick];
* it differs from the previous goal by at most ``max_ticks_per_s / rate_hz`` (the velocity limit).

A trajectory is played only when it drives exactly the configured servos (each once) at
finite, increasing times; anything else is refused before a packet is sent. Non-finite or
out-of-range goals are clamped toward the limits at the limited speed, and counted in the
report. The start ramps from the present pose to the first sample at ``start_speed_share``
of the velocity limit.

The safe stop: after a completed motion the torque is held or released per ``on_exit``; on
Ctrl-C, a bus error, a hardware error or a crash, per ``on_fault`` (hold, by default: a
standing robot released mid-motion falls). The policy is applied servo by servo, going on
past a servo that does not answer (tried STOP_ATTEMPTS times); each servo's bus watchdog,
armed for the run, is disarmed only once its policy is applied, so a servo the stop could
not reach is stopped by its watchdog. The report names the servos the stop could not reach.

A lossy bus: the bus retries an exchange whose status packet is lost or corrupt; every such
exchange is reported as an ``exchange_fault`` event (which exchange, whose packet, retried or
not). A state read that fails all its retries costs that cycle's state (a ``read_missed``
event naming the servo); the motion goes on, and stops only when one servo misses
``max_missed_reads`` cycles in a row, naming it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .bus import DynamixelBus, ExchangeFault
from .clock import Clock, MonotonicClock
from .control_table import HardwareError, Item
from .errors import BusError, CommError, DriverError, HardwareFault

__all__ = ["ServoLimits", "StreamHooks", "StreamReport", "Streamer", "TrajectoryLike", "ON_EXIT", "check_trajectory"]

ON_EXIT = ("release", "hold")
# setting up and stopping, an exchange is tried this many times (each with the bus's retries) before giving up: on a
# lossy bus a healthy servo's acknowledgement is lost now and then
STOP_ATTEMPTS = 4
DEFAULT_MAX_MISSED_READS = 3  # cycles in a row one servo's state may be missing before the run stops (30 ms at 100 Hz)


class TrajectoryLike(Protocol):
    @property
    def times_s(self) -> np.ndarray: ...

    @property
    def ids(self) -> tuple[int, ...]: ...

    @property
    def goal_ticks(self) -> np.ndarray: ...


@dataclass(frozen=True)
class ServoLimits:
    id: int
    min_tick: int
    max_tick: int
    max_ticks_per_s: float

    def __post_init__(self) -> None:
        if not (self.min_tick <= self.max_tick and self.max_ticks_per_s > 0):
            raise DriverError(f"servo {self.id}: limits need min_tick <= max_tick and a velocity limit > 0")


@dataclass
class StreamHooks:
    """Callbacks for the log: every command, every state read back, every event."""

    on_command: Callable[[float, Mapping[int, int]], None] | None = None
    on_state: Callable[[float, Mapping[int, Mapping[Item, int]]], None] | None = None
    on_event: Callable[[float, str, Mapping[str, Any]], None] | None = None


@dataclass
class StreamReport:
    cycles: int = 0
    missed_cycles: int = 0
    max_late_s: float = 0.0
    clamped_goals: int = 0
    limited_steps: int = 0
    start_cycles: int = 0
    trajectory_start_s: float = float("nan")  # the clock's time at the trajectory's first sample
    completed: bool = False
    stopped_reason: str = ""
    torque_on_exit: str = ""
    stop_policy: str = ""  # the policy the stop applied: on_exit after a completed motion, on_fault otherwise
    unreached: dict[int, str] = field(default_factory=dict)  # servo ID -> why the stop could not apply its policy
    periods_s: list[float] = field(default_factory=list)
    retries: int = 0  # exchanges the bus retried (a status packet missed or corrupt) during the run
    exchange_faults: int = 0  # exchanges whose status packet was missed or corrupt (retried or not), each logged
    missed_reads: dict[int, int] = field(default_factory=dict)  # servo ID (-1: not known) -> state reads missed


def check_trajectory(traj: TrajectoryLike, servo_ids: Sequence[int]) -> str:
    """"" when ``traj`` drives exactly ``servo_ids`` (each once) at finite, strictly increasing times with one
    row of goals per time; otherwise what is wrong, in words."""
    ids = [int(i) for i in traj.ids]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        return f"servo(s) {dup} appear more than once in the trajectory"
    unknown = sorted(set(ids) - set(servo_ids))
    missing = sorted(set(servo_ids) - set(ids))
    if unknown or missing:
        return ("the trajectory's servos do not match the configured ones: "
                + "; ".join(([f"not configured: {unknown}"] if unknown else [])
                            + ([f"configured but not in the trajectory: {missing}"] if missing else [])))
    times = np.asarray(traj.times_s, dtype=float)
    goals = np.asarray(traj.goal_ticks)
    if times.ndim != 1 or len(times) == 0:
        return f"times_s must be a non-empty 1-D array, got shape {times.shape}"
    if goals.shape != (len(times), len(ids)):
        return f"goal_ticks must be (samples, servos) = ({len(times)}, {len(ids)}), got {goals.shape}"
    bad = np.nonzero(~np.isfinite(times))[0]
    if bad.size:
        return f"times_s[{int(bad[0])}] is {times[bad[0]]}: times must be finite"
    back = np.nonzero(np.diff(times) <= 0)[0]
    if back.size:
        k = int(back[0])
        return f"times_s must increase: sample {k + 1} ({times[k + 1]} s) does not come after sample {k} ({times[k]} s)"
    return ""


class Streamer:
    def __init__(self, bus: DynamixelBus, limits: Sequence[ServoLimits], rate_hz: float = 100.0,
                 clock: Clock | None = None, read_every: int = 1, on_exit: str = "release", watchdog_ms: int = 200,
                 start_speed_share: float = 0.25, error_check_every: int = 10, hooks: StreamHooks | None = None,
                 state_items: Sequence[Item] = (Item.PRESENT_POSITION,), fast_read: bool = True,
                 on_fault: str = "hold", max_missed_reads: int = DEFAULT_MAX_MISSED_READS) -> None:
        for name, value in (("on_exit", on_exit), ("on_fault", on_fault)):
            if value not in ON_EXIT:
                raise DriverError(f"{name} must be one of {', '.join(ON_EXIT)}, got {value!r}")
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise DriverError(f"rate_hz must be a positive number, got {rate_hz}")
        self.bus = bus
        self.limits = {lim.id: lim for lim in limits}
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.clock = clock or MonotonicClock()
        self.read_every = max(0, read_every)
        self.on_exit = on_exit
        self.on_fault = on_fault
        self.watchdog_ms = watchdog_ms
        self.start_speed_share = min(max(start_speed_share, 0.01), 1.0)
        self.error_check_every = max(0, error_check_every)
        self.hooks = hooks or StreamHooks()
        self.state_items = tuple(state_items)
        self.fast_read = fast_read
        if not (isinstance(max_missed_reads, int) and max_missed_reads >= 1):
            raise DriverError(f"max_missed_reads must be a whole number >= 1, got {max_missed_reads!r}")
        self.max_missed_reads = max_missed_reads
        self._retries_at_start = 0  # the bus's retry count when the current run began
        self._faults_at_start = 0
        self._missing = (-1, 0)  # the servo (-1: not known) whose state reads failed last, and how many in a row

    # -- the invariants -------------------------------------------------------------------------
    def safe_goal(self, dxl_id: int, desired: float, previous: int, speed_share: float = 1.0) -> tuple[int, bool, bool]:
        """(goal, clamped, step_limited): ``desired`` brought within the limits and the speed bound."""
        lim = self.limits[dxl_id]
        clamped = False
        if not math.isfinite(desired):
            desired, clamped = float(previous), True
        target = min(max(desired, lim.min_tick), lim.max_tick)
        clamped = clamped or target != desired
        max_step = max(1, int(math.floor(lim.max_ticks_per_s * speed_share * self.period_s)))
        step = target - previous
        limited = abs(step) > max_step
        if limited:
            step = math.copysign(max_step, step)
        goal = int(round(previous + step))
        if limited:  # rounding must never exceed the bound
            goal = previous + int(math.copysign(max_step, step))
        return min(max(goal, lim.min_tick), lim.max_tick), clamped, limited

    # -- running ------------------------------------------------------------------------------------
    def _event(self, kind: str, **data: Any) -> None:
        if self.hooks.on_event is not None:
            self.hooks.on_event(self.clock.now(), kind, data)

    def _send(self, goals: dict[int, int]) -> None:
        self.bus.sync_write_goals(goals)
        if self.hooks.on_command is not None:
            self.hooks.on_command(self.clock.now(), dict(goals))

    def _on_exchange_fault(self, fault: ExchangeFault) -> None:
        self._event("exchange_fault", what=fault.what, servo=fault.servo_id, fault=fault.kind, retried=fault.retried,
                    sdk=fault.sdk_result)

    def _tolerant_read(self, ids: Sequence[int], items: Sequence[Item], report: StreamReport
                       ) -> dict[int, dict[Item, int]] | None:
        """A state read during the motion: None when it failed all its retries (the cycle's state is missed);
        raises :class:`CommError` once one servo has missed ``max_missed_reads`` cycles in a row."""
        try:
            state = self.bus.read_items(ids, items, fast=self.fast_read)
        except CommError as exc:
            who = exc.servo_id if exc.servo_id is not None else -1
            streak = self._missing[1] + 1 if self._missing[0] == who else 1
            self._missing = (who, streak)
            report.missed_reads[who] = report.missed_reads.get(who, 0) + 1
            self._event("read_missed", servo=exc.servo_id, in_a_row=streak, sdk=exc.sdk_result)
            if streak >= self.max_missed_reads:
                raise CommError(f"{streak} state reads in a row failed", exc.servo_id, exc.sdk_result) from None
            return None
        self._missing = (-1, 0)
        return state

    def _read_state(self, ids: Sequence[int], report: StreamReport) -> None:
        state = self._tolerant_read(ids, self.state_items, report)
        if state is not None and self.hooks.on_state is not None:
            self.hooks.on_state(self.clock.now(), state)

    def _insist(self, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)``, tried STOP_ATTEMPTS times while the servo does not answer (a port failure, not a
        :class:`CommError`, ends it at once)."""
        for _ in range(STOP_ATTEMPTS - 1):
            try:
                return fn(*args)
            except CommError:
                continue
        return fn(*args)

    def _held_goals(self, ids: Sequence[int]) -> dict[int, int]:
        """The goals of the servos whose torque is on, where they lie within the limits."""
        if not all(self.bus.table(i).has(Item.TORQUE_ENABLE) for i in ids):
            return {}
        rows = {i: (self._insist(self.bus.read, i, Item.TORQUE_ENABLE),
                    self._insist(self.bus.read, i, Item.GOAL_POSITION)) for i in ids}
        return {i: goal for i, (torque, goal) in rows.items()
                if torque and self.limits[i].min_tick <= goal <= self.limits[i].max_tick}

    def _check_hardware(self, ids: Sequence[int], report: StreamReport) -> None:
        if not all(self.bus.table(i).has(Item.HARDWARE_ERROR_STATUS) for i in ids):
            return
        errors = self._tolerant_read(ids, (Item.HARDWARE_ERROR_STATUS,), report)
        for dxl_id, row in (errors or {}).items():
            bits = row[Item.HARDWARE_ERROR_STATUS]
            if bits:
                raise HardwareFault(f"hardware error {HardwareError(bits)!r}", dxl_id, "", bits)

    def play(self, traj: TrajectoryLike) -> StreamReport:
        """Play ``traj``; raises :class:`DriverError` before any packet when it does not match the configured
        servos (see :func:`check_trajectory`)."""
        problem = check_trajectory(traj, list(self.limits))
        if problem:
            raise DriverError(f"refusing to stream: {problem}")
        ids = tuple(int(i) for i in traj.ids)
        times = np.asarray(traj.times_s, dtype=float)
        goals_in = np.asarray(traj.goal_ticks, dtype=float)
        report = StreamReport()
        self._retries_at_start = self.bus.retry_count
        self._faults_at_start = self.bus.exchange_fault_count
        self._missing = (-1, 0)
        saved_hook, self.bus.on_exchange_fault = self.bus.on_exchange_fault, self._on_exchange_fault
        try:
            return self._play(ids, times, goals_in, report)
        finally:
            self.bus.on_exchange_fault = saved_hook

    def _play(self, ids: tuple[int, ...], times: np.ndarray, goals_in: np.ndarray,
              report: StreamReport) -> StreamReport:
        present = self._insist(self.bus.read_items, ids, (Item.PRESENT_POSITION,), self.fast_read)
        previous = {i: int(present[i][Item.PRESENT_POSITION]) for i in ids}
        outside = [i for i in ids if not self.limits[i].min_tick <= previous[i] <= self.limits[i].max_tick]
        if not outside:  # a servo already holding a goal (a run in phases) ramps from that goal, not from where it is
            previous.update(self._held_goals(ids))
        if outside:
            # Reaching the limits would take either a goal outside them or a step above the velocity
            # limit: neither is allowed, so the motion does not start.
            i = outside[0]
            report.stopped_reason = (f"servo {i} is at tick {previous[i]}, outside its limits "
                                     f"[{self.limits[i].min_tick}, {self.limits[i].max_tick}]: move it inside "
                                     "(torque off, by hand) or correct the servo map")
            report.torque_on_exit = "untouched"
            self._event("refused", reason=report.stopped_reason)
            return report
        self._event("start", ids=list(ids), samples=len(times), rate_hz=self.rate_hz, present=dict(previous))
        try:
            for dxl_id in ids:
                self._insist(self.bus.torque, (dxl_id,), True)
            if self.watchdog_ms > 0:
                for dxl_id in ids:
                    self._insist(self.bus.set_watchdog, (dxl_id,), self.watchdog_ms)
                self._event("watchdog_armed", timeout_ms=self.watchdog_ms)
            self._run(ids, times, goals_in, previous, report)
            report.completed = True
        except KeyboardInterrupt:
            report.stopped_reason = "interrupted (Ctrl-C)"
        except HardwareFault as exc:
            report.stopped_reason = f"hardware error: {exc}"
        except BusError as exc:
            report.stopped_reason = f"bus error: {exc}"
        except BaseException as exc:  # a crash is still stopped safely and logged as such, then re-raised
            report.stopped_reason = f"crashed: {type(exc).__name__}: {exc}"
            raise
        finally:
            self._stop(ids, previous, report)
        return report

    def _run(self, ids: tuple[int, ...], times: np.ndarray, goals_in: np.ndarray, previous: dict[int, int],
             report: StreamReport) -> None:
        t0 = self.clock.now()
        k = 0
        last_t = t0

        def cycle_wait() -> None:
            nonlocal k, last_t
            k += 1
            deadline = t0 + k * self.period_s
            now = self.clock.now()
            if now > deadline + self.period_s:  # missed one or more cycles: skip ahead, never burst
                skipped = int((now - deadline) / self.period_s)
                report.missed_cycles += skipped
                k += skipped
                deadline = t0 + k * self.period_s
            report.max_late_s = max(report.max_late_s, max(0.0, now - deadline))
            self.clock.sleep_until(deadline)
            t = self.clock.now()
            report.periods_s.append(t - last_t)
            last_t = t

        def one_cycle(desired: dict[int, float], speed_share: float) -> bool:
            goals, reached = {}, True
            for i in ids:
                g, clamped, limited = self.safe_goal(i, desired[i], previous[i], speed_share)
                report.clamped_goals += clamped
                report.limited_steps += limited
                goals[i] = g
                reached &= g == int(round(min(max(desired[i], self.limits[i].min_tick), self.limits[i].max_tick))) \
                    if math.isfinite(desired[i]) else True
            self._send(goals)
            previous.update(goals)
            report.cycles += 1
            if self.read_every and report.cycles % self.read_every == 0:
                self._read_state(ids, report)
            if self.error_check_every and report.cycles % self.error_check_every == 0:
                self._check_hardware(ids, report)
            return reached

        first = {i: float(goals_in[0, c]) for c, i in enumerate(ids)}
        while not one_cycle(first, self.start_speed_share):  # safe start at a bounded speed
            report.start_cycles += 1
            cycle_wait()
        self._event("trajectory_start")
        cycle_wait()
        t_start = report.trajectory_start_s = self.clock.now()
        rel = times - times[0]
        while True:
            t = self.clock.now() - t_start
            desired = {i: float(np.interp(t, rel, goals_in[:, c])) for c, i in enumerate(ids)}
            one_cycle(desired, 1.0)
            if t >= rel[-1]:
                break
            cycle_wait()
        self._event("trajectory_end", cycles=report.cycles)

    def _stop_one(self, dxl_id: int, policy: str, last_goal: int) -> None:
        """Apply the stop policy to one servo, then disarm its watchdog (left armed if the policy fails).
        Hold re-sends the last goal, which the servo acknowledges; release turns its torque off."""
        if policy == "release":
            self.bus.write(dxl_id, Item.TORQUE_ENABLE, 0)
        else:
            self.bus.write(dxl_id, Item.GOAL_POSITION, last_goal)
        if self.watchdog_ms > 0 and self.bus.table(dxl_id).has(Item.BUS_WATCHDOG):
            self.bus.write(dxl_id, Item.BUS_WATCHDOG, 0)

    def _stop(self, ids: tuple[int, ...], last_goals: Mapping[int, int], report: StreamReport) -> None:
        reason = report.stopped_reason or "completed"
        policy = self.on_exit if report.completed else self.on_fault
        report.stop_policy = policy
        for dxl_id in ids:
            try:
                self._insist(self._stop_one, dxl_id, policy, last_goals[dxl_id])
            except BusError as exc:
                report.unreached[dxl_id] = str(exc)
        done = "released" if policy == "release" else "held"
        watched = [i for i in report.unreached if self.watchdog_ms > 0 and self.bus.table(i).has(Item.BUS_WATCHDOG)]
        fallback = (f"; the bus watchdog ({self.watchdog_ms} ms) stops servo(s) {watched}, holding where they are"
                    if watched else "")
        unwatched = [i for i in report.unreached if i not in watched]
        if unwatched:
            fallback += f"; servo(s) {unwatched} have no watchdog armed: check them"
        faulted = sorted(i for i in self.bus.alerts if i in ids and i not in report.unreached)
        if policy == "hold" and faulted:
            fallback += f"; servo(s) {faulted} report a hardware error: their firmware keeps their torque off"
        if not report.unreached:
            report.torque_on_exit = done + fallback
        elif len(report.unreached) == len(ids):
            report.torque_on_exit = f"unknown: no servo could be reached{fallback}"
        else:
            reached = len(ids) - len(report.unreached)
            report.torque_on_exit = (f"{done} on {reached} of {len(ids)} servos; not reached: "
                                     f"{sorted(report.unreached)}{fallback}")
        if report.unreached:
            self._event("stop_failed", unreached={str(k): v for k, v in report.unreached.items()},
                        torque=report.torque_on_exit)
        report.retries = self.bus.retry_count - self._retries_at_start
        report.exchange_faults = self.bus.exchange_fault_count - self._faults_at_start
        self._event("stop", reason=reason, completed=report.completed, policy=policy, torque=report.torque_on_exit,
                    unreached=sorted(report.unreached), cycles=report.cycles, missed_cycles=report.missed_cycles,
                    clamped_goals=report.clamped_goals, limited_steps=report.limited_steps, retries=report.retries,
                    exchange_faults=report.exchange_faults,
                    missed_reads={str(k): v for k, v in sorted(report.missed_reads.items())})
