"""A synthetic multilift flight written through the real recorder, for tests and benchmarks.

No physics: smooth made-up telemetry, batteries that report at their own rate and phase per
vehicle, commanded tensions, and the mission's state transitions GROUND → TAKE_OFF → HOVER →
FOLLOW_TRAJ → HOVER → LANDING → GROUND. The raw battery samples and tensions written are
returned, so a test can compute the report's figures independently.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.flightlog.recorder import FlightMetadata, FlightRecorder
from groundstation.flightlog.scene import SceneModel
from groundstation.model import PayloadParams

PowerModel = Callable[[int, float], float]  # (slot, t_s from flight start) → power (W)


def default_power_w(slot: int, t_s: float) -> float:
    """Around 190 W per vehicle, a different offset and ripple per slot."""
    return 185.0 + 3.0 * slot + 4.0 * math.sin(0.7 * t_s + slot) + 0.05 * t_s


@dataclass(frozen=True)
class SyntheticFlight:
    """What was written: phase times, raw battery samples and commanded tensions."""

    path: Path
    start_utc_ns: int
    transitions: tuple[tuple[int, str, str], ...]  # (utc_ns, from, to)
    battery_utc_ns: dict[int, np.ndarray] = field(default_factory=dict)
    voltage_v: dict[int, np.ndarray] = field(default_factory=dict)
    current_a: dict[int, np.ndarray] = field(default_factory=dict)
    tension_utc_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    tensions_n: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (M, n)


def battery_sample(
    slot: int, t_s: float, power_w: PowerModel = default_power_w
) -> tuple[float, float]:
    """(voltage V, current A) of vehicle `slot`'s battery `t_s` after the flight's start."""
    v = 16.4 - 0.002 * t_s - 0.05 * slot
    return v, power_w(slot, t_s) / v


PHASES = (  # (state entered, seconds after flight start as a fraction of the flight)
    ("TAKE_OFF", 0.0),
    ("HOVER", 0.15),
    ("FOLLOW_TRAJ", 0.3),
    ("HOVER", 0.8),
    ("LANDING", 0.9),
    ("GROUND", 1.0),
)


def write_synthetic_flight(
    path: str | Path,
    duration_s: float = 20.0,
    *,
    rate_hz: float = 50.0,
    battery_rates_hz: Sequence[float] = (10.0, 7.0, 5.0, 9.0),
    battery_slots: Sequence[int] | None = None,
    follow_traj: bool = True,
    phases: Sequence[tuple[str, float]] = PHASES,
    tensions_in: Collection[str] | None = None,
    power_w: PowerModel = default_power_w,
    start_utc_ns: int = 1_750_000_000_000_000_000,
    paced: bool = False,
    on_tick: Callable[[int], None] | None = None,
    scene: bool = True,
    battery_gaps: dict[int, tuple[float, float]] | None = None,
    swing: tuple[float, float] | None = None,
    swings: Mapping[str, tuple[float, float]] | None = None,
    follow_error_m: float = 0.0,
) -> SyntheticFlight:
    """Write a four-vehicle flight of `duration_s` at `rate_hz` ticks.

    `battery_slots` limits which vehicles report a battery (default all); `follow_traj=False`
    leaves FOLLOW_TRAJ out of the transitions; `phases` are (state entered, fraction of the
    flight) in order; `tensions_in` the states whose ticks carry commanded tensions (default
    every tick; the runner commands them in HOVER and FOLLOW_TRAJ only). With `paced`, ticks
    follow the wall clock and timestamps are the real UTC time (`start_utc_ns` ignored);
    `on_tick(utc_ns)` runs after each tick's messages are handed to the recorder. With
    `scene` the log has the 3D scene channels of the paper's payload and a straight A → B
    path. `battery_gaps` {slot: (from_s, to_s)}: that vehicle's battery samples in the span are
    taken but not logged, as a radio that dropped them (the returned samples leave them out;
    :func:`battery_sample` gives any instant's). `swing` (amplitude rad, frequency Hz): every
    commanded sector angle oscillates so in HOVER and FOLLOW_TRAJ, and `swings` {state: (amplitude
    rad, frequency Hz)} so in the states it names; `follow_error_m`: the
    payload estimate stands that far north of its reference in FOLLOW_TRAJ."""
    n = len(battery_rates_hz)
    slots = range(n) if battery_slots is None else battery_slots
    meta = FlightMetadata(
        mission="synthetic",
        controller="synthetic",
        plan_hash="0" * 16,
        vehicle_sysids=tuple(range(1, n + 1)),
        control_rate_hz=rate_hz,
        parameters={
            "duration_s": duration_s,
            "vehicle_names": [f"vehicle{k + 1}" for k in range(n)],
        },
    )
    if paced:
        start_utc_ns = time.time_ns()
    n_ticks = round(duration_s * rate_hz) + 1
    phases = [(s, f * duration_s) for s, f in phases if follow_traj or s != "FOLLOW_TRAJ"]
    next_battery_s = [0.013 * (slot + 1) for slot in range(n)]  # different phase per vehicle
    state, k_phase = "GROUND", 0
    transitions: list[tuple[int, str, str]] = []
    samples: dict[int, list[tuple[int, float, float]]] = {slot: [] for slot in slots}
    tension_t, tension_rows = [], []
    t_mono0 = time.monotonic()
    swing_in = {"HOVER": swing, "FOLLOW_TRAJ": swing} if swing is not None else {}
    swing_in.update(swings or {})
    model = SceneModel.of(PayloadParams(), [(0.0, 0.0, 0.0), (1.5, 1.8, -0.9)]) if scene else None
    with FlightRecorder(path, meta, scene=model) as rec:
        for k in range(n_ticks):
            t_s = k / rate_hz
            if paced:
                time.sleep(max(0.0, t_mono0 + t_s - time.monotonic()))
            utc = start_utc_ns + round(t_s * 1e9)
            while k_phase < len(phases) and phases[k_phase][1] <= t_s:
                new = phases[k_phase][0]
                rec.state_transition(utc, state, new, "synthetic schedule")
                transitions.append((utc, state, new))
                state, k_phase = new, k_phase + 1
            alt = -1.0 - 0.5 * math.sin(0.2 * t_s)
            for slot in range(n):
                pos = [0.5 * slot, 0.3 * slot, alt]
                rec.vehicle(utc, slot, pos, [0.0, 0.0, 0.1], True, "OFFBOARD", True)
                if slot in samples and t_s >= next_battery_s[slot]:
                    # A battery sample taken between ticks, at its own instant.
                    t_b = next_battery_s[slot]
                    v, i = battery_sample(slot, t_b, power_w)
                    utc_b = start_utc_ns + round(t_b * 1e9)
                    gap = (battery_gaps or {}).get(slot)
                    if gap is None or not gap[0] <= t_b <= gap[1]:
                        rec.battery(utc_b, slot, v, i, 1.0 - t_b / 3600.0)
                        samples[slot].append((utc_b, v, i))
                    next_battery_s[slot] += 1.0 / battery_rates_hz[slot]
            tensions = [2.0 + 0.05 * slot + 0.1 * math.sin(t_s + slot) for slot in range(n)]
            if tensions_in is None or state in tensions_in:
                betas = np.array([0.6, 2.5, -2.5, -0.6][:n])
                if state in swing_in:
                    amp_rad, freq_hz = swing_in[state]
                    betas = betas + amp_rad * math.sin(2 * math.pi * freq_hz * t_s)
                rec.cable_command(utc, tensions, betas.tolist())
                tension_t.append(utc)
                tension_rows.append(tensions)
            sp = [[0.5 * slot, 0.3 * slot, alt] for slot in range(n)]
            rec.setpoints(utc, sp, [[0.0, 0.0, 0.1]] * n, [[0.0, 0.0, 0.0]] * n)
            x = [0.0, 0.0, alt - 2.0, 0.01, -0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            off = follow_error_m if state == "FOLLOW_TRAJ" else 0.0
            rec.payload(utc, [x[0] + off, *x[1:]], x)
            if on_tick is not None:
                on_tick(utc)
    return SyntheticFlight(
        path=Path(path),
        start_utc_ns=start_utc_ns,
        transitions=tuple(transitions),
        battery_utc_ns={s: np.array([u for u, _, _ in v], np.int64) for s, v in samples.items()},
        voltage_v={s: np.array([x for _, x, _ in v]) for s, v in samples.items()},
        current_a={s: np.array([c for _, _, c in v]) for s, v in samples.items()},
        tension_utc_ns=np.array(tension_t, np.int64),
        tensions_n=np.array(tension_rows).reshape(-1, n),
    )
