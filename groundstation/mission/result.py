"""How a flight ended, and the book kept during it to say so."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from groundstation.mission.machine import State
from groundstation.mission.preflight import PreflightResult


@dataclass(frozen=True)
class FlightResult:
    """How the flight ended. `ok` means it landed through LANDING: no SAFETY, no kill, no
    refusal, and the script (if any) ran to its end. Tracking errors (m) are over
    FOLLOW_TRAJ."""

    ok: bool
    final_state: State
    reason: str
    safety_reasons: tuple[str, ...] = ()
    preflight: PreflightResult | None = None
    max_tracking_error_m: float = math.nan
    rms_tracking_error_m: float = math.nan
    unreachable: tuple[str, ...] = ()
    ticks: int = 0
    late_ticks: int = 0
    script_failure: str = ""  # why the operator script stopped early ("" = it did not)


@dataclass
class FlightBook:
    """What the result is built from: the payload's tracking error over FOLLOW_TRAJ (m), why
    SAFETY was entered, the preflight, the ticks run and those later than a period; and the
    result, once the flight has ended."""

    errors_n: int = 0
    errors_sum_sq_m2: float = 0.0
    error_peak_m: float = 0.0
    safety_reasons: list[str] = field(default_factory=list)
    preflight: PreflightResult | None = None
    ticks: int = 0
    late_ticks: int = 0
    result: FlightResult | None = None

    def track(self, error_m: float) -> None:
        self.errors_n += 1
        self.errors_sum_sq_m2 += error_m * error_m
        self.error_peak_m = max(self.error_peak_m, error_m)

    def close(self, ok: bool, reason: str, state: State, unreachable: set[str]) -> bool:
        """Write the result once (False if it was written before)."""
        if self.result is not None:
            return False
        n = self.errors_n
        self.result = FlightResult(
            ok=ok and not self.safety_reasons,
            final_state=state,
            reason=reason,
            safety_reasons=tuple(self.safety_reasons),
            preflight=self.preflight,
            max_tracking_error_m=self.error_peak_m if n else math.nan,
            rms_tracking_error_m=math.sqrt(self.errors_sum_sq_m2 / n) if n else math.nan,
            unreachable=tuple(sorted(unreachable)),
            ticks=self.ticks,
            late_ticks=self.late_ticks,
        )
        return True
