"""Energy figures of a flight, as the paper's Table 5 (§V.D), and their time histories.

- Vehicle power is battery voltage × current at each battery sample, P_i = V_i·I_i (W).
- Batteries report at their own instants, so each vehicle's power is resampled onto one uniform
  grid (step `grid_dt_s`, default 20 ms) by linear interpolation between its own samples
  (samples before and after the segment are used, so a segment edge is interpolated, not
  extrapolated). The grid covers only times where every vehicle has a sample on both sides.
- At each grid instant: total power = Σ_i P_i; power std = population standard deviation
  (ddof = 0) of the P_i across the vehicles. Averages are means over the grid, i.e. time
  averages. Average individual power = average total power / n.
- Cable tension variance: population variance across the cables of the *commanded* tensions
  T_i at each control tick in the segment, averaged over the ticks (commands are periodic).
- Energy per vehicle (Wh): trapezoidal integral of P_i over the grid; spread = max − min.
- Segment: the FOLLOW_TRAJ intervals of the mission state transitions (entry into FOLLOW_TRAJ
  to the next transition out, or the log's end), or the whole flight.
- Power is "not measured" (NaN, with a note) when a vehicle reports no usable current: a
  negative value is PX4's "no current sensor" (SIH reports −1 A), not power flowing back.
  A flight with a virtual payload is flagged too: its vehicles carried no load.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.flightlog.reader import FlightLog
from groundstation.report.tracking import (
    PhaseFigures,
    TrackingFigures,
    phase_figures,
    stay_intervals,
    tracking_figures,
)

FOLLOW_TRAJ = "FOLLOW_TRAJ"
WHOLE_FLIGHT = "whole flight"


class ReportError(ValueError):
    """The log cannot give the figures; the message names the file and what is missing."""


@dataclass(frozen=True)
class EnergyFigures:
    """Table 5 figures plus energy per vehicle, over one segment."""

    segment: str
    duration_s: float
    n_vehicles: int
    avg_tension_variance_n2: float
    avg_individual_power_w: float
    avg_total_power_w: float
    avg_power_std_w: float
    avg_power_per_vehicle_w: tuple[float, ...]
    energy_per_vehicle_wh: tuple[float, ...]
    energy_spread_wh: float  # max − min across the vehicles
    energy_std_wh: float  # population std across the vehicles
    total_energy_wh: float


@dataclass(frozen=True)
class EnergyReport:
    """Figures of one log and the time histories the plots draw (time from segment start)."""

    path: str
    mission: str
    controller: str
    complete: bool
    figures: EnergyFigures
    grid_t_s: np.ndarray  # (K,)
    power_w: np.ndarray  # (K, n)
    tension_t_s: np.ndarray  # (M,)
    tensions_n: np.ndarray  # (M, n)
    notes: tuple[str, ...] = ()  # what the figures do not mean (power not measured, ...)
    plans: tuple[EnergyFigures, ...] = ()  # one per FOLLOW_TRAJ stay, named by its plan
    source: str = ""  # where the battery samples came from, when not only the MCAP's
    tracking: TrackingFigures | None = None  # payload error and swing (FOLLOW_TRAJ reports)
    phases: tuple[PhaseFigures, ...] = ()  # error and swing per mission state

    @property
    def power_measured(self) -> bool:
        return self.power_w.size > 0

    @property
    def total_power_w(self) -> np.ndarray:
        return self.power_w.sum(axis=1)

    @property
    def power_std_w(self) -> np.ndarray:
        return self.power_w.std(axis=1)


def resample_power(
    times_ns: Sequence[np.ndarray],
    power_w: Sequence[np.ndarray],
    intervals: Sequence[tuple[int, int]],
    grid_dt_s: float,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each vehicle's power, linearly interpolated onto one uniform grid per interval.

    Returns (grid_utc_ns (K,), power_w (K, n)) for each interval that the samples of every
    vehicle cover (clipped to [latest first sample, earliest last sample])."""
    lo_all = max(int(t[0]) for t in times_ns)
    hi_all = min(int(t[-1]) for t in times_ns)
    step_ns = round(grid_dt_s * 1e9)
    out = []
    for a, b in intervals:
        lo, hi = max(a, lo_all), min(b, hi_all)
        if hi <= lo:
            continue
        grid = np.arange(lo, hi + 1, step_ns, dtype=np.int64)
        # Interpolate in float seconds relative to lo: int64 ns do not fit float64 exactly.
        rel = (grid - lo) / 1e9
        cols = [np.interp(rel, (t - lo) / 1e9, p) for t, p in zip(times_ns, power_w, strict=True)]
        out.append((grid, np.column_stack(cols)))
    return out


