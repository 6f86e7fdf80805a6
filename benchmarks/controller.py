"""Cost of one control tick and of the sweep, measured side by side in one run.

    .venv/bin/python benchmarks/controller.py

A tick is what the runner does per control period: `command(t, x)` plus the setpoint
kinematics for all vehicles. Prints µs per tick (median of repeats), the fraction of a 50 Hz
and a 100 Hz period, and the sweep time per plan file for both gain laws.
"""

from __future__ import annotations

import itertools
import statistics
import time
from pathlib import Path

import numpy as np

from groundstation.control import CableGeometry, controller_for_plan, setpoints_for, sweep
from groundstation.control.sweep import Weights
from groundstation.model import model_for
from groundstation.planning.planfile import load_plan

PLANS = Path(__file__).resolve().parent.parent / "missions" / "plans"


def per_call_us(fn, calls: int, repeats: int = 7) -> float:
    """Median over repeats of the mean wall time per call (µs)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(times)


def tick_figures(plan_path: Path) -> None:
    plan = load_plan(plan_path)
    geom = CableGeometry.from_params(plan.params)
    rng = np.random.default_rng(0)
    for kind in ("ldp", "baseline"):
        ctrl = controller_for_plan(plan, kind)
        ref = plan.trajectory if kind == "ldp" else plan.initial_guess
        # Ticks in flight order at 100 Hz (the baseline warm-starts from the previous tick),
        # states 1 cm / 0.01 rad off the reference.
        times = np.arange(ref.t0_s, ref.tf_s, 0.01)
        states = ref.state(times) + rng.normal(0.0, 0.01, (len(times), 12))
        ticks = itertools.cycle(range(len(times)))

        def command(ctrl=ctrl, times=times, states=states, ticks=ticks):
            k = next(ticks)
            return ctrl.command(float(times[k]), states[k])

        cmd = command()
        calls = 2000 if kind == "ldp" else 300
        t_cmd = per_call_us(command, calls)
        t_kin = per_call_us(lambda cmd=cmd: setpoints_for(cmd, geom), calls)
        t_tick = per_call_us(lambda: setpoints_for(command(), geom), calls)
        print(
            f"  {kind:<8} command {t_cmd:7.1f} µs + kinematics {t_kin:5.1f} µs → tick "
            f"{t_tick:7.1f} µs = {t_tick / 20000:6.2%} of 50 Hz, {t_tick / 10000:6.2%} of 100 Hz"
        )


def sweep_figures(plan_path: Path) -> None:
    plan = load_plan(plan_path)
    model = model_for(plan.params)
    sweep(model, plan.trajectory, Weights.paper(plan.params.n_cables), "lqr")  # warm-up
    w = Weights.paper(plan.params.n_cables)
    for law in ("bryson", "lqr"):
        t0 = time.perf_counter()
        gains = sweep(model, plan.trajectory, w, law)
        dt = time.perf_counter() - t0
        print(
            f"  sweep {law:<6} {dt * 1e3:7.1f} ms for {plan.duration_s:4.1f} s of plan "
            f"({len(gains.t_s)} grid points, {dt / len(gains.t_s) * 1e6:5.1f} µs per step)"
        )


def main() -> None:
    for path in sorted(PLANS.glob("*.plan.json")):
        print(path.name)
        tick_figures(path)
        sweep_figures(path)


if __name__ == "__main__":
    main()
