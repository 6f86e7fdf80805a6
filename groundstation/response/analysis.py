"""From one flown axis test to its figures: the steps' rise time and overshoot, the second
order plus delay fitted to the chirp (the setpoints with their feed-forward, as the ground
station flies) and, for comparison, to the steps."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np

from groundstation.fleet.config import AxisResponse
from groundstation.response.fit import Fit, fit_second_order_delay
from groundstation.response.flight import AxisRecord, resample
from groundstation.response.steps import StepFigures, step_figures

GRID_RATE_HZ = 50.0


@dataclass(frozen=True)
class AxisResult:
    axis: str
    steps: tuple[StepFigures, ...]  # away from the hover point and back, per pair
    chirp_fit: Fit
    step_fit: Fit

    @property
    def rise_time_s(self) -> float:
        return float(np.median([s.rise_time_s for s in self.steps])) if self.steps else math.nan

    @property
    def overshoot_percent(self) -> float:
        values = [s.overshoot_percent for s in self.steps]
        return float(np.median(values)) if values else math.nan

    def response(self) -> AxisResponse:
        """What the fleet file carries: the chirp's fit, the steps' figures."""
        m = self.chirp_fit.model
        return AxisResponse(
            m.natural_frequency_radps,
            m.damping_ratio,
            m.delay_s,
            self.chirp_fit.fit_percent,
            self.rise_time_s,
            self.overshoot_percent,
        )


def analyse(record: AxisRecord) -> AxisResult:
    """The figures of one axis record (ValueError if a step never got there); the rise
    time and overshoot are the median over its steps."""
    test = record.test
    t, sp, meas = resample(record, GRID_RATE_HZ)
    hold = test.step_hold_s
    steps = []
    for k in range(2 * test.step_pairs):  # even k: away from the hover point, odd: back
        part = (t >= k * hold) & (t < (k + 1) * hold)
        away = k % 2 == 0
        with contextlib.suppress(ValueError):  # a step the wander swallowed: not counted
            steps.append(
                step_figures(t[part] - k * hold, meas[part], test.step_m if away else -test.step_m)
            )
    chirp = t >= test.step_end_s
    step_part = t < test.step_end_s
    return AxisResult(
        test.axis,
        tuple(steps),
        fit_second_order_delay(t[chirp] - t[chirp][0], sp[chirp], meas[chirp]),
        fit_second_order_delay(t[step_part], sp[step_part], meas[step_part]),
    )


def result_table(results: list[AxisResult]) -> str:
    """The figures, one line per axis."""
    head = (
        f"{'axis':<6} {'steps':>5} {'rise s':>7} {'overshoot %':>11} | chirp fit: {'ω_n rad/s':>9} "
        f"{'ζ':>5} {'delay s':>7} {'fit %':>6} | step fit: {'ω_n':>6} {'ζ':>5} "
        f"{'delay':>6} {'fit %':>6}"
    )
    lines = [head]
    for r in results:
        c, s = r.chirp_fit, r.step_fit
        lines.append(
            f"{r.axis:<6} {len(r.steps):5d} {r.rise_time_s:7.3f} {r.overshoot_percent:11.1f} | "
            f"{c.model.natural_frequency_radps:20.2f} {c.model.damping_ratio:5.2f} "
            f"{c.model.delay_s:7.3f} {c.fit_percent:6.1f} | "
            f"{s.model.natural_frequency_radps:16.2f} "
            f"{s.model.damping_ratio:5.2f} {s.model.delay_s:6.3f} {s.fit_percent:6.1f}"
        )
    return "\n".join(lines)
