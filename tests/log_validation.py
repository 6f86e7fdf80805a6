"""Every message of a flight log checked against the schema its channel declares.

JSON channels are validated with the `jsonschema` package against the JSON Schema in the
channel's Schema record, and their `timestamp` must equal the MCAP log time.

Protobuf channels (the foxglove-sdk's FrameTransforms and SceneUpdate) are checked as far as
their encoding allows: the message decodes with the FileDescriptorSet of its Schema record
(mcap-protobuf-support), holds no field the schema does not know, and re-encodes to the same
bytes; and, since protobuf has no required fields, what Foxglove's 3D panel relies on: every
timestamp is the log time, quaternions are unit, colours within [0, 1], every entity sits in
a frame the log's `/tf` defines, and no field is NaN/inf.

Failures are counted per (channel, field): a field is the path of the failing value with
array indices written `[]`, so 1045 bad messages on one field make one line, not 1045.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from google.protobuf.message import DecodeError, Message
from google.protobuf.unknown_fields import UnknownFieldSet
from jsonschema.validators import validator_for
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


@dataclass(frozen=True)
class LogCheck:
    """Messages per channel, and failing messages per channel and per (channel, field)."""

    messages: Counter  # topic → messages
    invalid_messages: Counter  # topic → messages with at least one failure
    invalid_fields: Counter  # (topic, field) → messages failing on that field
    first_error: dict[tuple[str, str], str]  # (topic, field) → the first failure's text
    schemas: dict[str, tuple[str, str]]  # topic → (schema name, message encoding)

    @property
    def total(self) -> int:
        return sum(self.messages.values())

    @property
    def invalid(self) -> int:
        return sum(self.invalid_messages.values())

    def summary(self) -> str:
        """`N messages on C channels, K invalid`, then one line per failing field."""
        lines = [f"{self.total} messages on {len(self.messages)} channels, {self.invalid} invalid"]
        for (topic, where), n in sorted(self.invalid_fields.items()):
            lines.append(
                f"  {topic}: {where}: {n} of {self.messages[topic]} messages "
                f"(first: {self.first_error[topic, where]})"
            )
        return "\n".join(lines)


def check_log(path: str | Path) -> LogCheck:
    """Validate every message of the (closed) MCAP log at `path`."""
    messages, bad_messages, bad_fields = Counter(), Counter(), Counter()
    first: dict[tuple[str, str], str] = {}
    schemas: dict[str, tuple[str, str]] = {}
    checker = _Checker(_frames(path))
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            messages[topic] += 1
            schemas[topic] = (schema.name, channel.message_encoding)
            errors = checker.errors(schema, channel, message)
            bad_messages[topic] += bool(errors)
            for where, text in errors:
                first.setdefault((topic, where), text)
                bad_fields[topic, where] += 1
    return LogCheck(messages, +bad_messages, bad_fields, first, schemas)


def _frames(path) -> set[str]:
    """Every frame the log's FrameTransforms name (parents and children)."""
    frames: set[str] = set()
    factory = DecoderFactory()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.name == "foxglove.FrameTransforms":
                msg = factory.decoder_for(channel.message_encoding, schema)(message.data)
                for tf in msg.transforms:
                    frames |= {tf.parent_frame_id, tf.child_frame_id}
    return frames


