"""The runner's tasks beside the control loop; actions outlive a stop for a grace time."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Coroutine

LOG = logging.getLogger("groundstation.mission")
ACTION_GRACE_S = 5.0  # a stopping runner still waits this long for a disarm or kill in flight


class Tasks:
    """Tasks spawned beside the loop. An *action* (arm, disarm, kill, land: a command the
    vehicles must answer) is never cut short by a stop before ACTION_GRACE_S; a task that
    fails calls `on_failure(exc)` (the runner: SAFETY)."""

    def __init__(self, on_failure: Callable[[BaseException], None]) -> None:
        self._on_failure = on_failure
        self._all: set[asyncio.Task] = set()
        self._actions: set[asyncio.Task] = set()

    def spawn(self, coro: Coroutine, action: bool = False) -> asyncio.Task:
        task = asyncio.create_task(coro)
        self._all.add(task)
        if action:
            self._actions.add(task)
        task.add_done_callback(self._done)
        return task

    def _done(self, task: asyncio.Task) -> None:
        self._all.discard(task)
        self._actions.discard(task)
        if not task.cancelled() and task.exception() is not None:
            LOG.error("runner task failed", exc_info=task.exception())
            self._on_failure(task.exception())

    async def close(self) -> None:
        """Wait up to ACTION_GRACE_S for the actions, then cancel every task and wait for
        their last words."""
        if self._actions:  # a disarm or kill the vehicles have not ACKed yet
            await asyncio.wait(list(self._actions), timeout=ACTION_GRACE_S)
        tasks = list(self._all)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
