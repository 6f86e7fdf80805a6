"""Setpoint streaming: the runner's control loop at 50 and 100 Hz, measured at the vehicles.

A receiver process stands in for the four vehicles and the payload (PX4-like HEARTBEAT,
LOCAL_POSITION_NED, SYS_STATUS, BATTERY_STATUS, ODOMETRY) and timestamps every
SET_POSITION_TARGET_LOCAL_NED in a blocking receive, so the figures are the stream as a
vehicle sees it, without the mock's 2 ms physics-loop polling. The ground station side is the
real `Fleet` and `MissionRunner` tick loop, streaming its pre-arm ground-hold phase.

    .venv/bin/python benchmarks/stream.py [--seconds 20]
    .venv/bin/python benchmarks/stream.py --foxglove [--seconds 20] [--repeats 3]

Prints per rate: achieved rate (Hz, and vs the request), inter-arrival p50/p99/max (ms) over
all four vehicles, and the runner process's CPU share (all threads, % of one core); then the
same figures for an empty asyncio loop on the same drift-free schedule in the same process,
measured right after: what the machine alone does to a periodic task, and the ratio of the
two. Each row also gives what benchmarks/machine_pauses.py separates out: the share of the
window a CPU of the VM was paused (on these shared machines 3-20 %, in 5-200 ms pieces), and
p99/max of the net gaps, each gap less the paused time inside it.

With `--foxglove`, per rate and repeat, two rows instead, side by side: the runner with its
flight recorder (the log and its 3D scene, as every flight records), and the same with the
Foxglove live view on (`fly --foxglove`: the SDK's WebSocket server fed by the recorder)
and a WebSocket client in another process subscribed to every channel; then the spread of
p99 and the live − recorder difference of each pair, as measured and net of the pauses.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import multiprocessing as mp
import os
import select
import socket
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from foxglove_client import LiveClient
from machine_pauses import PauseProbe, net_gaps, outside_pauses, paused_share
from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.config import load_fleet, with_urls
from groundstation.fleet.fleet import Fleet
from groundstation.flightlog.live import LiveAddress, LiveServer
from groundstation.flightlog.recorder import flight_channels
from groundstation.mission.config import RunnerConfig
from groundstation.mission.phases import Phase, PhaseTick
from groundstation.mission.profiles import hold
from groundstation.mission.recording import open_flight_log
from groundstation.mission.runner import MissionRunner
from groundstation.mission.shaping import Demand
from groundstation.mock.link import free_udp_ports
from groundstation.planning.planfile import load_plan

ROOT = Path(__file__).resolve().parents[1]
PAYLOAD_SYSID = 100


def _receiver(ports: list[int], seconds: float, out: mp.Queue, ready) -> None:
    """Four vehicles (sysid 1..4) and the payload on `ports`; sets `ready` once sending,
    returns arrival times (s)."""
    socks, encs = [], []
    for i, port in enumerate(ports):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.connect(("127.0.0.1", port))
        socks.append(s)
        sysid = PAYLOAD_SYSID if i == 4 else i + 1
        encs.append(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1))
    arrivals: list[list[float]] = [[] for _ in range(4)]
    ready.set()
    t0 = time.monotonic()
    next_tx = t0
    k = 0
    while time.monotonic() - t0 < seconds:
        now = time.monotonic()
        if now >= next_tx:
            boot_ms = int((now - t0) * 1000)
            for i, (s, enc) in enumerate(zip(socks, encs, strict=True)):
                msgs = []
                if k % 20 == 0:
                    if i < 4:
                        msgs.append(enc.heartbeat_encode(2, 12, 29, 0x03040000, 3))
                        msgs.append(
                            enc.sys_status_encode(
                                0x3FFFFFFF,
                                0x3FFFFFFF,
                                0x3FFFFFFF | mavlink.MAV_SYS_STATUS_PREARM_CHECK,
                                100,
                                12000,
                                1000,
                                95,
                                0,
                                0,
                                0,
                                0,
                                0,
                                0,
                                0,
                                0,
                                0,
                            )
                        )
                        msgs.append(
                            enc.battery_status_encode(0, 0, 0, 2500, [4000] * 10, 1000, -1, -1, 95)
                        )
                    else:
                        msgs.append(enc.heartbeat_encode(18, 8, 0, 0, 4))
                if i < 4:
                    msgs.append(enc.local_position_ned_encode(boot_ms, 0, 0, 0, 0, 0, 0))
                else:
                    msgs.append(
                        enc.odometry_encode(
                            boot_ms * 1000,
                            1,
                            12,
                            0,
                            0,
                            0,
                            [1, 0, 0, 0],
                            0,
                            0,
                            0,
                            0,
                            0,
                            0,
                            [float("nan")] + [0] * 20,
                            [float("nan")] + [0] * 20,
                        )
                    )
                for m in msgs:
                    with contextlib.suppress(ConnectionRefusedError):  # nobody listening yet
                        s.send(m.pack(enc))
            k += 1
            next_tx += 0.02
        ready, _, _ = select.select(socks[:4], [], [], max(0.0, next_tx - time.monotonic()))
        for s in ready:
            i = socks.index(s)
            try:
                data = s.recv(65535)
            except ConnectionRefusedError:
                continue
            t = time.monotonic()
            parser = mavlink.MAVLink(None)
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    arrivals[i].append(t)
                elif m.get_type() == "COMMAND_LONG":  # e.g. the battery rate request: as PX4
                    ack = encs[i].command_ack_encode(m.command, mavlink.MAV_RESULT_ACCEPTED)
                    with contextlib.suppress(ConnectionRefusedError):
                        s.send(ack.pack(encs[i]))
    out.put(arrivals)


async def _stream(
    rate_hz: float, seconds: float, listeners=()
) -> tuple[list[list[float]], float, float]:
    ports = free_udp_ports(5)
    ctx = mp.get_context("spawn")
    out, ready = ctx.Queue(), ctx.Event()
    proc = ctx.Process(target=_receiver, args=(ports, seconds + 8, out, ready))
    proc.start()
    # A loaded machine can take longer to start the receiver than the fleet waits for a
    # first heartbeat.
    if not await asyncio.to_thread(ready.wait, 60):
        raise RuntimeError("the stand-in vehicles did not start")
    urls = [f"udpin://127.0.0.1:{p}" for p in ports]
    config = with_urls(load_fleet(ROOT / "missions" / "fleet.toml"), urls[:4], urls[4])
    fleet = await Fleet.connect(config)
    plan = load_plan(ROOT / "missions" / "plans" / "hardware.plan.json", config.model)
    runner = MissionRunner(fleet, plan, RunnerConfig(rate_hz=rate_hz, controller="baseline"))
    for listener in listeners:  # e.g. the UI's feed (benchmarks/stream_ui.py)
        runner.add_listener(listener)
    task = asyncio.create_task(runner.run())
    await runner.started.wait()
    ground = fleet.snapshot().positions_ned_m()
    # The pre-arm ground hold of TAKE_OFF (the stream PX4 needs before OFFBOARD), as the phase.
    runner._phase = _GroundHold(runner._ctx, ground)
    await asyncio.sleep(1.0)
    cpu0, wall0 = sum(os.times()[:2]), time.monotonic()
    await asyncio.sleep(seconds)
    cpu = sum(os.times()[:2]) - cpu0
    wall = time.monotonic() - wall0
    runner.stop()
    result = await task
    print(
        f"  [{rate_hz:g} Hz] runner ticks {result.ticks}, late by more than a period "
        f"{result.late_ticks}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    fleet.close()
    arrivals = out.get(timeout=30)
    proc.join()
    return [[t for t in a if wall0 - 0.0 <= t <= wall0 + wall] for a in arrivals], cpu / wall, wall


class _GroundHold(Phase):
    """Hold the vehicles where they stand, as TAKE_OFF does before arming."""

    def __init__(self, ctx, ground_ned_m: np.ndarray) -> None:
        super().__init__(ctx)
        self.ground_ned_m = ground_ned_m

    def tick(self, now_s, snap) -> PhaseTick:
        return PhaseTick(Demand(hold(self.ground_ned_m)))


async def _bare_schedule(rate_hz: float, seconds: float) -> np.ndarray:
    """Tick times (s) of an empty loop on the runner's drift-free schedule: what this machine
    alone does to a periodic asyncio task, the baseline for the stream's figures."""
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    k, ticks = 0, []
    while (now := time.monotonic()) - t0 < seconds:
        delay = t0 + k * period - now
        if delay > 0:
            await asyncio.sleep(delay)
        ticks.append(time.monotonic())
        k += 1
        if ticks[-1] - (t0 + (k - 1) * period) > period:
            k = int((time.monotonic() - t0) / period) + 1
    return np.array(ticks)


