"""What the screen shows, folded from the runner's records: the latest tick, short histories
for the plots, the preflight checklist, alarms and the event log.

`FlightView.ingest` takes every :class:`TickRecord` and :class:`MissionEvent` in order (and
the UI's own :class:`LogLine` notes, and :class:`SideDown` if the flight side dies). Time
comes only from the records, never from a clock, so the same records always give the same
view.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from groundstation.fly.wire import LogLine
from groundstation.mission.machine import Event, State, Verdict
from groundstation.mission.preflight import Check
from groundstation.mission.records import EventKind, MissionEvent, TickRecord

HISTORY_TICKS = 1000  # 20 s at 50 Hz
LOG_LINES = 300
ALARM_SHOWN_S = 10.0  # an alarm stays on the banner this long after it fired


@dataclass(frozen=True)
class SideDown:
    """The flight side (fleet and runner, a process of its own) is gone: nothing streams
    setpoints any more and the vehicles are left to PX4's offboard-loss failsafe."""

    t_utc_ns: int
    text: str


@dataclass
class FlightView:
    """The folded state of the flight as the UI shows it; see the module docstring."""

    n_vehicles: int = 4
    state: State = State.GROUND
    last_tick: TickRecord | None = None
    now_s: float = math.nan
    ticks: int = 0
    tension_n: list[deque[float]] = field(default_factory=list)
    power_w: list[deque[float]] = field(default_factory=list)
    log: deque[LogLine] = field(default_factory=lambda: deque(maxlen=LOG_LINES))
    preflight: dict[str, Check] = field(default_factory=dict)
    alarm_text: str = ""
    alarm_s: float = -math.inf
    safety_reasons: list[str] = field(default_factory=list)
    kill_requested_s: float | None = None
    last_command: LogLine | None = None
    side_down: str = ""  # why the flight side is gone; shown until the UI ends
    _preflight_open: bool = False

    def __post_init__(self) -> None:
        self.tension_n = [deque(maxlen=HISTORY_TICKS) for _ in range(self.n_vehicles)]
        self.power_w = [deque(maxlen=HISTORY_TICKS) for _ in range(self.n_vehicles)]

    def ingest(self, item: TickRecord | MissionEvent | LogLine) -> None:
        if isinstance(item, TickRecord):
            self._tick(item)
        elif isinstance(item, MissionEvent):
            self._event(item)
        elif isinstance(item, SideDown):
            self.side_down = item.text
            self.log.append(LogLine(item.t_utc_ns, "alarm", item.text, ok=False))
        else:
            self.log.append(item)
            self._preflight_open = False

    def _tick(self, rec: TickRecord) -> None:
        self.last_tick = rec
        self.state = rec.state
        self.now_s = rec.snapshot.t_mono_s
        self.ticks += 1
        tensions = rec.command.tensions_n if rec.command is not None else None
        for i, v in enumerate(rec.snapshot.vehicles[: self.n_vehicles]):
            self.tension_n[i].append(float(tensions[i]) if tensions is not None else math.nan)
            self.power_w[i].append(v.battery_power_w)

    def _event(self, ev: MissionEvent) -> None:
        self.now_s = ev.t_mono_s if math.isnan(self.now_s) else max(self.now_s, ev.t_mono_s)
        self.log.append(LogLine(ev.t_utc_ns, ev.kind.value, ev.text, ev.ok))
        if ev.kind is EventKind.PREFLIGHT:
            if not self._preflight_open:
                self.preflight = {}
                self._preflight_open = True
            name, _, reason = ev.text.partition(": ")
            self.preflight[name] = Check(name, ev.ok, reason)
            return
        self._preflight_open = False
        out = ev.outcome
        if ev.kind is EventKind.COMMAND:
            self.last_command = self.log[-1]
        if ev.kind is EventKind.ALARM:
            self.alarm_text, self.alarm_s = ev.text, ev.t_mono_s
        if out is not None and out.event is Event.KILL:
            pending = out.verdict is Verdict.STAY
            self.kill_requested_s = ev.t_mono_s if pending else None
        if out is None or out.verdict is not Verdict.MOVE:
            return
        if ev.kind is EventKind.TRANSITION:
            self.state = out.after
            if out.before is State.GROUND:
                self.safety_reasons = []  # a new flight
        elif out.after is State.SAFETY and out.before is not State.SAFETY:
            self.safety_reasons.append(ev.text)

    @property
    def alarm_showing(self) -> bool:
        """An alarm fired within the last ALARM_SHOWN_S (by the records' clock)."""
        return bool(self.alarm_text) and self.now_s - self.alarm_s <= ALARM_SHOWN_S

    def spread(self, series: list[deque[float]]) -> deque[float]:
        """max − min across vehicles, per tick (NaN where any is NaN)."""
        out: deque[float] = deque(maxlen=HISTORY_TICKS)
        for row in zip(*series, strict=False):
            out.append(max(row) - min(row) if all(v == v for v in row) else math.nan)
        return out
