"""The commanded sector angles' swing, watched in flight: what the operator is told.

Every second in HOVER and FOLLOW_TRAJ, the swing (:func:`groundstation.control.swing.
sector_swing`) of the last 4 s of commanded sector angles. Above :data:`SWING_LIMIT_DEG` on
any cable the operator is told which cable, how much and at what frequency; once every cable
is back under 80 % of it, that too. A swing is an information, not an alarm: the payload may
still be on its plan, but several degrees at 1.4–2 Hz are the controller fighting the
payload's attitude modes (groundstation/control/response.py).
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


class SwingWatch:
    """Feed it each tick's commanded angles; it answers with what to tell, or None."""

    def __init__(self, rate_hz: float, limit_deg: float = SWING_LIMIT_DEG) -> None:
        self.rate_hz = rate_hz
        self.limit_deg = limit_deg
        # two whole moving-mean windows, as the measure needs them
        self._angles: deque[np.ndarray] = deque(maxlen=2 * max(1, round(WINDOW_S / 2 * rate_hz)))
        self._next_s = -math.inf
        self.swinging = False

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

    def watch(self, now_s: float, betas_rad: np.ndarray | None, say: Callable[[str, bool], None]):
        """Each tick: the angles sent while tracking (None: not tracking); `say(text, ok)` what
        to tell. Information only: a defect here never costs the flight its tick."""
        if betas_rad is None:
            self.reset()
            return
        try:
            note = self.update(now_s, betas_rad)
        except Exception:
            LOG.exception("swing watch failed")
            return
        if note is not None:
            say(note, not self.swinging)
