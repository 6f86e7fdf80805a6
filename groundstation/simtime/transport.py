"""One MAVLink link inside the process: pymavlink messages both ways, with the mock's faults.

:class:`InProcessLink` stands where a UDP link would: the mock system's side is the
:class:`~groundstation.mock.link.MessageLink` interface (`receive`, `send`, `flush`), the
ground station's side :meth:`InProcessLink.post` and :meth:`InProcessLink.deliver`. Each
message takes :data:`ONE_WAY_LATENCY_S` plus the fault's latency to arrive; a link whose
`condition` is down drops everything both ways, and packet loss draws from the link's own
seeded random stream, so a run is the same each time. Messages the ground station posts are
packed with its system and component ID, as MAVSDK's would be.
"""

from __future__ import annotations

import heapq
import math
import random

from pymavlink.dialects.v20 import common as mavlink

from groundstation.mock.link import LinkCondition

#: One way through the link (s): loopback UDP plus a poll of the receiving loop.
ONE_WAY_LATENCY_S = 0.001
GCS_SYSID, GCS_COMPID = 245, 190  # MAVSDK's ground-station identity


class InProcessLink:
    """Both directions of one system's link; times are the simulation's seconds."""

    def __init__(self, seed: int) -> None:
        self.condition = LinkCondition()
        self._rng = random.Random(seed)
        self._encoder = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._up: list[tuple[float, int, mavlink.MAVLink_message]] = []  # to the system
        self._down: list[tuple[float, int, mavlink.MAVLink_message]] = []  # to the ground
        self._count = 0
        self.dropped = 0

    def _lost(self) -> bool:
        c = self.condition
        if c.down or (c.loss_pct > 0 and self._rng.random() * 100.0 < c.loss_pct):
            self.dropped += 1
            return True
        return False

    def _queue(self, queue: list, msg, now_s: float) -> None:
        if self._lost():
            return
        self._count += 1
        due = now_s + ONE_WAY_LATENCY_S + self.condition.latency_ms / 1000.0
        heapq.heappush(queue, (due, self._count, msg))

    @staticmethod
    def _due(queue: list, now_s: float) -> list:
        out = []
        while queue and queue[0][0] <= now_s:
            out.append(heapq.heappop(queue)[2])
        return out

    def next_up_s(self) -> float:
        """When the next message to the system arrives (inf: none under way)."""
        return self._up[0][0] if self._up else math.inf

    def next_down_s(self) -> float:
        """When the next message to the ground station arrives (inf: none under way)."""
        return self._down[0][0] if self._down else math.inf

    # the mock system's side (MessageLink)
    def receive(self, now_s: float) -> list[mavlink.MAVLink_message]:
        """What the ground station sent that has arrived by `now_s`."""
        return self._due(self._up, now_s)

    def send(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self._queue(self._down, msg, now_s)

    def flush(self, now_s: float) -> None:
        """Nothing waits to be sent: latency is realised on delivery."""

    def close(self) -> None:
        self._up.clear()
        self._down.clear()

    # the ground station's side
    def post(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Send `msg` to the system (packed with the ground station's IDs)."""
        msg.pack(self._encoder)
        self._queue(self._up, msg, now_s)

    def deliver(self, now_s: float) -> list[mavlink.MAVLink_message]:
        """What the system sent that has arrived by `now_s`."""
        return self._due(self._down, now_s)