HEADER = (
    f"{'':<10} {'rate':>6} {'achieved':>9} {'vs req':>7} {'p50 ms':>7} {'p99 ms':>7} "
    f"{'max ms':>7} {'CPU %':>6} {'pause%':>6} {'p99 net':>8} {'max net':>8} {'p99 out':>8}"
    "\n(pause%: the share of the window a CPU of the machine was paused; net: each gap less "
    "the paused time inside it; out: only the gaps no pause touched)"
)


class StreamFigures(NamedTuple):
    """One row's p99 inter-arrival (ms): over the gaps as measured, net of pauses, and over
    the gaps no pause touched."""

    p99_ms: float
    p99_net_ms: float
    p99_out_ms: float


def row(label, rate, probe: PauseProbe, arrivals, cpu_share, wall, extra="") -> StreamFigures:
    """Print one row of HEADER for per-vehicle arrival times (s) measured inside `probe`.
    Without real-time probes the net columns are `--`: their "pauses" could be the
    ground station's own load."""
    pauses = probe.pauses()
    gaps = np.concatenate([np.diff(a) for a in arrivals]) * 1000
    net = np.concatenate([net_gaps(a, pauses) for a in arrivals]) * 1000
    achieved = np.mean([len(a) / wall for a in arrivals])
    p99 = float(np.percentile(gaps, 99))
    out = np.concatenate([outside_pauses(a, pauses) for a in arrivals]) * 1000
    p99_net = float(np.percentile(net, 99)) if probe.realtime else math.nan
    p99_out = float(np.percentile(out, 99)) if probe.realtime else math.nan
    t0, t1 = min(a[0] for a in arrivals), max(a[-1] for a in arrivals)
    cpu = f"{100 * cpu_share:6.1f}" if cpu_share is not None else f"{'--':>6}"
    net_cols = (
        f"{p99_net:8.2f} {net.max():8.2f} {p99_out:8.2f}"
        if probe.realtime
        else f"{'--':>8} {'--':>8} {'--':>8}"
    )
    print(
        f"{label:<10} {rate:6.0f} {achieved:9.2f} {100 * (achieved / rate - 1):+6.2f}% "
        f"{np.percentile(gaps, 50):7.2f} {p99:7.2f} {gaps.max():7.2f} {cpu} "
        f"{100 * paused_share(pauses, t0, t1):6.1f} {net_cols}{extra}",
        flush=True,
    )
    return StreamFigures(p99, p99_net, p99_out)


