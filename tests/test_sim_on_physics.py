"""The sector-angle swing: reproduced in simulated time on the mock's physics, explained by the
model with the vehicles placed, and damped by the law designed for how the vehicles respond."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.control.response import SectorFilter, SectorResponse
from groundstation.control.swing import sector_swing
from groundstation.fleet.config import load_fleet
from groundstation.model import model_for
from groundstation.planning.planfile import load_plan
from groundstation.sim.disturbance import Gust
from groundstation.sim.on_physics import FOLLOW, fly_on_physics
from tests.px4_flights import FLEET, PLAN


@pytest.fixture(scope="module")
def plan():
    return load_plan(PLAN, load_fleet(FLEET).model)


def _figures(flight):
    after = flight.phase >= FOLLOW  # FOLLOW_TRAJ and the hover after it, as the issue measures
    swing = sector_swing(flight.u[after][:, 1::2], flight.rate_hz)
    feedback = sector_swing((flight.u - flight.u_ref)[after][:, 1::2], flight.rate_hz)
    err = flight.error_m[flight.phase == FOLLOW]
    variance = float(np.mean(np.var(flight.tension_n[after], axis=1)))  # true tensions, N²
    return swing, feedback, float(err.max()), float(np.sqrt(np.mean(err**2))), variance


CONTROLLERS = ("ldp", "baseline")


@pytest.fixture(scope="module")
def paper_designs(plan):
    return {c: _figures(fly_on_physics(plan, c)) for c in CONTROLLERS}


@pytest.mark.alone  # CPU-bound for tens of seconds: beside a real-time flight it starves it
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_paper_s_laws_swing_the_sector_angles_at_the_payload_s_attitude_modes(
    paper_designs, controller
):
    """Both laws designed on the paper's model (u realised at once) on the mock's physics:
    every commanded sector angle swings by more than 3°, at one peak of 1.4–2.0 Hz standing
    far above the band: the limit cycle the mock and PX4 flights show."""
    swing, _, max_m, rms_m, variance = paper_designs[controller]
    print(f"paper: {swing}, error {max_m:.3f} max {rms_m:.3f} rms m, variance {variance:.4f} N²")
    assert min(swing.spread_deg) > 3.0, swing
    assert all(1.4 <= f <= 2.0 for f in swing.peak_hz), swing
    assert min(swing.peak_ratio) > 3.0, swing


@pytest.mark.alone  # CPU-bound for tens of seconds: beside a real-time flight it starves it
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_laws_designed_for_the_vehicles_track_within_the_issue_s_bounds(
    plan, paper_designs, controller
):
    """Both laws designed for the vehicles as they fly (ldp swept on the placed model, the
    baseline's attitude loop slowed; the sector angles shaped and fed forward): FOLLOW_TRAJ
    within 0.10 m max and 0.05 m rms, every
    cable's swing within 3°, the feedback's own part of the angles (β − β*) peaking away from
    the 1.4–2.0 Hz limit cycle, the true tension variance within 1.5 times the paper design's.

    The commanded angles themselves peak 12–40 times above the band's median at 0.6–0.7 Hz,
    as the plan's own angles do (19–61 times at 0.6–0.8 Hz): a smooth plan is all peak by
    that measure, so the limit cycle is looked for where it would be."""
    flight = fly_on_physics(plan, controller, "vehicles")
    swing, feedback, max_m, rms_m, variance = _figures(flight)
    print(
        f"vehicles: {swing}, feedback {feedback}, error {max_m:.3f} max {rms_m:.3f} rms m, "
        f"variance {variance:.4f} N²"
    )
    assert max_m <= 0.10 and rms_m <= 0.05, (max_m, rms_m)
    assert max(swing.spread_deg) <= 3.0, swing
    assert not any(
        1.4 <= f <= 2.0 and r > 3.0
        for f, r in zip(feedback.peak_hz, feedback.peak_ratio, strict=True)
    ), feedback
    assert variance <= 1.5 * paper_designs[controller][4], (variance, paper_designs[controller])


def test_placed_vehicles_give_the_payload_attitude_its_pendulum_stiffness(plan):
    """At hover the placed model keeps f_u and adds a restoring roll stiffness whose mode
    (√k/2π) is the swing's frequency; the body-frame model has none."""
    model = model_for(plan.params)
    x, u = np.zeros(12), plan.params.hover_input()
    a_body, b_body = (np.asarray(m) for m in model.jacobians(x, u))
    a_placed, b_placed = (np.asarray(m) for m in model.jacobians_placed(x, u))
    np.testing.assert_allclose(b_placed, b_body, atol=1e-12)
    roll_stiffness = -a_placed[9, 3]  # ṗ per rad of roll
    assert abs(a_body[9, 3]) < 1e-9
    assert 1.4 < math.sqrt(roll_stiffness) / (2 * math.pi) < 2.0, roll_stiffness


@settings(max_examples=30, deadline=None)
@given(amp_deg=st.floats(0.5, 20.0), freq_hz=st.floats(0.8, 2.5), ramp_degps=st.floats(-3.0, 3.0))
def test_the_swing_of_a_sine_on_a_ramp_is_its_rms_at_its_frequency(amp_deg, freq_hz, ramp_degps):
    """The ramp is removed by the moving mean; the sine's residual is its rms scaled by
    |1 − H(f)|, H the 2 s moving mean's own response."""
    rate, w = 50.0, 100
    t = np.arange(0, 20, 1 / rate)
    beta = np.radians(ramp_degps * t + amp_deg * np.sin(2 * np.pi * freq_hz * t))
    swing = sector_swing(beta[:, None], rate)
    boxcar = math.sin(math.pi * freq_hz * w / rate) / (w * math.sin(math.pi * freq_hz / rate))
    assert swing.spread_deg[0] == pytest.approx(amp_deg / math.sqrt(2) * abs(1 - boxcar), rel=0.05)
    assert swing.peak_hz[0] == pytest.approx(freq_hz, abs=0.06)
    assert swing.peak_ratio[0] > 100


def test_too_short_a_record_for_the_swing_is_refused():
    with pytest.raises(ValueError, match="at least 200"):
        sector_swing(np.zeros((150, 4)), 50.0)


def test_the_sector_filter_follows_a_step_as_a_second_order_response():
    response = SectorResponse(2.0, 0.7)
    sectors = SectorFilter(response)
    sectors.at(0.0, np.zeros(1))
    sectors.command(np.ones(1))
    for k in range(1, 201):
        beta, _ = sectors.at(k * 0.02, np.zeros(1))
    w, z = 2.0, 0.7
    wd = w * math.sqrt(1 - z * z)
    t = 4.0
    exact = 1 - math.exp(-z * w * t) * (
        math.cos(wd * t) + z / math.sqrt(1 - z * z) * math.sin(wd * t)
    )
    assert beta[0] == pytest.approx(exact, abs=0.01)


@pytest.mark.parametrize("field, value", [("natural_freq_radps", 0.0), ("damping", 9.0)])
def test_a_response_out_of_range_is_refused_by_name(field, value):
    kwargs = {"natural_freq_radps": 1.3, "damping": 0.7, field: value}
    with pytest.raises(ValueError, match=field.split("_")[0]):
        SectorResponse(**kwargs)


@pytest.mark.alone  # CPU-bound for tens of seconds: beside a real-time flight it starves it
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_in_a_gust_the_vehicles_design_holds_the_tensions_as_well_as_the_paper_s(plan, controller):
    """The analogs of Tables 3 and 4 on the mock's physics (σ 2.5 m/s, the same seed for
    both): the true tensions' ∫var(T)dt and max |T − T*| over FOLLOW_TRAJ no more than 10 %
    above the paper design's, and the payload nearer its plan."""
    figures = {}
    for design in ("paper", "vehicles"):
        rng = np.random.default_rng(0)
        flight = fly_on_physics(plan, controller, design, gust=Gust(2.5), rng=rng)
        follow = flight.phase == FOLLOW
        tension, planned = flight.tension_n[follow], flight.u_ref[follow][:, 0::2]
        figures[design] = (
            float(np.trapezoid(np.var(tension, axis=1), flight.t_s[follow])),
            float(np.abs(tension - planned).max()),
            float(flight.error_m[follow].max()),
        )
    print(f"{controller}, gust σ 2.5 m/s: (cost N²·s, max |T − T*| N, max error m) {figures}")
    (cost_p, dt_p, err_p), (cost_v, dt_v, err_v) = figures["paper"], figures["vehicles"]
    assert cost_v <= 1.1 * cost_p and dt_v <= 1.1 * dt_p, figures
    assert err_v < err_p, figures


def test_a_seeded_filter_goes_on_from_the_handed_over_angles_and_never_leaves_the_bounds():
    """At a handover the new controller's filter starts from the angles the vehicles fly
    (no step), and the shaped angles stay within the sector bounds, no rate where held."""
    sectors = SectorFilter(SectorResponse(4.0, 0.8))
    sectors.seed(np.array([0.30, -0.10]), np.array([0.5, 0.0]))
    beta, rate = sectors.at(12.0, np.zeros(2))  # the reference's angles are not taken
    np.testing.assert_allclose(beta, [0.30, -0.10])
    np.testing.assert_allclose(rate, [0.5, 0.0])
    sectors.command(np.array([0.40, -0.10]))  # at the upper bound: the filter overshoots
    for k in range(1, 60):
        sectors.at(12.0 + 0.02 * k, np.zeros(2))
        shaped, shaped_rate, _ = sectors.shaped(np.array([-1.0, -1.0]), np.array([0.40, 1.0]))
        assert shaped[0] <= 0.40
        if shaped[0] == 0.40:
            assert shaped_rate[0] == 0.0
    assert sectors.beta_rad[0] > 0.40 - 1e-3  # it did reach the bound