def table5_figures(
    segment: str,
    grids: Sequence[tuple[np.ndarray, np.ndarray]],
    tensions_n: np.ndarray,
    duration_s: float | None = None,
) -> EnergyFigures:
    """Table 5 figures from resampled power grids and the (M, n) commanded tensions; with no
    grids (power not measured) the power and energy figures are NaN over `duration_s`."""
    nan = float("nan")
    variance = float(np.mean(np.var(tensions_n, axis=1))) if len(tensions_n) else nan
    if not grids:
        n = tensions_n.shape[1]
        return EnergyFigures(
            segment,
            float(duration_s or 0.0),
            n,
            variance,
            nan,
            nan,
            nan,
            (nan,) * n,
            (nan,) * n,
            nan,
            nan,
            nan,
        )
    power = np.concatenate([p for _, p in grids])
    total = power.sum(axis=1)
    energy_wh = sum(np.trapezoid(p, t / 1e9, axis=0) for t, p in grids) / 3600.0
    duration_s = sum((t[-1] - t[0]) / 1e9 for t, _ in grids)
    n = power.shape[1]
    return EnergyFigures(
        segment=segment,
        duration_s=float(duration_s),
        n_vehicles=n,
        avg_tension_variance_n2=variance,
        avg_individual_power_w=float(np.mean(total) / n),
        avg_total_power_w=float(np.mean(total)),
        avg_power_std_w=float(np.mean(np.std(power, axis=1))),
        avg_power_per_vehicle_w=tuple(float(v) for v in power.mean(axis=0)),
        energy_per_vehicle_wh=tuple(float(e) for e in energy_wh),
        energy_spread_wh=float(np.max(energy_wh) - np.min(energy_wh)),
        energy_std_wh=float(np.std(energy_wh)),
        total_energy_wh=float(np.sum(energy_wh)),
    )


def _expected_slots(log: FlightLog) -> dict[int, str]:
    """Slot → label ("slot 2 (sysid 3)") of every vehicle the flight should have."""
    if log.metadata is not None and log.metadata.vehicle_sysids:
        return {i: f"slot {i} (sysid {sid})" for i, sid in enumerate(log.metadata.vehicle_sysids)}
    return {i: f"slot {i}" for i in sorted(set(log.batteries) | set(log.vehicles))}


