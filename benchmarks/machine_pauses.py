"""Machine pauses: stretches when the whole (virtual) machine stopped running anything.

On these shared 2-core VMs every process stops for 5-80 ms a few times a second: one
SCHED_FIFO probe pinned to each CPU, with nothing else running, saw 57 and 62 stalls in 20 s,
55 of the first CPU's overlapping one of the second's. No process on the machine can cause
that (a real-time probe preempts every normal task), so a stretch when *every* CPU's probe
was stalled is the hypervisor's, and a setpoint gap that overlaps one says nothing about the
ground station. :func:`outside_pauses` drops those gaps; what is left is the stream as the
ground station's own load shapes it, comparable between runs.

    with PauseProbe() as probe:
        ...  # the measurement
    pauses = probe.pauses()  # [(start_s, end_s)], time.monotonic()
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import numpy as np

PROBE_PERIOD_S = 0.001
STALL_S = 0.002  # a probe waking this late counts as stalled
MARGIN_S = 0.005  # a gap starting this soon after a pause starts from a wake-up stamp


def _probe(cpu: int, stop, out) -> None:
    """Sleep in PROBE_PERIOD_S steps on `cpu`; report every late wake-up as (due, woke)."""
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        realtime = True
    except (PermissionError, OSError):
        realtime = False
    stalls = []
    due = time.monotonic()
    while not stop.is_set():
        due += PROBE_PERIOD_S
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        woke = time.monotonic()
        if woke - due > STALL_S:
            stalls.append((due, woke))
            due = woke
    out.put((cpu, realtime, stalls))


class PauseProbe:
    """One probe process per CPU this process may run on, for the life of the `with`."""

    def __init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        self._out = ctx.Queue()
        self._cpus = sorted(os.sched_getaffinity(0))
        self._procs = [
            ctx.Process(target=_probe, args=(cpu, self._stop, self._out), daemon=True)
            for cpu in self._cpus
        ]
        self._stalls: dict[int, list[tuple[float, float]]] = {}
        self.realtime = False

    def __enter__(self) -> PauseProbe:
        for p in self._procs:
            p.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        results = [self._out.get(timeout=10) for _ in self._procs]
        for p in self._procs:
            p.join(5)
        self._stalls = {cpu: stalls for cpu, _, stalls in results}
        self.realtime = all(rt for _, rt, _ in results)

    def pauses(self) -> list[tuple[float, float]]:
        """Stretches (monotonic s) when every CPU's probe was stalled at once."""
        common = self._stalls[self._cpus[0]]
        for cpu in self._cpus[1:]:
            common = _intersect(common, self._stalls[cpu])
        return common


def _intersect(a, b) -> list[tuple[float, float]]:
    out, i, j = [], 0, 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if lo < hi:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


def outside_pauses(arrivals: np.ndarray, pauses, margin_s: float = MARGIN_S) -> np.ndarray:
    """The gaps (s) between successive `arrivals` that overlap no pause (a pause also
    spoils the gap starting within `margin_s` after it: its first arrival was stamped by a
    receiver just waking up)."""
    arrivals = np.asarray(arrivals)
    starts, ends = arrivals[:-1], arrivals[1:]
    keep = np.ones(len(starts), dtype=bool)
    for lo, hi in pauses:
        keep &= ~((starts < hi + margin_s) & (ends > lo))
    return (ends - starts)[keep]


def paused_share(pauses, t0_s: float, t1_s: float) -> float:
    """The share of [t0_s, t1_s] the machine spent paused."""
    total = sum(max(0.0, min(hi, t1_s) - max(lo, t0_s)) for lo, hi in pauses)
    return total / (t1_s - t0_s)
