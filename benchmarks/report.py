"""Recorder and report figures, measured in one run.

1. A 10-minute four-vehicle flight written by the recorder at 50 Hz ticks (synthetic clock,
   as fast as it goes): write time, file size, messages.
2. The time to report it (read + figures, and the plots/Markdown/HTML).
3. The recorder's CPU share of one core at a real 50 Hz (wall-clock paced ticks, the calls a
   runner makes per tick), against the same paced loop without the recorder, with and
   without the 3D scene; and the time the control thread spends in recorder calls per tick.
4. The loss of a SIGKILLed writer: seconds between the kill and the last message in its file.

Run: .venv/bin/python benchmarks/report.py [--minutes 10] [--paced-s 20] [--kills 3]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from groundstation.flightlog import FlightMetadata, FlightRecorder, read_flight
from groundstation.flightlog.scene import SceneModel
from groundstation.flightlog.synthetic import write_synthetic_flight
from groundstation.model import PayloadParams
from groundstation.report.cli import REPORT_SCHEMAS
from groundstation.report.energy import analyse
from groundstation.report.render import write_report

RATE_HZ = 50.0
META = FlightMetadata("bench", "bench", "0" * 16, (1, 2, 3, 4), RATE_HZ)
SCENE = SceneModel.of(PayloadParams(), [(0.0, 0.0, 0.0), (1.5, 1.8, -0.9)])


def write_long_log(path: Path, minutes: float) -> None:
    cpu0, t0 = time.process_time(), time.perf_counter()
    write_synthetic_flight(path, duration_s=60.0 * minutes, rate_hz=RATE_HZ)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    log = read_flight(path, schemas=())
    n_msgs = sum(1 for _ in _messages(path))
    flight_s = (log.end_utc_ns - log.start_utc_ns) / 1e9
    size_mb = path.stat().st_size / 1e6
    print(f"log: {flight_s:.0f} s of flight, {n_msgs} messages, {size_mb:.1f} MB")
    print(f"  written in {wall:.2f} s wall, {cpu:.2f} s CPU (incl. the synthetic generator)")
    print(f"  CPU per flight second: {1e3 * cpu / flight_s:.2f} ms -> {100 * cpu / flight_s:.2f} %")


def _messages(path: Path):
    from mcap.records import Message

    from groundstation.flightlog.reader import iter_records

    records, _ = iter_records(path)
    return (r for r in records if isinstance(r, Message))


def time_report(path: Path, out_dir: Path, flight_s: float) -> None:
    t0 = time.perf_counter()
    log = read_flight(path, REPORT_SCHEMAS)
    t1 = time.perf_counter()
    report = analyse(log)
    t2 = time.perf_counter()
    write_report([report], out_dir)
    t3 = time.perf_counter()
    f = report.figures
    print(
        f"report: read {t1 - t0:.2f} s + figures {t2 - t1:.3f} s + plots/md/html {t3 - t2:.2f} s"
        f" = {t3 - t0:.2f} s ({(t3 - t0) / flight_s * 100:.2f} % of the flight's duration)"
    )
    print(
        f"  {f.segment} {f.duration_s:.0f} s: tension var {f.avg_tension_variance_n2:.4f} N², "
        f"power {f.avg_individual_power_w:.2f} W, total {f.avg_total_power_w:.1f} W, "
        f"std {f.avg_power_std_w:.3f} W"
    )


def paced_loop(
    seconds: float, recorder: FlightRecorder | None
) -> tuple[float, np.ndarray, np.ndarray]:
    """Wall-paced 50 Hz ticks; returns (process CPU s, per-tick seconds in recorder calls,
    per-tick wake-up lateness s)."""
    pos, vel = [1.0, 2.0, -3.0], [0.1, 0.0, 0.0]
    x = np.linspace(0, 1, 12)
    sp = np.zeros((4, 3))
    n = round(seconds * RATE_HZ)
    in_calls, late = np.zeros(n), np.zeros(n)
    cpu0, t_start = time.process_time(), time.monotonic()
    for k in range(n):
        time.sleep(max(0.0, t_start + k / RATE_HZ - time.monotonic()))
        late[k] = time.monotonic() - (t_start + k / RATE_HZ)
        if recorder is None:
            continue
        c0 = time.perf_counter()
        utc = time.time_ns()
        for slot in range(4):
            recorder.vehicle(utc, slot, pos, vel, True, "OFFBOARD", True)
            if k % 5 == slot:  # batteries at 10 Hz, each at its own tick
                recorder.battery(utc, slot, 16.2, 11.5, 0.8)
        recorder.cable_command(utc, [2.0, 2.1, 2.0, 1.9], [0.6, 2.5, -2.5, -0.6])
        recorder.setpoints(utc, sp, sp, sp)
        recorder.payload(utc, x, x)  # last, as the runner's listener: it completes the scene
        in_calls[k] = time.perf_counter() - c0
    return time.process_time() - cpu0, in_calls, late


def recorder_cpu_share(tmp: Path, seconds: float) -> None:
    """The paced loop without a recorder, with one writing no 3D scene, and with one writing
    it (every flight's log): the scene is built on the writer thread, so the control
    thread's time in recorder calls must not change, only the process's CPU."""
    idle_cpu, _, idle_late = paced_loop(seconds, None)
    rows = []
    for name, model in (("without the scene", None), ("with the scene", SCENE)):
        with FlightRecorder(tmp / f"paced-{len(rows)}.mcap", META, scene=model) as rec:
            rows.append((name, *paced_loop(seconds, rec)))
    print(
        f"recorder at a real 50 Hz for {seconds:.0f} s (without a recorder: CPU {idle_cpu:.3f} s,"
        f" wake-up lateness p99 {1e3 * np.percentile(idle_late, 99):.2f} ms)"
    )
    for name, cpu, in_calls, late in rows:
        share = (cpu - idle_cpu) / seconds
        print(
            f"  {name:<18}: {100 * share:5.2f} % of one core; control thread in recorder calls "
            f"per tick median {1e6 * np.median(in_calls):.0f} µs, p99 "
            f"{1e6 * np.percentile(in_calls, 99):.0f} µs, max {1e6 * in_calls.max():.0f} µs; "
            f"lateness p99 / max {1e3 * np.percentile(late, 99):.2f} / {1e3 * late.max():.2f} ms"
        )
    (_, cpu0, calls0, _), (_, cpu1, calls1, _) = rows
    print(
        f"  scene / no scene: control thread per tick (median) "
        f"{np.median(calls1) / np.median(calls0):.2f}, recorder CPU "
        f"{(cpu1 - idle_cpu) / (cpu0 - idle_cpu):.2f} (tick budget {1e6 / RATE_HZ:.0f} µs)"
    )


KILL_CHILD = """
import sys
from groundstation.flightlog.scene import SceneModel
from groundstation.flightlog.synthetic import write_synthetic_flight
from groundstation.model import PayloadParams
write_synthetic_flight(sys.argv[1], duration_s=600.0, paced=True)
"""


def killed_writer_loss(tmp: Path, kills: int) -> None:
    rng = np.random.default_rng(7)
    losses = []
    for i in range(kills):
        path = tmp / f"killed{i}.mcap"
        proc = subprocess.Popen([sys.executable, "-c", KILL_CHILD, str(path)])
        while not (path.exists() and path.stat().st_size > 0):
            time.sleep(0.01)
        time.sleep(2.0 + rng.uniform(0.0, 1.0))
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        log = read_flight(path, schemas=())
        losses.append((kill_ns - log.end_utc_ns) / 1e9)
    print(
        f"SIGKILLed writer ({kills} kills): lost {', '.join(f'{s:.3f}' for s in losses)} s "
        f"before the kill (max {max(losses):.3f} s; flush interval 0.5 s)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--paced-s", type=float, default=20.0)
    ap.add_argument("--kills", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        path = tmp / "long.mcap"
        write_long_log(path, args.minutes)
        time_report(path, tmp / "report", 60.0 * args.minutes)
        recorder_cpu_share(tmp, args.paced_s)
        if args.kills:
            killed_writer_loss(tmp, args.kills)


if __name__ == "__main__":
    main()
