"""The servo map: which servo drives which joint, its units and its limits.

It lives in the robot TOML next to the ``[robot]`` section::

    [bus]
    port = "/dev/ttyUSB0"
    baud_rate = 1000000
    protocol = 2.0
    on_exit = "hold"             # torque after a completed motion: "hold" (default) or "release"
    on_fault = "hold"            # torque on Ctrl-C or a fault mid-motion: "hold" (default) or "release"

A standing robot whose torque is released falls, so both default to "hold"; a robot on a
stand may say "release". Every movable URDF joint needs a servo: a plan moves them all.

    [servos.l_el]
    id = 8
    model = "XM430-W350"
    zero_offset_ticks = 0         # added to the model's centre tick
    direction = 1                 # or -1
    min_position_rad = 0.02
    max_position_rad = 2.48
    max_velocity_rad_s = 3.85         # the streamer's bound (say where it comes from in a comment)
    # max_acceleration_rad_s2 = ...   # only where the servo or its firmware profile has one
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from planner.model.config_fields import Fields, load_toml

from .servo_models import SERVO_MODELS, ServoModel

__all__ = ["ON_EXIT_CHOICES", "PROTOCOLS", "BusConfig", "ServoMap", "ServoSpec", "load_servo_map"]

ON_EXIT_CHOICES = ("release", "hold")
PROTOCOLS = (1.0, 2.0)
MAX_SERVO_ID = 252
# Below these a motion would stream for hours (a limit of 1e-9 rad/s never ends): a typo, not a servo setting.
MIN_VELOCITY_RAD_S = 0.05
MIN_ACCELERATION_RAD_S2 = 0.05


@dataclass(frozen=True)
class BusConfig:
    port: str
    baud_rate: int
    protocol: float
    on_exit: str  # after a completed motion
    on_fault: str = "hold"  # on Ctrl-C, a bus or hardware error, a crash


@dataclass(frozen=True)
class ServoSpec:
    joint: str
    id: int
    model: ServoModel
    zero_offset_ticks: int
    direction: int
    min_position_rad: float
    max_position_rad: float
    max_velocity_rad_s: float
    max_acceleration_rad_s2: float | None = None  # None: no acceleration limit (the firmware's profile is off)

    def rad_to_tick(self, angle_rad: float) -> int:
        m = self.model
        return int(round(m.center_tick + self.zero_offset_ticks + self.direction * angle_rad / m.rad_per_tick))

    def tick_to_rad(self, tick: int | float) -> float:
        m = self.model
        return float(self.direction * (tick - m.center_tick - self.zero_offset_ticks) * m.rad_per_tick)


@dataclass(frozen=True)
class ServoMap:
    bus: BusConfig
    servos: tuple[ServoSpec, ...]
    source: Path | None = None

    def by_joint(self, joint: str) -> ServoSpec:
        for s in self.servos:
            if s.joint == joint:
                return s
        raise KeyError(f"no servo drives joint {joint!r}; mapped joints: {', '.join(s.joint for s in self.servos)}")

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(s.id for s in self.servos)


def load_servo_map(path: str | Path, joint_limits: Mapping[str, tuple[float, float]] | None = None) -> ServoMap:
    """Read ``[bus]`` and ``[servos.*]`` from a robot TOML.

    ``joint_limits`` (joint name -> URDF (lower, upper)) enables the consistency
    checks: every mapped joint must exist and its servo limits must lie within the URDF's.
    """
    p = Path(path)
    root = Fields(load_toml(p), p)
    root.reject_unknown(["robot", "bus", "servos"])  # a robot TOML: a misspelt [servo.x] must not pass unseen
    bf = root.table("bus")
    bf.reject_unknown(["port", "baud_rate", "protocol", "on_exit", "on_fault"])
    protocol = bf.number("protocol")
    if protocol not in PROTOCOLS:
        raise bf.error("protocol", "1.0 or 2.0", protocol)
    bus = BusConfig(bf.string("port"), bf.integer("baud_rate", minimum=1), protocol,
                    bf.string("on_exit", "hold", choices=ON_EXIT_CHOICES),
                    bf.string("on_fault", "hold", choices=ON_EXIT_CHOICES))
    sf = root.table("servos")
    if not sf.keys():
        raise sf.error("<any>", "at least one [servos.<joint>] table", "none")
    servos: list[ServoSpec] = []
    seen: dict[int, str] = {}
    for joint in sf.keys():
        f = sf.table(joint)
        f.reject_unknown(["id", "model", "zero_offset_ticks", "direction", "min_position_rad", "max_position_rad",
                          "max_velocity_rad_s", "max_acceleration_rad_s2"])
        if joint_limits is not None and joint not in joint_limits:
            raise sf.error(joint, "the name of a movable URDF joint (" + ", ".join(joint_limits) + ")", "unknown joint")
        sid = f.integer("id", minimum=0, maximum=MAX_SERVO_ID)
        if sid in seen:
            raise f.error("id", f"an ID not used by another servo (joint {seen[sid]!r} has {sid})", sid)
        seen[sid] = joint
        model = SERVO_MODELS.get(f.string("model", choices=tuple(SERVO_MODELS)))
        assert model is not None
        if protocol not in model.protocols:
            raise f.error("model", f"a model that speaks protocol {protocol} ({model.name} speaks "
                                   + ", ".join(str(v) for v in model.protocols) + ")", model.name)
        direction = f.integer("direction", 1)
        if direction not in (1, -1):
            raise f.error("direction", "1 or -1", direction)
        lo, hi = f.number("min_position_rad"), f.number("max_position_rad")
        if lo >= hi:
            raise f.error("min_position_rad", f"a value below max_position_rad ({hi})", lo)
        if bus.baud_rate not in model.baud_rates:
            raise bf.error("baud_rate", f"a rate the {model.name} (servo {joint!r}) can be set to: "
                           + ", ".join(str(b) for b in model.baud_rates), bus.baud_rate)
        spec = ServoSpec(joint, sid, model, f.integer("zero_offset_ticks", 0), direction, lo, hi,
                         f.number("max_velocity_rad_s", minimum=MIN_VELOCITY_RAD_S),
                         f.number("max_acceleration_rad_s2", minimum=MIN_ACCELERATION_RAD_S2)
                         if f.has("max_acceleration_rad_s2") else None)
        for key, angle in (("min_position_rad", lo), ("max_position_rad", hi)):
            tick = spec.rad_to_tick(angle)
            if not 0 <= tick <= model.max_tick:
                raise f.error(key, f"an angle the {model.name} can reach (ticks 0..{model.max_tick})",
                              f"{angle} -> tick {tick}")
        if joint_limits is not None:
            ulo, uhi = joint_limits[joint]
            if lo < ulo - 1e-9 or hi > uhi + 1e-9:
                raise f.error("min_position_rad" if lo < ulo - 1e-9 else "max_position_rad",
                              f"limits within the URDF's [{ulo:.3f}, {uhi:.3f}] rad", f"[{lo}, {hi}]")
        servos.append(spec)
    if joint_limits is not None:
        unserved = [j for j in joint_limits if j not in sf.keys()]
        if unserved:
            raise sf.error(unserved[0], "a [servos.<joint>] table for every movable URDF joint (missing: "
                           + ", ".join(unserved) + ")", "none")
    return ServoMap(bus, tuple(servos), p)