def analyse(log: FlightLog, whole_flight: bool = False, grid_dt_s: float = 0.02) -> EnergyReport:
    """The energy report of one log; ReportError names the file and what is missing."""
    where = str(log.path)
    if log.end_utc_ns is None or log.start_utc_ns is None:
        raise ReportError(f"{where}: the log holds no messages")
    if not log.batteries:
        raise ReportError(f"{where}: no battery data (no samples on /vehicle/<slot>/battery)")
    expected = _expected_slots(log)
    series, unmeasured = {}, []
    for slot, label in expected.items():
        b = log.batteries.get(slot)
        if b is None or not np.isfinite(b.voltage_v).any():
            raise ReportError(
                f"{where}: no battery samples from vehicle {label}; "
                f"the flight has {len(expected)} vehicles, battery data only from slots "
                f"{sorted(log.batteries)}"
            )
        ok = np.isfinite(b.power_w) & (b.current_a >= 0)
        if not ok.any():
            unmeasured.append(f"{label} ({_current_seen(b.current_a)})")
        series[slot] = (b.utc_ns[ok], b.power_w[ok])
    notes = []
    if unmeasured:
        notes.append(
            "power not measured: no battery current from "
            + ", ".join(unmeasured)
            + "; a negative current is PX4's 'no current sensor' (SITL reports -1 A)"
        )
    meta = log.metadata
    if meta is not None and meta.parameters.get("payload_virtual"):
        notes.append(
            "virtual payload: the vehicles felt no cables, so their power is not a "
            "multilift's; the tension figures are the commanded ones"
        )
    if whole_flight:
        segment, intervals = WHOLE_FLIGHT, [(log.start_utc_ns, log.end_utc_ns)]
    else:
        transitions = [
            (e.utc_ns, e.fields["from_state"], e.fields["to_state"]) for e in log.transitions
        ]
        segment, intervals = FOLLOW_TRAJ, stay_intervals(transitions, log.end_utc_ns, FOLLOW_TRAJ)
        if not intervals:
            seen = sorted({to for _, _, to in transitions}) or "none"
            raise ReportError(
                f"{where}: no FOLLOW_TRAJ segment in the mission state transitions "
                f"(/mission/transition; states entered: {seen}); "
                "use --whole-flight to report the whole flight"
            )
    grids = []
    if not unmeasured:
        grids = resample_power(
            [t for t, _ in series.values()],
            [p for _, p in series.values()],
            intervals,
            grid_dt_s,
        )
    if not grids and not unmeasured:
        a0 = intervals[0][0]
        spans = ", ".join(
            f"{expected[k]} {(t[0] - a0) / 1e9:+.1f}..{(t[-1] - a0) / 1e9:+.1f} s"
            for k, (t, _) in series.items()
        )
        raise ReportError(
            f"{where}: the battery samples of all vehicles never overlap the {segment} segment "
            f"(sample spans relative to its start: {spans})"
        )
    cable = log.cable
    in_segment = np.zeros(cable.utc_ns.shape, dtype=bool)
    for a, b in intervals:
        in_segment |= (cable.utc_ns >= a) & (cable.utc_ns <= b)
    if not in_segment.any() and not whole_flight:
        raise ReportError(
            f"{where}: no commanded cable tensions (/control/cable_command) "
            f"in the {segment} segment"
        )
    tensions = cable.tensions_n[in_segment]
    if not in_segment.any():  # the whole of a flight that never reached a controller phase
        tensions = np.zeros((0, len(expected)))
        seen = sorted({e.fields["to_state"] for e in log.transitions}) or "none"
        notes.append(
            "no commanded cable tensions (/control/cable_command): the flight never reached "
            f"HOVER (states entered: {seen}), so there is no tension figure; power and "
            "energy are the whole flight's"
        )
    if tensions.shape[1] != len(expected) or not np.isfinite(tensions).all():
        raise ReportError(
            f"{where}: commanded cable tensions have {tensions.shape[1]} columns or non-finite "
            f"values; expected {len(expected)} finite tensions per tick"
        )
    t0 = grids[0][0][0] if grids else intervals[0][0]
    n = len(expected)
    plans = () if whole_flight else _plan_figures(log, intervals, series, unmeasured, grid_dt_s)
    return EnergyReport(
        path=where,
        mission=meta.mission if meta else "?",
        controller=meta.controller if meta else "?",
        complete=log.complete,
        figures=table5_figures(segment, grids, tensions, sum((b - a) / 1e9 for a, b in intervals)),
        grid_t_s=np.concatenate([(t - t0) / 1e9 for t, _ in grids]) if grids else np.zeros(0),
        power_w=np.concatenate([p for _, p in grids]) if grids else np.zeros((0, n)),
        tension_t_s=(cable.utc_ns[in_segment] - t0) / 1e9,
        tensions_n=tensions,
        notes=tuple(notes),
        plans=plans,
        tracking=None if whole_flight else tracking_figures(log, intervals),
        phases=phase_figures(log),
    )


def _plan_figures(
    log: FlightLog,
    intervals: list[tuple[int, int]],
    series: dict[int, tuple[np.ndarray, np.ndarray]],
    unmeasured: list[str],
    grid_dt_s: float,
) -> tuple[EnergyFigures, ...]:
    """Table 5 figures of each FOLLOW_TRAJ stay, named by the plan it flew (the
    /mission/plan message inside it: "plan NAME", "re-plan to C"); none if the log has no
    such messages (logs written before re-planning)."""
    if not log.plans:
        return ()
    cable, out = log.cable, []
    for a, b in intervals:
        named = [e.fields["label"] for e in log.plans if a <= e.utc_ns < b]
        label = named[0] if named else "plan (not named in the log)"
        in_stay = (cable.utc_ns >= a) & (cable.utc_ns <= b)
        if not in_stay.any():
            continue
        grids = []
        if not unmeasured:
            grids = resample_power(
                [t for t, _ in series.values()],
                [p for _, p in series.values()],
                [(a, b)],
                grid_dt_s,
            )
        out.append(table5_figures(label, grids, cable.tensions_n[in_stay], (b - a) / 1e9))
    return tuple(out)


def _current_seen(current_a: np.ndarray) -> str:
    finite = current_a[np.isfinite(current_a)]
    if not finite.size:
        return "current never reported"
    return f"current {finite.min():g} to {finite.max():g} A"
