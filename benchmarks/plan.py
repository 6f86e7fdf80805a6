"""Planner speed: IPOPT cold and warm for N = 31, 61, 121 nodes, and SLSQP on the same NLP.

Run: .venv/bin/python benchmarks/plan.py [--repeats 7] [--against DIR] [--slsqp-max-iter 300]

Cold: the paper-tf5 mission from the polynomial initial guess. Warm: from the solution (primal
and dual) of the same mission flown 2 % slower. Re-plan: a segment from a measured state (the
hardware plan's state 1.5 s in, pushed 1-5 cm and cm/s off it) to B, cold from the guess and
warm from the previous re-plan 0.1 s earlier shifted to the new start. Medians of --repeats.

--against DIR measures cold and warm on the earlier code in DIR (a checkout, e.g.
`git archive <commit> | tar -x -C DIR`) in the same run, case by case, and prints the ratio;
the earlier code has no re-plan. SLSQP (scipy, the SQP method the paper used through MATLAB's
fmincon) solves the identical transcription with exact gradients and constraint Jacobians
from CasADi; it is capped at --slsqp-max-iter iterations, and a capped run is reported as a
lower bound of its time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from against import measure_in, use_code  # noqa: E402

MISSIONS = HERE.parent / "missions"
POINTS = (31, 61, 121)


def ipopt_times(points: int, repeats: int) -> dict:
    """Cold and warm median solve times (s) and iterations; only the API all versions share."""
    from groundstation.planning.mission import load_mission
    from groundstation.planning.planner import Planner

    base = load_mission(MISSIONS / "paper-tf5.toml")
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
    return {
        "cold_s": statistics.median(cold),
        "warm_s": statistics.median(warm),
        "cold_iter": cold_outcome.result.iterations,
        "warm_iter": warm_outcome.result.iterations,
    }


def replan_times(points: int, repeats: int) -> dict:
    """From a measured state to B: cold, and warm from the re-plan 0.1 s earlier."""
    import numpy as np

    from groundstation.planning.mission import load_mission
    from groundstation.planning.planfile import load_plan
    from groundstation.planning.planner import Planner, segment_mission
    from groundstation.planning.state import PayloadState
    from groundstation.planning.warmstart import shifted

    mission = load_mission(MISSIONS / "hardware.toml")
    flown = load_plan(MISSIONS / "plans" / "hardware.plan.json").trajectory
    push = np.array([0.03, -0.02, 0.01, 0.01, -0.005, 0.0, 0.05, 0.02, -0.03, 0.02, 0.0, -0.01])
    first = PayloadState.from_arrays(flown.state(1.5) + push, flown.input(1.5))
    seg1 = segment_mission(mission, first, "B", duration_s=3.5, points=points)
    planner = Planner(seg1)
    previous = planner.solve_from(seg1, first).result
    later = PayloadState.from_arrays(
        previous.trajectory.state(0.1) + 0.3 * push, previous.trajectory.input(0.1)
    )
    seg2 = segment_mission(mission, later, "B", duration_s=3.4, points=points)
    warm_start = shifted(previous, 0.1, seg2)
    cold, warm = [], []
    for _ in range(repeats):
        c = planner.solve_from(seg2, later)
        w = planner.solve_from(seg2, later, warm_start)
        cold.append(c.result.solve_time_s)
        warm.append(w.result.solve_time_s)
    return {
        "cold_s": statistics.median(cold),
        "warm_s": statistics.median(warm),
        "cold_iter": c.result.iterations,
        "warm_iter": w.result.iterations,
    }


def slsqp_time(max_iter: int) -> tuple[float, bool, float, int]:
    import casadi as ca
    import numpy as np
    from scipy.optimize import minimize

    from groundstation.planning.guess import initial_guess
    from groundstation.planning.mission import load_mission
    from groundstation.planning.planner import Planner

    mission = load_mission(MISSIONS / "paper-tf5.toml")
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


def _ms(s: float) -> str:
    return f"{s * 1e3:8.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--slsqp-max-iter", type=int, default=300)
    parser.add_argument("--against", metavar="DIR", help="checkout of the earlier code")
    parser.add_argument("--no-slsqp", action="store_true", help="skip the SLSQP comparison")
    parser.add_argument("--code", help=argparse.SUPPRESS)  # child: import from here
    parser.add_argument("--measure", type=int, help=argparse.SUPPRESS)  # child: points
    args = parser.parse_args()
    use_code(args.code)
    if args.measure:
        print(json.dumps(ipopt_times(args.measure, args.repeats)))
        return
    print(
        f"{'nodes':>5}  {'case':<22} {'earlier':>11} {'iters':>5}  {'now':>11} {'iters':>5}"
        f"  {'earlier/now':>11}"
    )
    cold31 = None
    for points in POINTS:
        before = (
            measure_in(
                args.against, __file__, ["--measure", str(points), "--repeats", str(args.repeats)]
            )
            if args.against
            else None
        )
        now = ipopt_times(points, args.repeats)
        replan = replan_times(points, args.repeats)
        cold31 = now["cold_s"] if points == 31 else cold31
        for case, key in (("cold (guess)", "cold"), ("warm (2 % slower)", "warm")):
            old = (
                f"{_ms(before[key + '_s'])} {before[key + '_iter']:>5}"
                if before
                else f"{'-':>11} {'':>5}"
            )
            ratio = f"{before[key + '_s'] / now[key + '_s']:>10.2f}x" if before else ""
            mine = f"{_ms(now[key + '_s'])} {now[key + '_iter']:>5}"
            print(f"{points:>5}  {case:<22} {old}  {mine}  {ratio}")
        for case, key in (("re-plan cold (state)", "cold"), ("re-plan warm (shifted)", "warm")):
            print(
                f"{points:>5}  {case:<22} {'-':>11} {'':>5}  {_ms(replan[key + '_s'])} "
                f"{replan[key + '_iter']:>5}"
            )
    if not args.no_slsqp:
        elapsed, ok, cost, nit = slsqp_time(args.slsqp_max_iter)
        bound = "" if ok else f" (stopped after {nit} iterations: a lower bound)"
        print(f"SLSQP, 31 nodes: {elapsed:.2f} s, cost {cost:.3g} N², success {ok}{bound}")
        print(
            f"ratio SLSQP / IPOPT cold at 31 nodes: {'>' if not ok else ''}{elapsed / cold31:.0f}x"
        )


if __name__ == "__main__":
    main()
