"""The commanded sector angles' swing, watched in flight: what the operator is told.

Every second in HOVER and FOLLOW_TRAJ, the swing (:func:`groundstation.control.swing.
sector_swing`) of the last 4 s of commanded sector angles. Above :data:`SWING_LIMIT_DEG` on
any cable the operator is told which cable, how much and at what frequency; once every cable
is back under 80 % of it, that too. At the end of each stay in HOVER or FOLLOW_TRAJ, the
stay's own figures: its worst cable's swing (over the stay's last :data:`STAY_MEMORY_S` at
most, so that telling it costs the tick about a millisecond) and the payload's error over the
whole stay, max and rms. A swing is an information, not an alarm: the
payload may still be on its plan, but several degrees at 1.4–2 Hz are the controller
fighting the payload's attitude modes (groundstation/control/response.py).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable

import numpy as np

from groundstation.control.swing import sector_swing

LOG = logging.getLogger("groundstation.mission")
SWING_LIMIT_DEG = 3.0
WINDOW_S = 4.0  # two of the measure's 2 s moving-mean windows
EVERY_S = 1.0
STAY_MEMORY_S = 60.0  # a stay's swing is told of at most its last minute


class SwingWatch:
    """Feed it each tick's commanded angles; it answers with what to tell, or None."""

    def __init__(self, rate_hz: float, limit_deg: float = SWING_LIMIT_DEG) -> None:
        self.rate_hz = rate_hz
        self.limit_deg = limit_deg
        # two whole moving-mean windows, as the measure needs them
        self._angles: deque[np.ndarray] = deque(maxlen=2 * max(1, round(WINDOW_S / 2 * rate_hz)))
        self._next_s = -math.inf
        self.swinging = False
        self._stay = _Stay(None, 0.0, round(STAY_MEMORY_S * rate_hz))  # told at its end

    def reset(self) -> None:
        """Out of HOVER and FOLLOW_TRAJ: start again (a swing told stays told)."""
        self._angles.clear()
        self._next_s = -math.inf

    def update(self, now_s: float, betas_rad: np.ndarray) -> str | None:
        self._angles.append(np.array(betas_rad, dtype=float))
        if len(self._angles) < self._angles.maxlen or now_s < self._next_s:
            return None
        self._next_s = now_s + EVERY_S
        swing = sector_swing(np.stack(self._angles), self.rate_hz)
        worst = int(np.argmax(swing.spread_deg))
        spread, peak = swing.spread_deg[worst], swing.peak_hz[worst]
        if not self.swinging and spread > self.limit_deg:
            self.swinging = True
            return (
                f"sector angles swinging: vehicle{worst + 1} by {spread:.1f}° at {peak:.2f} Hz "
                f"(over {self.limit_deg:g}°, std about the 2 s mean of the last {WINDOW_S:g} s)"
            )
        if self.swinging and max(swing.spread_deg) < 0.8 * self.limit_deg:
            self.swinging = False
            return f"sector angles settled: every cable within {max(swing.spread_deg):.1f}°"
        return None

    def watch(
        self,
        now_s: float,
        state: str,
        betas_rad: np.ndarray | None,
        error_m: float | None,
        say: Callable[[str, bool], None],
    ) -> None:
        """Each tick: the mission state, the angles sent while tracking (None: not tracking)
        and the payload's error then (m); `say(text, ok)` what to tell. Information only: a
        defect here never costs the flight its tick."""
        try:
            tracked = state if betas_rad is not None else None
            if tracked != self._stay.state:
                ended, self._stay = self._stay, _Stay(tracked, now_s, self._stay.memory)
                self._tell_stay(ended, now_s, say)
            if betas_rad is None:
                self.reset()
                return
            self._stay.add(betas_rad, error_m)
            note = self.update(now_s, betas_rad)
        except Exception:
            LOG.exception("swing watch failed")
            return
        if note is not None:
            say(note, not self.swinging)

    def _tell_stay(self, stay: _Stay, now_s: float, say: Callable[[str, bool], None]) -> None:
        if stay.state is None or stay.count < self._angles.maxlen:
            return  # not tracking, or too short for the measure
        swing = sector_swing(stay.recent_angles(), self.rate_hz)
        k = int(np.argmax(swing.spread_deg))
        error = (
            f"payload error max {stay.error_max_m:.3f} m, rms {stay.error_rms_m:.3f} m"
            if stay.errors
            else "payload error not measured"
        )
        over = f" over its last {STAY_MEMORY_S:g} s" if stay.count > stay.memory else ""
        say(
            f"{stay.state} for {now_s - stay.start_s:.1f} s: sector angles swung at most "
            f"{swing.spread_deg[k]:.1f}°{over} (vehicle{k + 1}, {swing.peak_hz[k]:.2f} Hz); "
            f"{error}",
            swing.spread_deg[k] <= self.limit_deg,
        )


class _Stay:
    """One stay: its last `memory` ticks of commanded angles (a ring), and the payload's
    error over all of it (max and sum of squares, m), kept at a few operations a tick."""

    def __init__(self, state: str | None, start_s: float, memory: int) -> None:
        self.state, self.start_s, self.memory = state, start_s, memory
        self._angles: np.ndarray | None = None  # (memory, n) once the first tick is in
        self.count = 0  # ticks added
        self.errors, self.error_max_m, self._error_sq_m2 = 0, 0.0, 0.0

    def add(self, betas_rad: np.ndarray, error_m: float | None) -> None:
        if self._angles is None:
            self._angles = np.zeros((self.memory, len(betas_rad)))
        self._angles[self.count % self.memory] = betas_rad
        self.count += 1
        if error_m is not None and math.isfinite(error_m):
            self.errors += 1
            self.error_max_m = max(self.error_max_m, error_m)
            self._error_sq_m2 += error_m * error_m

    @property
    def error_rms_m(self) -> float:
        return math.sqrt(self._error_sq_m2 / self.errors)

    def recent_angles(self) -> np.ndarray:
        """The angles kept, oldest first."""
        if self.count <= self.memory:
            return self._angles[: self.count]
        return np.roll(self._angles, -(self.count % self.memory), axis=0)
