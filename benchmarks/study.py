"""Gust-study throughput: flights per second one seed a call, vectorised, and on Dask.

    .venv/bin/python benchmarks/study.py [--seeds 96] [--single-seeds 8] [--plan paper-tf5]

For each controller, seeds of one plan (gust σ 2.5 m/s redrawn every step, 200 Hz) are flown
three ways, side by side in one run: `simulate` once per seed (the first --single-seeds
seeds: its cost per flight does not depend on how many), `simulate_batch` with all --seeds
in one call, and `groundstation study`'s Dask path (a local cluster of this machine's
cores, one chunk of seeds per worker). The controller is built once outside the timing for
the first two; the Dask figure covers the whole study, so it includes building the
controller on a worker (the build time is shown) and sending it to the others; the
cluster's start-up is shown apart. Ratios are against the one-seed path of the same run;
the machine is shared, so read the ratios rather than the absolute figures. The three
paths' figures are checked equal to round-off.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from groundstation.control.factory import controller_for_plan, reference_of
from groundstation.model import model_for
from groundstation.planning.planfile import load_plan
from groundstation.sim.closed_loop import SimConfig, simulate, simulate_batch
from groundstation.sim.disturbance import Gust
from groundstation.sim.metrics import batch_metrics, run_metrics
from groundstation.study.schedule import dask_client, run_study
from groundstation.study.spec import parse_study

PLANS = Path(__file__).resolve().parent.parent / "missions" / "plans"
GUST_SIGMA_MPS = 2.5


def main() -> None:
    cores = len(os.sched_getaffinity(0))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=96)
    parser.add_argument("--single-seeds", type=int, default=8)
    parser.add_argument("--plan", default="paper-tf5")
    parser.add_argument("--workers", type=int, default=cores)
    args = parser.parse_args()
    plan_path = PLANS / f"{args.plan}.plan.json"
    plan = load_plan(plan_path)
    model = model_for(plan.params)
    config = SimConfig(gust=Gust(GUST_SIGMA_MPS))
    seeds = list(range(args.seeds))
    per_task = -(-args.seeds // args.workers)
    print(
        f"{args.plan} (tf {plan.duration_s:g} s), gust σ {GUST_SIGMA_MPS} m/s, 200 Hz, "
        f"{args.seeds} seeds ({args.single_seeds} one a call); Dask: {args.workers} workers "
        f"on {cores} cores, "
        f"{per_task} seeds a task; load average {os.getloadavg()[0]:.1f}"
    )
    t0 = time.perf_counter()
    with dask_client(None, args.workers) as client:
        startup_s = time.perf_counter() - t0
        print(f"local cluster start-up {startup_s:.1f} s (not in the figures below)")
        print(
            f"{'controller':<10} {'build':>7} {'one seed a call':>18} {'vectorised':>24} "
            f"{'Dask':>24}"
        )
        for kind in ("ldp", "baseline"):
            t = time.perf_counter()
            ctrl = controller_for_plan(plan, kind)
            build_s = time.perf_counter() - t
            ref = reference_of(plan, "optimal" if kind == "ldp" else "initial")

            t = time.perf_counter()
            one = [
                run_metrics(simulate(model, ctrl, ref, config, np.random.default_rng(s)))
                for s in seeds[: args.single_seeds]
            ]
            one_rate = len(one) / (time.perf_counter() - t)

            t = time.perf_counter()
            rngs = [np.random.default_rng(s) for s in seeds]
            vec = batch_metrics(simulate_batch(model, ctrl, ref, config, rngs))
            vec_rate = len(seeds) / (time.perf_counter() - t)

            study = parse_study(
                {
                    "plans": [str(plan_path)],
                    "controllers": [kind],
                    "gust_sigma_mps": [GUST_SIGMA_MPS],
                    "seeds": args.seeds,
                    "seeds_per_task": per_task,
                },
                "benchmark",
                Path("/"),
            )
            t = time.perf_counter()
            rows = run_study(study, client)
            dask_rate = len(rows) / (time.perf_counter() - t)

            for a, b, c in zip(one, vec, (r.metrics for r in rows), strict=False):
                assert np.isclose(a.tracked_cost_n2, b.tracked_cost_n2, rtol=1e-9)
                assert np.isclose(a.tracked_cost_n2, c.tracked_cost_n2, rtol=1e-9)
            for b, c in zip(vec, (r.metrics for r in rows), strict=True):
                assert np.isclose(b.tracked_cost_n2, c.tracked_cost_n2, rtol=1e-9)
            print(
                f"{kind:<10} {build_s:>6.2f}s {one_rate:>8.2f} flights/s "
                f"{vec_rate:>8.2f} flights/s ({vec_rate / one_rate:>4.1f}×) "
                f"{dask_rate:>8.2f} flights/s ({dask_rate / one_rate:>4.1f}×)"
            )


if __name__ == "__main__":
    main()
