"""The response fit, the step figures and the test signals, on synthetic responses."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from scipy.signal import cont2discrete

from groundstation.response.fit import (
    DAMPING_RANGE,
    OMEGA_RANGE_RADPS,
    SecondOrderDelay,
    _first_order_hold,
    fit_second_order_delay,
    simulate,
)
from groundstation.response.signals import AxisTest, SignalLimits
from groundstation.response.steps import step_figures

GRID_S = np.arange(0.0, 15.0, 0.02)


def _chirp() -> np.ndarray:
    return AxisTest("north").chirp(GRID_S)[0]


@settings(max_examples=8, deadline=None)
@given(
    omega=st.floats(1.0, 15.0),
    zeta=st.floats(0.3, 1.5),
    delay=st.floats(0.0, 0.2),
)
def test_fit_recovers_known_parameters_from_a_noisy_chirp(omega, zeta, delay):
    true = SecondOrderDelay(omega, zeta, delay)
    r = _chirp()
    y = simulate(true, GRID_S, r) + np.random.default_rng(0).normal(0.0, 0.002, len(GRID_S))
    fit = fit_second_order_delay(GRID_S, r, y)
    assert fit.model.natural_frequency_radps == pytest.approx(omega, rel=0.1)
    assert fit.model.damping_ratio == pytest.approx(zeta, rel=0.15, abs=0.05)
    assert fit.model.delay_s == pytest.approx(delay, abs=0.02)
    assert fit.rms_residual_m < 0.003


def test_fit_recovers_a_step_response_and_says_how_well_it_fits():
    true = SecondOrderDelay(3.0, 0.6, 0.05)
    t = GRID_S[:400]
    r = np.where(t < 4.0, 0.5, 0.0)
    fit = fit_second_order_delay(t, r, simulate(true, t, r))
    assert fit.model.natural_frequency_radps == pytest.approx(3.0, rel=0.01)
    assert fit.model.damping_ratio == pytest.approx(0.6, rel=0.01)
    assert fit.model.delay_s == pytest.approx(0.05, abs=0.005)
    assert fit.fit_percent > 99.0


def test_fit_refuses_records_it_cannot_fit():
    t = GRID_S[:100]
    with pytest.raises(ValueError, match="no motion"):
        fit_second_order_delay(t, np.zeros_like(t), np.zeros_like(t))
    with pytest.raises(ValueError, match="uniform"):
        fit_second_order_delay(t**2, t, t)
    with pytest.raises(ValueError, match="length"):
        fit_second_order_delay(t[:10], t[:10], t[:10])


@pytest.mark.parametrize("zeta", [0.3, 0.5, 0.7, 1.0])
def test_step_figures_match_the_second_order_formulas(zeta):
    omega = 4.0
    t = np.arange(0.0, 6.0, 0.001)
    y = simulate(SecondOrderDelay(omega, zeta, 0.0), t, np.full_like(t, 0.5))
    fig = step_figures(t, y, 0.5)
    expected_overshoot = (
        100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)) if zeta < 1 else 0
    )
    assert fig.overshoot_percent == pytest.approx(expected_overshoot, abs=0.2)
    assert fig.rise_time_s == pytest.approx(_analytic_rise_s(omega, zeta), rel=0.01)


def _analytic_rise_s(omega: float, zeta: float) -> float:
    """10–90 % rise time of the closed-form unit step response."""

    def y(t: float) -> float:
        if zeta == 1.0:
            return 1 - (1 + omega * t) * math.exp(-omega * t)
        wd = omega * math.sqrt(1 - zeta**2)
        c = zeta / math.sqrt(1 - zeta**2)
        return 1 - math.exp(-zeta * omega * t) * (math.cos(wd * t) + c * math.sin(wd * t))

    peak = 10.0 / omega if zeta == 1.0 else math.pi / (omega * math.sqrt(1 - zeta**2))
    return brentq(lambda t: y(t) - 0.9, 0, peak) - brentq(lambda t: y(t) - 0.1, 0, peak)


def test_step_figures_of_a_step_back_from_a_wandering_hover_and_of_no_step():
    t = np.arange(0.0, 4.0, 0.01)
    back = 0.5 - simulate(SecondOrderDelay(3.0, 0.7, 0.0), t, np.full_like(t, 0.5))
    there = step_figures(t, 0.5 - back, 0.5)
    back_fig = step_figures(t, back, -0.5)
    assert back_fig.rise_time_s == pytest.approx(there.rise_time_s)
    assert back_fig.overshoot_percent == pytest.approx(there.overshoot_percent)
    wandered = 0.1 + 0.5 - back  # from a hover 0.1 m off: the same figures
    assert step_figures(t, wandered, 0.5).rise_time_s == pytest.approx(there.rise_time_s)
    with pytest.raises(ValueError, match=r"moved 0\.000 m"):
        step_figures(t, 0.3 * np.ones_like(t), 0.5)
    with pytest.raises(ValueError, match=r"moved -0\.\d+ m"):
        step_figures(t, back, 0.5)


def test_chirp_feed_forward_is_the_offsets_own_derivatives():
    test = AxisTest("east")
    t = np.arange(0.0, test.chirp_s, 1e-3)
    pos, vel, acc = test.chirp(t)
    assert np.allclose(np.gradient(pos, t)[5:-5], vel[5:-5], atol=2e-3)
    assert np.allclose(np.gradient(vel, t)[5:-5], acc[5:-5], atol=2e-2)
    assert abs(pos[0]) < 1e-9 and abs(pos[-1]) < 1e-3 and abs(vel[0]) < 1e-6


def test_setpoint_sequence_step_then_chirp_then_rest():
    test = AxisTest("down", step_m=-0.3)
    assert test.setpoint(1.0) == (-0.3, 0.0, 0.0)
    assert test.setpoint(test.step_hold_s + 1.0) == (0.0, 0.0, 0.0)
    assert test.setpoint(test.duration_s - 0.1) == (0.0, 0.0, 0.0)
    assert test.setpoint(test.step_end_s + 3.0)[1] != 0.0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"step_m": 3.0}, r"north step = 3 m: allowed \[0.05, 1.5\]"),
        ({"chirp_end_hz": 5.0}, r"chirp end = 5 Hz: allowed \[0.2, 3\]"),
        ({"chirp_amplitude_m": math.nan}, "chirp amplitude = nan m"),
        ({"chirp_acceleration_mps2": 4.0}, r"chirp acceleration = 4 m/s²: allowed \[0.1, 3\]"),
        ({"chirp_s": 2.0}, r"chirp duration = 2 s: allowed \[5, 120\]"),
        ({"axis": "up"}, "axis 'up': allowed north, east, down"),
    ],
)
def test_signal_checks_name_the_quantity_and_its_range(change, message):
    from dataclasses import replace

    with pytest.raises(ValueError, match=message):
        replace(AxisTest("north"), **change).check(SignalLimits())


def test_signal_check_refuses_a_chirp_faster_than_allowed():
    with pytest.raises(ValueError, match="peak speed"):
        AxisTest("north", chirp_amplitude_m=0.5).check(SignalLimits(speed_max_mps=0.3))


@settings(max_examples=40, deadline=None)
@given(
    omega=st.floats(*OMEGA_RANGE_RADPS),
    zeta=st.floats(*DAMPING_RANGE),
    dt=st.sampled_from([0.01, 0.02, 0.05]),
)
def test_the_written_out_hold_is_scipys_first_order_hold(omega, zeta, dt):
    num, den, _ = cont2discrete(([omega**2], [1.0, 2 * zeta * omega, omega**2]), dt, "foh")
    mine_num, mine_den = _first_order_hold(SecondOrderDelay(omega, zeta, 0.0), dt)
    assert np.allclose(mine_num, np.ravel(num), rtol=1e-9, atol=1e-12)
    assert np.allclose(mine_den, den, rtol=1e-9, atol=1e-12)
