"""Machine pauses: stretches when the (virtual) machine stopped running a CPU.

On these shared 2-core VMs every process stops for 5-80 ms a few times a second: one
SCHED_FIFO probe pinned to each CPU, with nothing else running, saw 57 and 62 stalls in 20 s,
55 of the first CPU's overlapping one of the second's: mostly the whole VM pauses. A
normal-priority process cannot cause such a stall (a real-time probe preempts every one of
them), so something below the processes took the CPU: the hypervisor (the steal counters in
/proc/stat read 0.0 % over windows where each probe was stalled 8-9 % of the time, so it
does not report it) or a kernel section with interrupts off.

Which CPU the ground station's thread was on is not known, so :func:`net_gaps` takes the
time when *any* probe was stalled out of each setpoint gap. What is left is the stream as
the ground station's own load shapes it, comparable between runs; no gap is dropped, so a
gap the ground station made longer stays longer. :func:`outside_pauses`, which drops the
gaps a pause touched, is the cross-check. (Subtracting only the stretches when every probe
stalled at once left the part of a pause one CPU had beyond the other's: p99s of 17-29 ms
where every other variant gave 11-21 ms.)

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
MARGIN_S = 0.005  # a gap starting this soon after a pause starts from a wake-up


def _probe(cpu: int, ready, stop, out) -> None:
    """Sleep in PROBE_PERIOD_S steps on `cpu`; report every late wake-up as (due, woke)."""
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        realtime = True
    except OSError:
        realtime = False
    stalls = []
    due = time.monotonic()
    ready.release()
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
    """One probe process per CPU this process may run on, probing for the whole `with`
    (entering returns once every probe runs). `realtime` says whether they all got
    SCHED_FIFO: without it, a "pause" may be the ground station's own load."""

    def __init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._ready = ctx.Semaphore(0)
        self._stop = ctx.Event()
        self._out = ctx.Queue()
        self._cpus = sorted(os.sched_getaffinity(0))
        self._procs = [
            ctx.Process(target=_probe, args=(cpu, self._ready, self._stop, self._out), daemon=True)
            for cpu in self._cpus
        ]
        self._stalls: dict[int, list[tuple[float, float]]] = {}
        self.realtime = False

    def __enter__(self) -> PauseProbe:
        for p in self._procs:
            p.start()
        for _ in self._procs:
            if not self._ready.acquire(timeout=30):
                self._stop.set()
                raise RuntimeError("a pause probe did not start")
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        results = [self._out.get(timeout=10) for _ in self._procs]
        for p in self._procs:
            p.join(5)
        self._stalls = {cpu: stalls for cpu, _, stalls in results}
        self.realtime = all(rt for _, rt, _ in results)

    def pauses(self) -> list[tuple[float, float]]:
        """Stretches (monotonic s, sorted, disjoint) when any CPU's probe was stalled."""
        return _union([stall for stalls in self._stalls.values() for stall in stalls])


def _union(intervals) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def net_gaps(arrivals: np.ndarray, pauses) -> np.ndarray:
    """The gaps (s) between successive `arrivals`, each less the time the machine was
    paused within it."""
    arrivals = np.asarray(arrivals)
    starts, ends = arrivals[:-1], arrivals[1:]
    paused = np.zeros(len(starts))
    for lo, hi in pauses:
        paused += np.clip(np.minimum(ends, hi) - np.maximum(starts, lo), 0.0, None)
    return ends - starts - paused


def outside_pauses(arrivals: np.ndarray, pauses, margin_s: float = MARGIN_S) -> np.ndarray:
    """The gaps (s) between successive `arrivals` that overlap no pause, nor start within
    `margin_s` after one: the cross-check of :func:`net_gaps`, which also leaves out the
    scramble for the CPUs right after a pause (a gap's chance of being dropped grows with
    its length, so this shaves the tail a little more where gaps are longer)."""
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
