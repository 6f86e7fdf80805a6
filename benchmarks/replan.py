"""Re-plan rate: solves + gains per second from measured states along the hardware mission.

Run: .venv/bin/python benchmarks/replan.py [--interval 0.1] [--seed 0] [--gain-step 0.002]

The states are the hardware plan's own, every --interval seconds of plan time along both
moving segments (A → B, B → A), each pushed off it at random (σ 2 cm, 0.3°, 2 cm/s,
0.6°/s) with the plan's cable inputs. Each is sent to the re-planner worker
(`groundstation.control.replanner`) as a re-plan to the segment's end at rest, in the time
the segment has left (at least 2 s), warm from the previous re-plan of the same segment
shifted by --interval. Requests go one after another, as fast as answers come; latency is
the caller's clock from request to answer (solve, sweep, feedback table and the transfer
of the answer between the processes). --gain-step is the gains' output grid step (the
feedback table has one row per step: 0.002 s, the default, gives the same gains as a plan
read from a file; a coarser grid makes the table and its transfer smaller). Prints p50/p99
of latency and its parts, the iterations, and the rate end to end; no test asserts these.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from groundstation.control.replanner import GainSettings, Replanner
from groundstation.control.sweep import DEFAULT_MAX_STEP_S
from groundstation.planning.mission import load_mission
from groundstation.planning.planfile import load_plan
from groundstation.planning.planner import MIN_SEGMENT_S
from groundstation.planning.state import PayloadState

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
PUSH_SIGMA = np.array([0.02] * 3 + [np.radians(0.3)] * 3 + [0.02] * 3 + [np.radians(0.6)] * 3)


def percentile_ms(values: list[float], q: float) -> str:
    return f"{np.percentile(values, q) * 1e3:7.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interval", type=float, default=0.1, help="plan time between states")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gain-step", type=float, default=DEFAULT_MAX_STEP_S, help="s")
    args = parser.parse_args()
    mission = load_mission(MISSIONS / "hardware.toml")
    flown = load_plan(MISSIONS / "plans" / "hardware.plan.json")
    rng = np.random.default_rng(args.seed)
    moving = [s for s in flown.segments if s.start != s.to]
    latency, worker, solve, gains, iterations, failures = [], [], [], [], [], []
    started = time.perf_counter()
    with Replanner(mission, GainSettings(max_step_s=args.gain_step)) as replanner:
        replanner.wait_ready()
        ready = time.perf_counter()
        for seg in moving:
            warm_from = None
            for t in np.arange(seg.t_start_s, seg.t_end_s - 1e-9, args.interval):
                x = flown.trajectory.state(t) + rng.normal(0.0, PUSH_SIGMA)
                state = PayloadState.from_arrays(x, flown.trajectory.input(t))
                duration = max(MIN_SEGMENT_S, seg.t_end_s - t)
                replanner.request(
                    state, seg.to, duration_s=duration, warm_from_s=warm_from, deadline_s=10.0
                )
                answer = replanner.wait()
                if not answer.ok:
                    failures.append(f"t = {t:.2f} s: {answer.reason[:120]}")
                    warm_from = None
                    continue
                s = answer.summary
                latency.append(answer.latency_s)
                worker.append(s.worker_time_s)
                solve.append(s.solve_time_s)
                gains.append(s.gains_time_s)
                iterations.append(s.iterations)
                warm_from = args.interval
        finished = time.perf_counter()
    count = len(latency) + len(failures)
    print(
        f"re-planner: worker ready in {ready - started:.1f} s; {count} re-plans along the "
        f"hardware mission every {args.interval:g} s of plan time, gains every "
        f"{args.gain_step:g} s"
    )
    print(f"{'':<26} {'p50':>10} {'p99':>10}")
    for name, values in (
        ("latency, end to end", latency),
        ("  worker (solve + gains)", worker),
        ("    solve (IPOPT)", solve),
        ("    gains (sweep + table)", gains),
    ):
        print(f"{name:<26} {percentile_ms(values, 50)} {percentile_ms(values, 99)}")
    print(f"IPOPT iterations: median {statistics.median(iterations):g}, max {max(iterations)}")
    rate = count / (finished - ready)
    print(f"rate end to end: {rate:.1f} re-plans/s ({len(failures)} failed)")
    for line in failures:
        print(f"  failed at {line}")


if __name__ == "__main__":
    main()
