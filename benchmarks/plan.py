"""Planner speed: IPOPT cold and warm for N = 31, 61, 121 nodes, and SLSQP on the same NLP.

Run: .venv/bin/python benchmarks/plan.py [--repeats 7] [--slsqp-max-iter 300]

Cold: from the polynomial initial guess. Warm: from the solution (primal and dual) of the same
mission flown 2 % slower, as when an operator re-plans. SLSQP (scipy, the SQP method the paper
used through MATLAB's fmincon) solves the identical transcription with exact gradients and
constraint Jacobians from CasADi; it is capped at --slsqp-max-iter iterations, and a capped
run is reported as a lower bound of its time.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from groundstation.planning.guess import initial_guess
from groundstation.planning.mission import load_mission
from groundstation.planning.planner import Planner

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-tf5.toml"


def ipopt_times(points: int, repeats: int) -> tuple[float, float, int, int]:
    base = load_mission(MISSION)
    mission = replace(base, segments=tuple(replace(s, points=points) for s in base.segments))
    planner = Planner(mission)
    cold, warm = [], []
    for _ in range(repeats):
        cold_outcome = planner.solve()
        cold.append(cold_outcome.result.solve_time_s)
    slower = planner.solve([mission.duration_s * 1.02])
    for _ in range(repeats):
        warm_outcome = planner.solve(warm_result=slower.result)
        warm.append(warm_outcome.result.solve_time_s)
    return (
        statistics.median(cold),
        statistics.median(warm),
        cold_outcome.result.iterations,
        warm_outcome.result.iterations,
    )


def slsqp_time(max_iter: int) -> tuple[float, bool, float, int]:
    mission = load_mission(MISSION)
    planner = Planner(mission)
    col = planner.collocation
    nlp = col.nlp
    t = col.node_times()
    h = np.diff(t)
    f = ca.Function("f", [nlp["x"], nlp["p"]], [nlp["f"], ca.gradient(nlp["f"], nlp["x"])])
    g = ca.Function("g", [nlp["x"], nlp["p"]], [nlp["g"], ca.jacobian(nlp["g"], nlp["x"])])
    guess = initial_guess(mission, planner.model, planner.allocator)
    w0 = np.concatenate([guess.state(t).ravel(), guess.input(t).ravel()])
    lbx, ubx = col.bounds()
    bounds = [
        (lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None)
        for lo, hi in zip(lbx, ubx, strict=True)
    ]
    started = time.perf_counter()
    res = minimize(
        lambda w: float(f(w, h)[0]),
        np.clip(w0, lbx, ubx),
        method="SLSQP",
        jac=lambda w: np.asarray(f(w, h)[1]).ravel(),
        bounds=bounds,
        constraints=[
            {
                "type": "eq",
                "fun": lambda w: np.asarray(g(w, h)[0]).ravel(),
                "jac": lambda w: np.asarray(g(w, h)[1]),
            }
        ],
        options={"maxiter": max_iter, "ftol": 1e-12},
    )
    return time.perf_counter() - started, bool(res.success), float(res.fun), int(res.nit)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--slsqp-max-iter", type=int, default=300)
    args = parser.parse_args()
    print(f"{'nodes':>5}  {'cold median':>12}  {'iters':>5}  {'warm median':>12}  {'iters':>5}")
    cold31 = None
    for points in (31, 61, 121):
        cold, warm, it_c, it_w = ipopt_times(points, args.repeats)
        cold31 = cold if points == 31 else cold31
        print(f"{points:>5}  {cold * 1e3:>9.1f} ms  {it_c:>5}  {warm * 1e3:>9.1f} ms  {it_w:>5}")
    elapsed, ok, cost, nit = slsqp_time(args.slsqp_max_iter)
    bound = "" if ok else f" (stopped after {nit} iterations: a lower bound)"
    print(f"SLSQP, 31 nodes: {elapsed:.2f} s, cost {cost:.3g} N², success {ok}{bound}")
    print(f"ratio SLSQP / IPOPT cold at 31 nodes: {'>' if not ok else ''}{elapsed / cold31:.0f}x")


if __name__ == "__main__":
    main()
