"""Cost of one control tick and of the sweep, measured side by side in one run.

    .venv/bin/python benchmarks/controller.py [--against DIR] [--repeats 5]

A tick is what the runner does per control period: `command(t, x)` plus the setpoint
kinematics for all vehicles. Prints µs per tick (median of repeats), the fraction of a 50 Hz
and a 100 Hz period, and the sweep time per plan file for both gain laws (median of
--repeats). With --against DIR (a checkout of the earlier code, see benchmarks/against.py)
the earlier sweep runs on the same plans in the same run, and the table gives both times,
their ratio, and the largest difference of the gains, relative to the largest gain at that
time, over the earlier sweep's grid.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from against import measure_in, use_code  # noqa: E402

PLANS = HERE.parent / "missions" / "plans"
LAWS = ("bryson", "lqr")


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
    from groundstation.control import CableGeometry, controller_for_plan, setpoints_for
    from groundstation.planning.planfile import load_plan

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


def sweep_times(plan_path: Path, repeats: int, gains_out: str | None = None) -> dict:
    """Median sweep time (s) per law; only the API all versions share. With `gains_out`,
    the gains of each law are saved there (npz) for the comparison."""
    from groundstation.control import sweep
    from groundstation.control.sweep import Weights
    from groundstation.model import model_for
    from groundstation.planning.planfile import load_plan

    plan = load_plan(plan_path)
    model = model_for(plan.params)
    w = Weights.paper(plan.params.n_cables)
    sweep(model, plan.trajectory, w, "lqr")  # warm-up
    out, saved = {}, {}
    for law in LAWS:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            gains = sweep(model, plan.trajectory, w, law)
            times.append(time.perf_counter() - t0)
        out[law] = statistics.median(times)
        out[law + "_points"] = len(gains.t_s)
        saved[law + "_t"], saved[law + "_gain"] = gains.t_s, gains.gain
    out["duration_s"] = plan.duration_s
    if gains_out:
        np.savez(gains_out, **saved)
    return out


def _gain_difference(earlier: np.lib.npyio.NpzFile, now: dict, law: str) -> float:
    """max over the earlier grid of max|ΔK| / max|K| (the new gains interpolated linearly)."""
    t_old, g_old = earlier[law + "_t"], earlier[law + "_gain"]
    t_new, g_new = now[law + "_t"], now[law + "_gain"]
    k = np.clip(np.searchsorted(t_new, t_old, side="right") - 1, 0, len(t_new) - 2)
    tau = ((t_old - t_new[k]) / (t_new[k + 1] - t_new[k]))[:, None, None]
    g = g_new[k] + tau * (g_new[k + 1] - g_new[k])
    return float((np.abs(g - g_old).max(axis=(1, 2)) / np.abs(g_old).max(axis=(1, 2))).max())


def _as_version_1(plan_path: Path, tmp: Path) -> Path:
    """The plan as the earlier code reads it: plan file version 1 is version 2 without the
    content hash (the same trajectory, gains and all)."""
    doc = json.loads(plan_path.read_text())
    if doc.get("version") == 2:
        doc.pop("content_sha256", None)
        doc["version"] = 1
    out = tmp / f"v1-{plan_path.name}"
    out.write_text(json.dumps(doc))
    return out


def sweep_figures(plan_path: Path, repeats: int, against: str | None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        before = None
        if against:
            old_file = str(Path(tmp) / "earlier.npz")
            old_plan = _as_version_1(plan_path, Path(tmp))
            args = ["--measure", str(old_plan), "--repeats", str(repeats), "--gains", old_file]
            before = measure_in(against, __file__, args)
            earlier = np.load(old_file)
        new_file = str(Path(tmp) / "now.npz")
        now = sweep_times(plan_path, repeats, new_file)
        new_gains = dict(np.load(new_file))
        for law in LAWS:
            line = (
                f"  sweep {law:<6} {now[law] * 1e3:7.1f} ms for {now['duration_s']:4.1f} s of plan"
            )
            if before:
                diff = _gain_difference(earlier, new_gains, law)
                line += (
                    f" | earlier {before[law] * 1e3:7.1f} ms ({before[law + '_points']} steps): "
                    f"{before[law] / now[law]:5.1f}x faster, gains within {diff:.1e}"
                )
            print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="DIR", help="checkout of the earlier code")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--code", help=argparse.SUPPRESS)
    parser.add_argument("--measure", help=argparse.SUPPRESS)
    parser.add_argument("--gains", help=argparse.SUPPRESS)
    args = parser.parse_args()
    use_code(args.code)
    if args.measure:
        print(json.dumps(sweep_times(Path(args.measure), args.repeats, args.gains)))
        return
    for path in sorted(PLANS.glob("*.plan.json")):
        print(path.name)
        tick_figures(path)
        sweep_figures(path, args.repeats, args.against)


if __name__ == "__main__":
    main()
