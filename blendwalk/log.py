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

__all__ = ["TrajectoryLog", "read_log", "is_complete", "TOPICS", "FOXGLOVE_TOPICS", "write_footsteps"]

_CHUNK_BYTES = 16 * 1024
TOPICS = {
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


def read_log(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """All messages by topic, in file order. Reads a complete log, or everything a killed run left
    before the chunk it was writing (the reader stops at the first incomplete record)."""
    out: dict[str, list[dict[str, Any]]] = {t: [] for t in TOPICS}
    topics: dict[int, str] = {}
    with Path(path).open("rb") as fh:
        try:
            for record in StreamReader(fh).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id, "?")
                    if topic in FOXGLOVE_TOPICS:  # protobuf, for Foxglove: not needed by the review
                        continue
                    out.setdefault(topic, []).append(json.loads(record.data))
        except (EndOfFile, McapError, EOFError, ValueError, OSError, struct_error):
            pass  # a truncated tail: keep what was complete
    return out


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
