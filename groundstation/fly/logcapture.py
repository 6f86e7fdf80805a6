"""Library log lines into the event log instead of the terminal the UI draws on.

MAVSDK's C++ library prints to stdout unless a `mavsdk.log_subscribe` callback takes its
messages; the fleet routes them to the Python logger "mavsdk" (groundstation.fleet.fleet).
While the UI runs, those records and the ground station's own warnings go into the UI's feed
and nowhere else.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

from groundstation.fly.wire import LogLine

if TYPE_CHECKING:
    from groundstation.fly.wire import BatchSender

CAPTURED: dict[str, int] = {"mavsdk": logging.INFO, "groundstation": logging.WARNING}


class FeedHandler(logging.Handler):
    """Appends each record as a LogLine to `feed` (a deque, or the flight side's
    :class:`~groundstation.fly.wire.BatchSender`: appends are thread-safe, and MAVSDK logs
    from its own threads), stamped with `utc_ns()` when it comes: the flight's UTC, so the
    lines fall in order among the runner's events when the flight runs on a simulator's
    clock."""

    def __init__(self, feed: deque | BatchSender, utc_ns: Callable[[], int] = time.time_ns):
        super().__init__()
        self.feed = feed
        self.utc_ns = utc_ns

    def emit(self, record: logging.LogRecord) -> None:
        ok = record.levelno < logging.WARNING
        text = f"{record.levelname.lower()}: {record.getMessage()}"
        self.feed.append(LogLine(self.utc_ns(), record.name, text, ok))


@contextlib.contextmanager
def captured_logs(
    feed: deque | BatchSender, utc_ns: Callable[[], int] = time.time_ns
) -> Iterator[FeedHandler]:
    """Route the CAPTURED loggers to `feed` only (no propagation to stderr) until exit."""
    handler = FeedHandler(feed, utc_ns)
    saved = []
    for name, level in CAPTURED.items():
        logger = logging.getLogger(name)
        saved.append((logger, logger.level, logger.propagate))
        logger.addHandler(handler)
        logger.setLevel(level)
        logger.propagate = False
    try:
        yield handler
    finally:
        for logger, level, propagate in saved:
            logger.removeHandler(handler)
            logger.setLevel(level)
            logger.propagate = propagate
