"""Faults on demand: `KIND:key=value,…` specs and the schedule that applies them.

Kinds (value meaning, allowed range, default):

- `link-loss`   – both directions of the link dropped (no value);
- `packet-loss` – random loss in both directions, value % in [0, 100] (required);
- `latency`     – added one-way delay in both directions, value ms in [0, 10000] (required);
- `battery-low` – the battery's charge set to value (fraction in [0, 1], default 0.12);
- `arm-refuse`  – arming denied with a STATUSTEXT reason (no value);
- `disarm-refuse` – disarming denied with a STATUSTEXT reason, as PX4 denies it in the air
  (no value; the kill still disarms);
- `gust`        – wind of value m/s in [0, 30] (required) blowing toward `dir` degrees
  (0 = north, 90 = east; default 0), on every vehicle and the payload.

Keys: `vehicle` = system ID (default: every vehicle; the payload's ID for link faults),
`at` = seconds after the mock starts (default 0) or `STATE+seconds` / `STATE` (armed only
when someone calls :meth:`FaultSchedule.trigger_state`, e.g. the mission runner on reaching
that state), `duration` in seconds (default: until the mock stops).
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection
from dataclasses import dataclass

KINDS = (
    "link-loss",
    "packet-loss",
    "latency",
    "battery-low",
    "arm-refuse",
    "disarm-refuse",
    "gust",
)
_VALUE_RANGE = {
    "packet-loss": (0.0, 100.0, None),
    "latency": (0.0, 10000.0, None),
    "battery-low": (0.0, 1.0, 0.12),
    "gust": (0.0, 30.0, None),
}
_KEYS = ("vehicle", "at", "duration", "value", "dir")
_STATE_AT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\+([0-9]+(?:\.[0-9]*)?))?$")
MAX_DELAY_S = 1e6


@dataclass(frozen=True)
class Fault:
    """One fault. `at_state` set means: armed `at_s` seconds after that state is reached."""

    kind: str
    vehicle: int | None = None
    at_s: float = 0.0
    at_state: str | None = None
    duration_s: float = math.inf
    value: float | None = None
    dir_deg: float = 0.0

    def describe(self) -> str:
        who = "all" if self.vehicle is None else f"sys {self.vehicle}"
        when = f"{self.at_state}+{self.at_s:g}s" if self.at_state else f"t={self.at_s:g}s"
        val = "" if self.value is None else f" value={self.value:g}"
        return f"{self.kind}[{who}, {when}, {self.duration_s:g}s{val}]"


def parse_fault(text: str, states: Collection[str] | None = None) -> Fault:
    """Parse `KIND:key=value,…`; errors name the field and its allowed range. With `states`,
    an `at=STATE…` must name one of them."""
    kind, _, rest = text.strip().partition(":")
    kind = kind.strip()
    if kind not in KINDS:
        raise ValueError(f"fault {text!r}: kind {kind!r} unknown; allowed {', '.join(KINDS)}")
    fields: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq or key.strip() not in _KEYS:
            raise ValueError(
                f"fault {text!r}: {item!r} is not key=value with key in {', '.join(_KEYS)}"
            )
        fields[key.strip()] = val.strip()

    def number(key: str, lo: float, hi: float) -> float:
        try:
            v = float(fields[key])
        except ValueError:
            raise ValueError(f"fault {text!r}: {key}={fields[key]!r} is not a number") from None
        if not lo <= v <= hi:
            raise ValueError(f"fault {text!r}: {key}={v:g} out of range; allowed [{lo:g}, {hi:g}]")
        return v

    vehicle = None
    if "vehicle" in fields:
        vehicle = int(number("vehicle", 1, 255))
        if vehicle != float(fields["vehicle"]):
            raise ValueError(
                f"fault {text!r}: vehicle={fields['vehicle']} must be an integer "
                f"system ID in [1, 255]"
            )
    at_s, at_state = 0.0, None
    if "at" in fields:
        m = _STATE_AT.match(fields["at"])
        if m:
            at_state, at_s = m.group(1), float(m.group(2) or 0.0)
            if states is not None and at_state not in states:
                raise ValueError(
                    f"fault {text!r}: at={fields['at']}: state {at_state!r} unknown; allowed "
                    f"seconds in [0, {MAX_DELAY_S:g}] or STATE[+seconds] with STATE in "
                    f"{', '.join(states)}"
                )
            if at_s > MAX_DELAY_S:
                raise ValueError(
                    f"fault {text!r}: at={fields['at']}: the delay allowed [0, {MAX_DELAY_S:g}] s"
                )
        else:
            at_s = number("at", 0.0, MAX_DELAY_S)
    duration = number("duration", 0.0, MAX_DELAY_S) if "duration" in fields else math.inf
    value = None
    if kind in _VALUE_RANGE:
        lo, hi, default = _VALUE_RANGE[kind]
        if "value" in fields:
            value = number("value", lo, hi)
        elif default is None:
            raise ValueError(f"fault {text!r}: {kind} needs value in [{lo:g}, {hi:g}]")
        else:
            value = default
    elif "value" in fields:
        raise ValueError(f"fault {text!r}: {kind} takes no value")
    if "dir" in fields and kind != "gust":
        raise ValueError(f"fault {text!r}: dir applies to gust only")
    dir_deg = number("dir", 0.0, 360.0) if "dir" in fields else 0.0
    return Fault(kind, vehicle, at_s, at_state, duration, value, dir_deg)


@dataclass(frozen=True)
class ActiveFault:
    """A fault with its absolute start and end on the mock's clock (s)."""

    fault: Fault
    start_s: float
    end_s: float


class FaultSchedule:
    """Pending, dormant (waiting for a state) and timed faults; mutable, one per mock."""

    def __init__(self, faults=()) -> None:
        self._timed: list[ActiveFault] = []
        self._dormant: list[Fault] = []
        self.version = 0  # counts the faults armed: what a cached view of it checks
        for f in faults:
            self.add(f, now_s=0.0)

    def add(self, fault: Fault, now_s: float) -> None:
        """Schedule a fault: `at` counts from the mock's start (a past `at` means now)."""
        if fault.at_state is not None:
            self._dormant.append(fault)
            return
        self._arm(fault, max(fault.at_s, now_s))

    def inject(self, fault: Fault, now_s: float) -> None:
        """Arm a fault now: it starts after its `at` offset counted from `now_s`."""
        self._arm(fault, now_s + fault.at_s)

    def trigger_state(self, state: str, now_s: float) -> int:
        """Arm the dormant faults waiting for `state`; returns how many."""
        hits = [f for f in self._dormant if f.at_state == state]
        self._dormant = [f for f in self._dormant if f.at_state != state]
        for f in hits:
            self._arm(f, now_s + f.at_s)
        return len(hits)

    def _arm(self, fault: Fault, start_s: float) -> None:
        self._timed.append(ActiveFault(fault, start_s, start_s + fault.duration_s))
        self.version += 1

    def active(self, now_s: float) -> list[Fault]:
        return [a.fault for a in self._timed if a.start_s <= now_s < a.end_s]

    def started_between(self, t0_s: float, t1_s: float) -> list[Fault]:
        """Faults whose start lies in (t0, t1] (for one-shot effects such as battery-low)."""
        return [a.fault for a in self._timed if t0_s < a.start_s <= t1_s]

    def next_change_s(self, after_s: float) -> float:
        """The first start or end of a timed fault later than `after_s` (inf: none)."""
        times = [t for a in self._timed for t in (a.start_s, a.end_s) if t > after_s]
        return min(times, default=math.inf)

    def pending(self) -> list[str]:
        return [f.describe() for f in self._dormant]
