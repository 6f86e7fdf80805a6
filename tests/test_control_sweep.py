"""Bryson's sweep and the time-varying LQR: steady state, terminal handling, reproducibility,
and agreement with a fine fixed-step integration of Bryson's (S, V, P) equations."""

import itertools

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are

from groundstation.control.factory import hover_trajectory
from groundstation.control.linearize import linearize, state_error
from groundstation.control.sweep import (
    Weights,
    expm_batch,
    hover_riccati,
    integration_grid,
    sweep,
    sweep_grid,
)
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
    s0 = gains.riccati_s[0]  # Λ(t0) of the sweep started from Λ(tf) = 3·S_∞, 25 s earlier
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
    assert np.array_equal(g1.t_s, grid)
    assert np.all(np.isin(plan_tf5.trajectory.t_s, grid))
    assert np.diff(grid).max() <= 0.002 + 1e-12
    steps = integration_grid(plan_tf5.trajectory.t_s, 0.04)
    assert np.all(np.isin(plan_tf5.trajectory.t_s, steps))
    assert np.diff(steps).max() <= 0.04 + 1e-12
    assert np.diff(steps)[-1] == pytest.approx(0.001)  # graded toward tf


def bryson_rk4_reference(model, traj, weights, law, kappa=3.0, step_s=0.002):
    """The earlier sweep: fixed-step RK4 of (S, V, P) on `sweep_grid(step_s)`, then
    Λ = S + V (S_f⁻¹ − P)⁻¹ Vᵀ ("bryson") or S from S(tf) = S_∞ ("lqr")."""
    t = sweep_grid(traj.t_s, step_s)
    mid = 0.5 * (t[:-1] + t[1:])
    a_all, b_all = linearize(model, traj, np.concatenate([t, mid]))
    a_n, b_n, a_m, b_m = a_all[: len(t)], b_all[: len(t)], a_all[len(t) :], b_all[len(t) :]
    q, r_inv = weights.q, np.diag(1.0 / np.asarray(weights.r_diag))
    s_inf = solve_continuous_are(a_n[-1], b_n[-1], weights.q, weights.r)
    with_vp = law == "bryson"

    def rate(z, a, b):
        s, brb = z[0], b @ r_inv @ b.T
        out = np.empty_like(z)
        out[0] = -(a.T @ s + s @ a - s @ brb @ s + q)
        if with_vp:
            out[1] = -(a - brb @ s).T @ z[1]
            out[2] = z[1].T @ brb @ z[1]
        return out

    z = np.zeros((3, 12, 12)) if with_vp else s_inf[None].copy()
    if with_vp:
        z[1] = np.eye(12)
    zs = np.empty((len(t), *z.shape))
    zs[-1] = z
    for k in range(len(t) - 1, 0, -1):
        h = t[k - 1] - t[k]
        k1 = rate(z, a_n[k], b_n[k])
        k2 = rate(z + 0.5 * h * k1, a_m[k - 1], b_m[k - 1])
        k3 = rate(z + 0.5 * h * k2, a_m[k - 1], b_m[k - 1])
        k4 = rate(z + h * k3, a_n[k - 1], b_n[k - 1])
        z = z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        zs[k - 1] = z
    lam = zs[:, 0]
    if with_vp:
        m = np.linalg.inv(np.linalg.inv(kappa * s_inf)[None] - zs[:, 2])
        lam = lam + zs[:, 1] @ m @ zs[:, 1].transpose(0, 2, 1)
    return t, r_inv[None] @ b_n.transpose(0, 2, 1) @ lam


@pytest.mark.parametrize(
    ("plan_name", "law", "weights"),
    [
        ("paper-tf5", "bryson", "paper"),
        ("paper-tf5", "lqr", "paper"),
        ("paper-tf2.3", "bryson", "paper"),
        ("hardware", "bryson", "bryson-rule"),
    ],
)
def test_gains_agree_with_the_fixed_step_bryson_sweep_within_one_percent(
    missions_dir, plan_name, law, weights
):
    plan = load_plan(missions_dir / "plans" / f"{plan_name}.plan.json")
    model = model_for(plan.params)
    w = Weights.named(weights, plan.params.n_cables)
    t_ref, g_ref = bryson_rk4_reference(model, plan.trajectory, w, law)
    gains = sweep(model, plan.trajectory, w, law)
    assert np.array_equal(gains.t_s, t_ref)
    rel = np.abs(gains.gain - g_ref).max(axis=(1, 2)) / np.abs(g_ref).max(axis=(1, 2))
    assert rel.max() < 0.01
    assert np.median(rel) < 1e-3  # well inside the bound, not just under it


def test_batched_exponential_and_riccati_match_scipy(plan_tf5):
    rng = np.random.default_rng(3)
    for scale in (0.0, 0.1, 1.0, 30.0):
        m = rng.normal(0.0, scale / 24, (4, 24, 24))
        expected = np.stack([expm(x) for x in m])
        np.testing.assert_allclose(
            expm_batch(m), expected, rtol=0, atol=1e-12 * np.abs(expected).max()
        )
    model = model_for(plan_tf5.params)
    for weights, t in itertools.product(("paper", "bryson-rule"), (0.0, 2.5, 5.0)):
        w = Weights.named(weights, 4)
        a, b = linearize(model, plan_tf5.trajectory, np.array([t]))
        expected = solve_continuous_are(a[0], b[0], w.q, w.r)
        s = hover_riccati(a[0], b[0], w)
        assert np.abs(s - expected).max() <= 1e-10 * np.abs(expected).max()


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
