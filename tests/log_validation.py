"""Every message of a flight log checked against the schema its channel declares.

JSON channels are validated with the `jsonschema` package against the JSON Schema in the
channel's Schema record, and their `timestamp` must equal the MCAP log time. Failures are
counted per (channel, field): a field is the JSON path of the failing value with array
indices written `[]`, so 1045 bad messages on one field make one line, not 1045.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from jsonschema.validators import validator_for
from mcap.reader import make_reader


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
    validators: dict[int, object] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            messages[topic] += 1
            schemas[topic] = (schema.name, channel.message_encoding)
            errors = _errors(validators, schema, channel, message)
            bad_messages[topic] += bool(errors)
            for where, text in errors:
                first.setdefault((topic, where), text)
                bad_fields[topic, where] += 1
    return LogCheck(messages, +bad_messages, bad_fields, first, schemas)


def _errors(validators, schema, channel, message) -> list[tuple[str, str]]:
    """(field, text) of each field of `message` that fails its schema, one entry a field."""
    if schema.encoding != "jsonschema" or channel.message_encoding != "json":
        return [("(encoding)", f"{schema.encoding}/{channel.message_encoding} not checked")]
    if schema.id not in validators:
        doc = json.loads(schema.data)
        cls = validator_for(doc)
        cls.check_schema(doc)
        validators[schema.id] = cls(doc)
    try:
        decoded = json.loads(message.data)
    except ValueError as exc:
        return [("(message)", f"not JSON: {exc}")]
    found: dict[str, str] = {}
    for e in validators[schema.id].iter_errors(decoded):
        found.setdefault(_field(e.absolute_path), e.message)
    ts = decoded.get("timestamp") if isinstance(decoded, dict) else None
    if isinstance(ts, dict) and ts.get("sec", 0) * 10**9 + ts.get("nsec", 0) != message.log_time:
        found.setdefault("timestamp", f"{ts} is not the log time {message.log_time}")
    return sorted(found.items())


def _field(path) -> str:
    out = ""
    for p in path:
        out += "[]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(message)"