class _Checker:
    """Validators per schema, built on first use."""

    def __init__(self, frames: set[str]) -> None:
        self.frames = frames
        self._json: dict[int, object] = {}
        self._protobuf = DecoderFactory()

    def errors(self, schema, channel, message) -> list[tuple[str, str]]:
        """(field, text) of each field of `message` that fails, one entry a field."""
        kind = (schema.encoding, channel.message_encoding)
        if kind == ("jsonschema", "json"):
            return self._json_errors(schema, message)
        if kind == ("protobuf", "protobuf"):
            return self._protobuf_errors(schema, channel, message)
        return [("(encoding)", f"{kind[0]}/{kind[1]} not checked")]

    def _json_errors(self, schema, message) -> list[tuple[str, str]]:
        if schema.id not in self._json:
            doc = json.loads(schema.data)
            cls = validator_for(doc)
            cls.check_schema(doc)
            self._json[schema.id] = cls(doc)
        try:
            decoded = json.loads(message.data)
        except ValueError as exc:
            return [("(message)", f"not JSON: {exc}")]
        found: dict[str, str] = {}
        for e in self._json[schema.id].iter_errors(decoded):
            found.setdefault(_field(e.absolute_path), e.message)
        ts = decoded.get("timestamp") if isinstance(decoded, dict) else None
        if isinstance(ts, dict) and _ns(ts.get("sec", 0), ts.get("nsec", 0)) != message.log_time:
            found.setdefault("timestamp", f"{ts} is not the log time {message.log_time}")
        return sorted(found.items())

    def _protobuf_errors(self, schema, channel, message) -> list[tuple[str, str]]:
        decode = self._protobuf.decoder_for(channel.message_encoding, schema)
        try:
            msg = decode(message.data)
        except (DecodeError, ValueError) as exc:
            return [("(message)", f"does not decode as {schema.name}: {exc}")]
        found: dict[str, str] = {}
        if msg.DESCRIPTOR.full_name != schema.name:
            found["(message)"] = f"decoded as {msg.DESCRIPTOR.full_name}, schema {schema.name}"
        if msg.SerializeToString(deterministic=True) != message.data:
            found.setdefault("(message)", "does not re-encode to the same bytes")
        _walk(msg, "", message.log_time, self.frames, found)
        return sorted(found.items())


def _walk(msg: Message, where: str, log_time: int, frames: set[str], found) -> None:
    """The Foxglove checks of the module docstring, over `msg` and its nested messages."""
    name = msg.DESCRIPTOR.full_name
    if len(UnknownFieldSet(msg)):
        found.setdefault(where or "(message)", "fields the schema does not know")
    if name == "google.protobuf.Timestamp" and _ns(msg.seconds, msg.nanos) != log_time:
        found.setdefault(where, f"{msg.seconds}.{msg.nanos:09d} is not the log time {log_time}")
    elif name == "foxglove.Quaternion":
        norm = math.sqrt(msg.x**2 + msg.y**2 + msg.z**2 + msg.w**2)
        if abs(norm - 1.0) > 1e-9:
            found.setdefault(where, f"quaternion of norm {norm}")
    elif name == "foxglove.Color" and not all(
        0.0 <= c <= 1.0 for c in (msg.r, msg.g, msg.b, msg.a)
    ):
        found.setdefault(where, f"colour {msg.r, msg.g, msg.b, msg.a} outside [0, 1]")
    elif name == "foxglove.SceneEntity" and msg.frame_id not in frames:
        found.setdefault(f"{where}.frame_id", f"frame {msg.frame_id!r} not in /tf")
    for field, value in msg.ListFields():
        path = f"{where}.{field.name}" if where else field.name
        values = value if field.is_repeated else [value]
        if field.is_repeated:
            path += "[]"
        for v in values:
            if isinstance(v, Message):
                _walk(v, path, log_time, frames, found)
            elif isinstance(v, float) and not math.isfinite(v):
                found.setdefault(path, f"{v} is not finite")


def _ns(sec: int, nsec: int) -> int:
    return sec * 10**9 + nsec


def _field(path) -> str:
    out = ""
    for p in path:
        out += "[]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(message)"


def log_messages(path) -> dict[tuple[str, int], list[bytes]]:
    """Every message's bytes in the log at `path`, by (topic, log time)."""
    out: dict[tuple[str, int], list[bytes]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out.setdefault((channel.topic, message.log_time), []).append(message.data)
    return out


def log_channels(path) -> dict[str, tuple[str, str]]:
    """The log's channels: topic → (schema name, message encoding)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {
        c.topic: (summary.schemas[c.schema_id].name, c.message_encoding)
        for c in summary.channels.values()
    }
