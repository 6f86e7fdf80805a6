"""Where the runner says things: every TickRecord and MissionEvent to every listener."""

from __future__ import annotations

import logging
from collections.abc import Callable

from groundstation.clock import Clock
from groundstation.mission.machine import Outcome, State
from groundstation.mission.records import EventKind, FlownPlan, Listener, MissionEvent, TickRecord

LOG = logging.getLogger("groundstation.mission")


class Publisher:
    """Listeners (a recorder, a TUI) and the events stamped on the flight's `clock` in the
    machine's current `state()`; a broken listener never stops the flight."""

    def __init__(self, clock: Clock, state: Callable[[], State]) -> None:
        self._clock = clock
        self._state = state
        self._listeners: list[Listener] = []

    def add(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def publish(self, record: TickRecord | MissionEvent) -> None:
        for listener in self._listeners:
            try:
                listener(record)
            except Exception:  # a broken listener must never stop the flight
                LOG.exception("listener failed")

    def event(
        self,
        kind: EventKind,
        text: str,
        ok: bool = True,
        source: str = "runner",
        outcome: Outcome | None = None,
        plan: FlownPlan | None = None,
    ) -> None:
        now = self._clock.now_s()
        state = self._state()
        ev = MissionEvent(
            now, self._clock.utc_ns(now), kind, state, text, ok, source, outcome, plan
        )
        LOG.info("[%s] %s: %s", state.value, kind.value, text)
        self.publish(ev)

    def info(self, text: str, ok: bool = True) -> None:
        self.event(EventKind.INFO, text, ok)