def warn_unless_realtime(realtime: bool) -> None:
    if not realtime:
        print(
            "WARNING: the pause probes ran without SCHED_FIFO (needs root or CAP_SYS_NICE): "
            "no net figures",
            flush=True,
        )


def _live_client(url: str, out: mp.Queue, stop) -> None:
    """A WebSocket client subscribed to everything on `url` until `stop`; puts
    (messages received, error text or None)."""
    client = LiveClient(url)
    stop.wait()
    client.stop()
    out.put((len(client.messages), None if client.error is None else repr(client.error)))


async def _recorded_stream(rate_hz: float, seconds: float, log_dir: Path, live: bool):
    """:func:`_stream` with the flight recorder attached as `fly` attaches it (scene on);
    with `live`, the Foxglove server too and a client subscribed from another process."""
    config = load_fleet(ROOT / "missions" / "fleet.toml")
    plan_path = ROOT / "missions" / "plans" / "hardware.plan.json"
    plan = load_plan(plan_path, config.model)
    with contextlib.ExitStack() as stack:
        server = None
        if live:
            channels = flight_channels(len(config.vehicles))
            server = stack.enter_context(LiveServer(LiveAddress("127.0.0.1", 0), channels))
        recorder, listener = open_flight_log(
            log_dir, plan, plan_path, "baseline", config, rate_hz, server
        )
        stack.callback(recorder.close)
        client = None
        if server is not None:
            ctx = mp.get_context("spawn")
            out, stop = ctx.Queue(), ctx.Event()
            client = ctx.Process(target=_live_client, args=(server.url, out, stop))
            client.start()
        result = await _stream(rate_hz, seconds, [listener])
        received = ""
        if client is not None:
            stop.set()
            n, error = out.get(timeout=30)
            client.join()
            received = f"  live client: {n} messages" + (f", error {error}" if error else "")
    return result, received


