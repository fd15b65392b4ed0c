"""Trajectory logs: MCAP files with JSON-schema channels, written as the run goes.

Channels (JSON): ``/plan`` (the plan's summary and joint trajectory), ``/joint_commands``,
``/joint_states``, ``/events`` (bus events and errors), ``/footsteps``, and from a dry run
with the physics twin ``/body/contacts``, ``/body/track`` and ``/body/verdict``. In
Foxglove's own schemas (protobuf), for its 3D panel: ``/tf`` (``foxglove.FrameTransforms``:
every link of the simulated body in the world, named as the URDF names it, so the panel
shows the robot moving with its URDF loaded) and ``/scene`` (``foxglove.SceneUpdate``:
obstacles, target, footsteps). Messages are stamped with the run's own time (simulated time
in a dry run) from the log's start. Small chunks are flushed to disk as they fill, so an
interrupted run leaves a readable log of what came before.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from struct import error as struct_error
from typing import IO, Any

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

__all__ = ["TrajectoryLog", "read_log", "read_log_checked", "is_complete", "TOPICS", "FOXGLOVE_TOPICS", "write_footsteps"]

_CHUNK_BYTES = 16 * 1024
TOPICS: dict[str, dict[str, Any]] = {
    "/plan": {"type": "object", "properties": {"summary": {"type": "object"}, "joint_names": {"type": "array"},
                                               "times_s": {"type": "array"}, "q_rad": {"type": "array"}}},
    "/joint_commands": {"type": "object", "properties": {"t_s": {"type": "number"}, "goals": {"type": "object"}}},
    "/joint_states": {"type": "object", "properties": {"t_s": {"type": "number"}, "servos": {"type": "object"}}},
    "/footsteps": {"type": "object", "properties": {"t_s": {"type": "number"}, "side": {"type": "string"},
                                                    "x_m": {"type": "number"}, "y_m": {"type": "number"},
                                                    "yaw_rad": {"type": "number"}}},
    "/events": {"type": "object", "properties": {"t_s": {"type": "number"}, "kind": {"type": "string"},
                                                 "data": {"type": "object"}}},
    "/body/contacts": {"type": "object", "properties": {"t_s": {"type": "number"}, "link": {"type": "string"},
                                                        "other": {"type": "string"}, "target": {"type": "boolean"}}},
    "/body/track": {"type": "object", "properties": {"t_s": {"type": "array"}, "root_xy_yaw": {"type": "array"},
                                                     "hand_m": {"type": "array"}}},
    "/body/verdict": {"type": "object", "properties": {"fell": {"type": "boolean"}, "ok": {"type": "boolean"}}},
}
FOXGLOVE_TOPICS = ("/tf", "/scene")


class TrajectoryLog:
    """An MCAP log open for writing; use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream: IO[bytes] = self.path.open("wb")
        self._writer = Writer(self._stream, chunk_size=_CHUNK_BYTES, compression=CompressionType.NONE)
        self._writer.start(profile="", library="blendwalk")
        self._channels: dict[str, int] = {}
        for topic, schema in TOPICS.items():
            sid = self._writer.register_schema(name=topic.strip("/").replace("/", "_"), encoding="jsonschema",
                                               data=json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        for topic, cls in (("/tf", FrameTransforms), ("/scene", SceneUpdate)):
            sid = register_schema(self._writer, cls)
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="protobuf",
                                                                  schema_id=sid)
        self.start_ns = time.time_ns()
        self._closed = False

    def stamp(self, t_s: float) -> int:
        """The log time (ns) of a moment ``t_s`` seconds after the log's start."""
        return self.start_ns + int(round(t_s * 1e9))

    def write(self, topic: str, message: dict[str, Any], t_ns: int | None = None) -> None:
        stamp = time.time_ns() if t_ns is None else t_ns
        self._writer.add_message(self._channels[topic], log_time=stamp, data=json.dumps(message).encode(),
                                 publish_time=stamp)
        self._stream.flush()

    def write_foxglove(self, topic: str, message: Any, t_ns: int) -> None:
        """A message in one of Foxglove's schemas (``/tf``, ``/scene``)."""
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=message.SerializeToString(),
                                 publish_time=t_ns)

    def close(self) -> None:
        if not self._closed:
            self._writer.finish()
            self._stream.close()
            self._closed = True

    def __enter__(self) -> TrajectoryLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_JSON_TYPES: dict[str, tuple[type, ...]] = {"object": (dict,), "array": (list,), "string": (str,),
                                            "number": (int, float), "boolean": (bool,)}
_SERVO_MAP_KEYS = ("id", "min_tick", "max_tick", "max_ticks_per_s", "rad_per_tick")


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and v == v and abs(v) != float("inf")


