"""Bryson's sweep and the time-varying LQR: steady state, terminal handling, reproducibility."""

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are

from groundstation.control.factory import hover_trajectory
from groundstation.control.linearize import linearize, state_error
from groundstation.control.sweep import Weights, sweep, sweep_grid
from groundstation.model import PayloadParams, model_for
from groundstation.planning.planfile import load_plan


@pytest.fixture(scope="module")
def plan_tf5(missions_dir):
    return load_plan(missions_dir / "plans" / "paper-tf5.plan.json")


@pytest.mark.parametrize("weights", ["paper", "bryson-rule"])
def test_sweep_at_hover_converges_to_the_algebraic_riccati_solution(weights):
    params = PayloadParams()
    model = model_for(params)
    traj = hover_trajectory(params, (0.0, 0.0, 0.0), duration_s=25.0)
    w = Weights.named(weights, params.n_cables)
    gains = sweep(model, traj, w, "bryson", max_step_s=0.005)
    a, b = linearize(model, traj, np.array([0.0]))
    s_are = solve_continuous_are(a[0], b[0], w.q, w.r)
    s0 = gains.riccati_s[0]  # S(t0) of the sweep started from S(tf) = 0, 25 s earlier
    assert np.abs(s0 - s_are).max() <= 1e-7 * np.abs(s_are).max()


def test_bryson_rule_weights_match_appendix_b():
    w = Weights.bryson_rule(4)
    q = [51.02, 51.02, 51.02, 131.31, 131.31, 131.31, 44.44, 44.44, 44.44, 8.21, 8.21, 8.21]
    np.testing.assert_allclose(w.q_diag, q, rtol=1e-3)
    np.testing.assert_allclose(w.r_diag, [204.08, 13131.23] * 4, rtol=1e-3)


def test_unit_terminal_weight_is_the_plain_lqr(plan_tf5):
    model = model_for(plan_tf5.params)
    w = Weights.paper(4)
    soft = sweep(model, plan_tf5.trajectory, w, "bryson", terminal_weight=1.0)
    lqr = sweep(model, plan_tf5.trajectory, w, "lqr")
    np.testing.assert_allclose(soft.gain, lqr.gain, atol=1e-8 * np.abs(lqr.gain).max())


def test_terminal_gain_is_bounded_by_the_terminal_weight(plan_tf5):
    model = model_for(plan_tf5.params)
    w = Weights.paper(4)
    gains = sweep(model, plan_tf5.trajectory, w, "bryson", terminal_weight=3.0)
    a, b = linearize(model, plan_tf5.trajectory, np.array([plan_tf5.trajectory.tf_s]))
    s_inf = solve_continuous_are(a[0], b[0], w.q, w.r)
    expected = np.diag(1 / np.array(w.r_diag)) @ b[0].T @ (3.0 * s_inf)
    np.testing.assert_allclose(gains.gain[-1], expected, atol=1e-9 * np.abs(expected).max())
    assert np.all(np.isfinite(gains.gain))


def _linear_final_error(gains, dx0):
    """Integrate δẋ = A_cl δx exactly per grid step (A_cl held at the step midpoint)."""
    dx = dx0.copy()
    for k in range(len(gains.t_s) - 1):
        a_mid = 0.5 * (gains.a_closed[k] + gains.a_closed[k + 1])
        dx = expm(a_mid * (gains.t_s[k + 1] - gains.t_s[k])) @ dx
    return dx


def test_a_heavier_terminal_weight_pins_the_end_like_the_hard_constraint(plan_tf5):
    model = model_for(plan_tf5.params)
    dx0 = np.zeros(12)
    dx0[0:3] = [0.06, -0.06, 0.06]
    finals = []
    for kappa in (1.0, 1e2, 1e5):
        g = sweep(model, plan_tf5.trajectory, Weights.paper(4), "bryson", kappa, 0.005)
        finals.append(np.linalg.norm(_linear_final_error(g, dx0)))
    assert finals[0] > finals[1] > finals[2]
    assert finals[2] < 1e-2 * np.linalg.norm(dx0)


def test_sweep_is_reproducible_and_its_grid_holds_every_node(plan_tf5):
    model = model_for(plan_tf5.params)
    g1 = sweep(model, plan_tf5.trajectory, Weights.paper(4))
    g2 = sweep(model, plan_tf5.trajectory, Weights.paper(4))
    assert np.array_equal(g1.gain, g2.gain)
    grid = sweep_grid(plan_tf5.trajectory.t_s, 0.002)
    assert np.all(np.isin(plan_tf5.trajectory.t_s, grid))
    assert np.diff(grid).max() <= 0.002 + 1e-12


def test_bad_law_and_weights_are_refused(plan_tf5):
    model = model_for(plan_tf5.params)
    with pytest.raises(ValueError, match="gain law"):
        sweep(model, plan_tf5.trajectory, Weights.paper(4), "pid")
    with pytest.raises(ValueError, match="terminal_weight"):
        sweep(model, plan_tf5.trajectory, Weights.paper(4), "bryson", 0.5)
    with pytest.raises(ValueError, match="weights"):
        Weights.named("unit", 4)


def test_state_error_wraps_yaw():
    x, x_ref = np.zeros(12), np.zeros(12)
    x[5], x_ref[5] = np.pi - 0.1, -np.pi + 0.1
    assert state_error(x, x_ref)[5] == pytest.approx(-0.2)