def _foxglove_rows(rates, seconds: float, repeats: int) -> bool:
    """The --foxglove comparison; returns whether every probe ran real-time."""
    realtime = True
    with tempfile.TemporaryDirectory() as tmp:
        for rate in rates:
            pairs = []
            for k in range(repeats):
                pair = []
                for live in (False, True):
                    with PauseProbe() as probe:
                        (arrivals, cpu, wall), received = asyncio.run(
                            _recorded_stream(rate, seconds, Path(tmp) / f"{rate:g}-{k}", live)
                        )
                    label = "+foxglove" if live else "recorder"
                    pair.append(row(label, rate, probe, arrivals, cpu, wall, received))
                    realtime &= probe.realtime
                pairs.append(pair)
            for name, field in (("p99", "p99_ms"), ("p99 net", "p99_net_ms")):
                rec = [getattr(p[0], field) for p in pairs]
                fox = [getattr(p[1], field) for p in pairs]
                diff = [f - r for r, f in zip(rec, fox, strict=True)]
                print(
                    f"{'':<10} {rate:g} Hz {name}: recorder {min(rec):.2f}-{max(rec):.2f} ms, "
                    f"+foxglove {min(fox):.2f}-{max(fox):.2f} ms; +foxglove − recorder per pair "
                    f"{', '.join(f'{d:+.2f}' for d in diff)} ms (median {np.median(diff):+.2f})",
                    flush=True,
                )
    return realtime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument(
        "--foxglove", action="store_true", help="recorder vs recorder + Foxglove live view"
    )
    ap.add_argument("--repeats", type=int, default=3, help="pairs per rate with --foxglove")
    args = ap.parse_args()
    print(HEADER)
    if args.foxglove:
        warn_unless_realtime(_foxglove_rows((50.0, 100.0), args.seconds, args.repeats))
        return
    realtime = True
    for rate in (50.0, 100.0):
        with PauseProbe() as probe:
            arrivals, cpu_share, wall = asyncio.run(_stream(rate, args.seconds))
        stream = row("stream", rate, probe, arrivals, cpu_share, wall)
        realtime &= probe.realtime
        with PauseProbe() as probe:
            bare = asyncio.run(_bare_schedule(rate, args.seconds))
        base = row("empty loop", rate, probe, [bare], None, bare[-1] - bare[0])
        realtime &= probe.realtime
        print(
            f"{'':<10} ratio stream/empty loop: p99 {stream.p99_ms / base.p99_ms:.2f}, "
            f"p99 net {stream.p99_net_ms / base.p99_net_ms:.2f}",
            flush=True,
        )
    warn_unless_realtime(realtime)


if __name__ == "__main__":
    main()