def _malformed(topic: str, msg: Any) -> str:
    """"" when ``msg`` has the shape its topic's schema (and the review) expects; otherwise what is wrong."""
    if not isinstance(msg, dict):
        return f"a {type(msg).__name__}, not an object"
    properties: dict[str, dict[str, str]] = TOPICS.get(topic, {}).get("properties", {})
    for key, spec in properties.items():
        if key in msg and not (isinstance(msg[key], _JSON_TYPES[spec["type"]])
                               and not (spec["type"] == "number" and not _number(msg[key]))):
            return f"{key} is {str(msg[key])[:40]!r}, not a {spec['type']}"
    if topic == "/joint_commands":
        goals = msg.get("goals")
        if not _number(msg.get("t_s")) or not isinstance(goals, dict) or not all(
                isinstance(v, int) and not isinstance(v, bool) for v in goals.values()):
            return "a command needs t_s and goals {servo ID: tick}"
    if topic == "/joint_states":
        servos = msg.get("servos")
        if not _number(msg.get("t_s")) or not isinstance(servos, dict) or not all(
                isinstance(row, dict) and all(_number(v) for v in row.values()) for row in servos.values()):
            return "a state needs t_s and servos {servo ID: {item: value}}"
    if topic == "/events":
        if not _number(msg.get("t_s")) or not isinstance(msg.get("kind"), str) or not isinstance(msg.get("data"), dict):
            return "an event needs t_s, kind and data"
        data = msg["data"]
        if msg["kind"] == "servo_map" and not (
                _number(data.get("rate_hz")) and data["rate_hz"] > 0 and isinstance(data.get("servos"), list)
                and all(isinstance(s, dict) and all(_number(s.get(k)) for k in _SERVO_MAP_KEYS)
                        and isinstance(s.get("joint"), str) for s in data["servos"])):
            return "a servo_map event needs rate_hz > 0 and servos with " + ", ".join(_SERVO_MAP_KEYS) + ", joint"
    return ""


def read_log_checked(path: str | Path) -> tuple[dict[str, list[dict[str, Any]]], list[str]]:
    """All well-formed messages by topic, in file order, and what is damaged: a record that fails its CRC or cannot
    be parsed before the end of the file (what follows it is lost), a message that is not JSON or not of its
    topic's shape (left out). A log a killed run left, cut short at its end, is not damaged: see :func:`is_complete`."""
    out: dict[str, list[dict[str, Any]]] = {t: [] for t in TOPICS}
    damage: list[str] = []
    malformed: dict[str, tuple[int, str]] = {}
    topics: dict[int, str] = {}
    p = Path(path)
    size = p.stat().st_size
    with p.open("rb") as fh:
        try:
            for record in StreamReader(fh, validate_crcs=True).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id, "?")
                    if topic in FOXGLOVE_TOPICS:  # protobuf, for Foxglove: not needed by the review
                        continue
                    try:
                        msg = json.loads(record.data)
                        why = _malformed(topic, msg)
                    except (ValueError, RecursionError) as exc:
                        why = f"not JSON ({type(exc).__name__})"
                    if why:
                        n, first = malformed.get(topic, (0, why))
                        malformed[topic] = (n + 1, first)
                    else:
                        out.setdefault(topic, []).append(msg)
        except (EndOfFile, McapError, EOFError, ValueError, OSError, struct_error, UnicodeDecodeError) as exc:
            at = fh.tell()
            if not isinstance(exc, EndOfFile | EOFError) or at < size:
                damage.append(f"the file is damaged near byte {at} of {size} ({type(exc).__name__}: "
                              f"{str(exc)[:80]}); what follows is lost")
    damage += [f"{n} malformed message(s) on {topic} left out (the first: {first})"
               for topic, (n, first) in malformed.items()]
    return out, damage


def read_log(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """All well-formed messages by topic, in file order (:func:`read_log_checked` without its report). Reads a
    complete log, or everything a killed run left before the chunk it was writing."""
    return read_log_checked(path)[0]


def is_complete(path: str | Path) -> bool:
    """True when the log was closed properly (it ends with the MCAP footer and magic)."""
    data = Path(path).read_bytes()
    return data.endswith(b"\x89MCAP0\r\n")


def write_footsteps(log: TrajectoryLog, footsteps: Any) -> int:
    """One /footsteps message per row (side: 0 left / 1 right, x, y, yaw, t) of a plan's footsteps; returns the count."""
    n = 0
    for side, x, y, yaw, t in footsteps:
        log.write("/footsteps", {"t_s": float(t), "side": "left" if int(side) == 0 else "right", "x_m": float(x),
                                 "y_m": float(y), "yaw_rad": float(yaw)})
        n += 1
    return n
