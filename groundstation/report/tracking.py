"""How a flight tracked: the payload's error over FOLLOW_TRAJ and the sector angles' swing.

- Payload error: ‖p − p_ref‖ of the logged estimate against the logged reference
  (/payload/state), over the FOLLOW_TRAJ stays; its max and rms (m).
- Swing: :func:`groundstation.control.swing.sector_swing` of the *commanded* sector angles
  (/control/cable_command) over each FOLLOW_TRAJ stay and the HOVER after it, the largest over
  the stays: the std about a 2 s moving mean per cable (deg), the largest 0.5–3 Hz peak (Hz)
  and its power over the band's median. A swing of a few tenths of a degree is the plan's
  own motion; several degrees at 1.4–2 Hz is the controller fighting the payload's attitude
  modes (see groundstation/control/response.py).
- Per phase (:func:`phase_figures`): the same figures for each mission state the flight was
  in, over all its stays: the error wherever the log has a reference, the swing of the stay
  that swung most (a stay shorter than two 2 s windows has none).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.control.swing import sector_swing
from groundstation.flightlog.reader import FlightLog

FOLLOW_TRAJ, HOVER = "FOLLOW_TRAJ", "HOVER"


@dataclass(frozen=True)
class TrackingFigures:
    """Payload error over FOLLOW_TRAJ (m) and the commanded sector angles' swing per cable
    (deg, peak Hz, peak over the band's median); NaN where the log cannot give them."""

    max_error_m: float
    rms_error_m: float
    swing_deg: tuple[float, ...]
    swing_peak_hz: tuple[float, ...]
    swing_peak_ratio: tuple[float, ...]

    @property
    def worst_cable(self) -> int | None:
        """The slot whose angle swings most (None if no swing could be measured)."""
        finite = [(s, i) for i, s in enumerate(self.swing_deg) if math.isfinite(s)]
        return max(finite)[1] if finite else None


@dataclass(frozen=True)
class PhaseFigures:
    """One mission state over all its stays: time in it (s), the payload's error against its
    reference (max, rms m) and the worst cable's swing (deg, its 0.5–3 Hz peak in Hz, that
    peak over the band's median); NaN, and `worst_cable` None, where the log cannot give
    them."""

    state: str
    stays: int
    duration_s: float
    max_error_m: float
    rms_error_m: float
    worst_cable: int | None
    swing_deg: float
    swing_peak_hz: float
    swing_peak_ratio: float


def stay_intervals(
    transitions: Sequence[tuple[int, str, str]], end_utc_ns: int, state: str
) -> list[tuple[int, int]]:
    """[start, end) UTC ns of each stay in `state`, from (utc_ns, from, to) in time order:
    from the transition into it to the next one out (or `end_utc_ns`)."""
    intervals: list[tuple[int, int]] = []
    start: int | None = None
    for t, _, to_state in transitions:
        if to_state == state and start is None:
            start = t
        elif to_state != state and start is not None:
            intervals.append((start, t))
            start = None
    if start is not None:
        intervals.append((start, end_utc_ns))
    return [(a, b) for a, b in intervals if b > a]


def phase_figures(log: FlightLog) -> tuple[PhaseFigures, ...]:
    """The figures of each state the flight was in but GROUND, in the order first entered."""
    transitions = [
        (e.utc_ns, e.fields["from_state"], e.fields["to_state"]) for e in log.transitions
    ]
    end_ns = log.end_utc_ns or (transitions[-1][0] if transitions else 0)
    states = dict.fromkeys(to for _, _, to in transitions if to != "GROUND")
    stays = {state: stay_intervals(transitions, end_ns, state) for state in states}
    return tuple(_phase(log, state, intervals) for state, intervals in stays.items() if intervals)


def _phase(log: FlightLog, state: str, intervals: list[tuple[int, int]]) -> PhaseFigures:
    max_m, rms_m = _error_m(log, intervals)
    swings = [s for s in (_stay_swing(log, a, b) for a, b in intervals) if s is not None]
    duration_s = sum(b - a for a, b in intervals) / 1e9
    if not swings:
        nan = math.nan
        return PhaseFigures(state, len(intervals), duration_s, max_m, rms_m, None, nan, nan, nan)
    worst = max(swings, key=lambda s: max(s.spread_deg))
    k = int(np.argmax(worst.spread_deg))
    return PhaseFigures(
        state,
        len(intervals),
        duration_s,
        max_m,
        rms_m,
        k,
        worst.spread_deg[k],
        worst.peak_hz[k],
        worst.peak_ratio[k],
    )


def _error_m(log: FlightLog, intervals: list[tuple[int, int]]) -> tuple[float, float]:
    """Max and rms of ‖p − p_ref‖ over `intervals` ([start, end) UTC ns), where both are
    logged; NaN if nowhere."""
    p = log.payload
    inside = np.zeros(p.utc_ns.shape, dtype=bool)
    for a, b in intervals:
        inside |= (p.utc_ns >= a) & (p.utc_ns < b)
    err = np.linalg.norm(p.state[inside, 0:3] - p.reference[inside, 0:3], axis=1)
    err = err[np.isfinite(err)]
    if not err.size:
        return math.nan, math.nan
    return float(err.max()), float(np.sqrt(np.mean(err**2)))


def tracking_figures(log: FlightLog, follow_intervals: list[tuple[int, int]]) -> TrackingFigures:
    """The figures over the FOLLOW_TRAJ stays `follow_intervals` ([start, end) UTC ns)."""
    max_m, rms_m = _error_m(log, follow_intervals)
    swings = [_stay_swing(log, a, _hover_end(log, b)) for a, b in follow_intervals]
    swings = [s for s in swings if s is not None]
    if not swings:
        n = log.cable.betas_rad.shape[1] if log.cable.betas_rad.ndim == 2 else 0
        return TrackingFigures(max_m, rms_m, *((math.nan,) * n,) * 3)
    worst = max(swings, key=lambda s: max(s.spread_deg))
    return TrackingFigures(max_m, rms_m, worst.spread_deg, worst.peak_hz, worst.peak_ratio)


def _hover_end(log: FlightLog, follow_end_ns: int) -> int:
    """The end of the HOVER a FOLLOW_TRAJ stay ended in (the stay's end if it did not)."""
    after = [e for e in log.transitions if e.utc_ns >= follow_end_ns]
    if not after or after[0].fields["to_state"] != HOVER:
        return follow_end_ns
    later = [e.utc_ns for e in after[1:]]
    return later[0] if later else (log.end_utc_ns or follow_end_ns)


def _stay_swing(log: FlightLog, start_ns: int, end_ns: int):
    c = log.cable
    sel = (c.utc_ns >= start_ns) & (c.utc_ns < end_ns)
    if sel.sum() < 3:
        return None
    t = c.utc_ns[sel]
    rate_hz = (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)
    try:
        return sector_swing(c.betas_rad[sel], rate_hz)
    except ValueError:  # shorter than two 2 s windows
        return None
