"""The pipe between the UI process and the flight side (:mod:`groundstation.fly.side`).

Flight side → UI: one pickled ``(SideStatus, [records…])`` message every BATCH_S with
everything published since the last one (TickRecord, MissionEvent, LogLine, FlightOver), so
the flight side pays one `pickle.dumps` and one write per batch, on a thread of its own, never
on the control loop. UI → flight side: small tuples, see :class:`ToSide`.
"""

from __future__ import annotations

import pickle
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection

from groundstation.mission.machine import State
from groundstation.mission.records import TickRecord
from groundstation.mission.result import FlightResult

BATCH_S = 0.03  # ≈ 33 batches/s: the UI (20 Hz) never waits for one more than a frame
MAX_TICKS_PER_BATCH = 500  # a UI that stopped reading costs older ticks, never events


@dataclass(frozen=True)
class LogLine:
    """One line of the event log: a runner event, a captured library log line, a UI note."""

    t_utc_ns: int
    kind: str
    text: str
    ok: bool = True


class ToSide:
    """The messages the UI sends: ``(COMMAND, Command, source, pressed_s)`` (when it was
    pressed, in the flight's clock; None before the first record), ``(GAMEPAD_LOST, name)``,
    ``(STOP,)`` (end the session; airborne, that is SAFETY first)."""

    COMMAND = "command"
    GAMEPAD_LOST = "gamepad_lost"
    STOP = "stop"


@dataclass(frozen=True)
class SideStatus:
    """The flight side's state as of a batch (what the app reads between records)."""

    state: State = State.GROUND
    selected: int = 0
    loaded: int | None = None  # index into the plans of the runner now running
    runner_started: bool = False  # that runner is ticking and takes commands
    error: str | None = None


@dataclass(frozen=True)
class FlightOver:
    """A flight ended (landed, killed or refused): its result and its MCAP log."""

    result: FlightResult
    log_path: str | None


class BatchSender:
    """Flight side: :meth:`append` (any thread; a deque append) queues a record; a thread sends
    the queue with ``status()`` every `period_s`. ``on_broken()`` is called once when the
    pipe is gone (the UI process died or closed it)."""

    def __init__(
        self,
        conn: Connection,
        status: Callable[[], SideStatus],
        on_broken: Callable[[], None],
        period_s: float = BATCH_S,
    ) -> None:
        self._conn = conn
        self._status = status
        self._on_broken = on_broken
        self._period_s = period_s
        self._queue: deque = deque()
        self._closing = threading.Event()
        self._broken = False
        self._thread = threading.Thread(target=self._run, name="batch-sender", daemon=True)

    def append(self, record) -> None:
        self._queue.append(record)

    def start(self) -> None:
        self._thread.start()

    def close(self, timeout_s: float = 5.0) -> None:
        """Send what is left, then stop the thread."""
        self._closing.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def _run(self) -> None:
        while not self._closing.wait(self._period_s):
            if not self._flush():
                return
        self._flush()

    def _flush(self) -> bool:
        queue, batch = self._queue, []
        while queue:
            batch.append(queue.popleft())
        ticks = sum(isinstance(r, TickRecord) for r in batch)
        if ticks > MAX_TICKS_PER_BATCH:
            drop = ticks - MAX_TICKS_PER_BATCH
            kept = []
            for r in batch:
                if drop and isinstance(r, TickRecord):
                    drop -= 1
                    continue
                kept.append(r)
            batch = kept
        try:
            self._conn.send_bytes(pickle.dumps((self._status(), batch), pickle.HIGHEST_PROTOCOL))
        except (OSError, ValueError):  # broken pipe, or closed on our side
            if not self._broken:
                self._broken = True
                self._on_broken()
            return False
        return True


def receive_batches(conn: Connection, on_batch: Callable[[SideStatus, list], None]) -> None:
    """UI side: hand every batch to `on_batch` until the flight side's end of the pipe closes
    (it exited, or died)."""
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            return
        status, batch = pickle.loads(data)
        on_batch(status, batch)
